"""Exact dense QP solves with a dual active-set method shipped in CasADi (DAQP).

The MPC's QPs are small and dense (``n <= Hu + 1``, ``m <= 2 Hu + 2 Hp + 1``). An operator
splitting method (OSQP) reaches them only approximately, and on degenerate vertices (a soft
output bound pinned at several points of the horizon with the slack at zero) it can need tens
of thousands of iterations. DAQP (Arnstrom, Bemporad & Axehill 2022), a dual active-set method
bundled with CasADi, solves them exactly: 3e-11 worst deviation from quadprog on 1,684 random
soft- and rate-bounded MPC QPs with primal / dual tolerances 1e-12 (its defaults give 2.5e-3),
~0.14 ms per solve including CasADi's call overhead. qpOASES, also bundled, is as exact but
prints a banner to stdout for every new problem. DAQP is the exact second solver behind OSQP:
a solve whose result OSQP cannot certify is completed here, so the controller never applies a
clipped unconstrained move instead of the optimum.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .problem import QPProblem
from .solution import QPSolution, QPStatus

#: |bound| at or beyond this means "no bound" (OSQP's infinity).
_INF = 1e30


def _bounds(v: NDArray[np.float64], sign: float) -> NDArray[np.float64]:
    out = np.array(v, dtype=float)
    out[sign * out >= _INF] = sign * np.inf
    return out


class ExactDenseBackend:
    """DAQP (through ``casadi.conic``) on the dense pattern of ``problem``.

    Same interface as :class:`~mpc_muscle.qp.osqp_backend.OSQPBackend`: ``update`` /
    ``update_vectors`` / ``warm_start`` / ``solve`` (-> :class:`QPSolution`, status
    ``SOLVED`` only for an exact KKT point). Each solve starts cold: DAQP needs a handful of
    active-set iterations here, 0.1-0.2 ms per solve including CasADi's call overhead.

    Parameters
    ----------
    problem : QPProblem
        Fixes ``n``, ``m`` and the (dense) patterns.
    plugin : str
        CasADi conic plugin (default ``"daqp"``, with tolerances 1e-12).
    """

    name = "daqp"

    def __init__(self, problem: QPProblem, plugin: str = "daqp") -> None:
        import casadi as ca

        self.n, self.m = problem.n, problem.m
        opts: dict[str, Any] = {"error_on_fail": False}
        if plugin == "daqp":
            opts["daqp"] = {"primal_tol": 1e-12, "dual_tol": 1e-12}
        self._solver = ca.conic("exact_qp", plugin,
                                {"h": ca.Sparsity.dense(self.n, self.n),
                                 "a": ca.Sparsity.dense(self.m, self.n)}, opts)
        self.plugin = plugin
        self._P = np.array(problem.P, dtype=float)
        self._A = np.array(problem.A, dtype=float)
        self._q = np.array(problem.q, dtype=float)
        self._l = _bounds(problem.l, -1.0)
        self._u = _bounds(problem.u, 1.0)

    def update(self, q: ArrayLike | None = None, l: ArrayLike | None = None,
               u: ArrayLike | None = None, P: ArrayLike | None = None,
               A: ArrayLike | None = None) -> None:
        """Replace vectors and / or (dense) matrices."""
        if q is not None:
            self._q = np.array(q, dtype=float)
        if l is not None:
            self._l = _bounds(np.asarray(l, dtype=float), -1.0)
        if u is not None:
            self._u = _bounds(np.asarray(u, dtype=float), 1.0)
        if P is not None:
            self._P = np.array(P, dtype=float)
        if A is not None:
            self._A = np.array(A, dtype=float)

    def update_vectors(self, q: NDArray[np.float64], l: NDArray[np.float64],
                       u: NDArray[np.float64]) -> None:
        """Per-step update of ``q``, ``l``, ``u``."""
        self.update(q=q, l=l, u=u)

    def warm_start(self, x: ArrayLike | None = None, y: ArrayLike | None = None) -> None:
        """Accepted for interface compatibility; every solve starts cold."""

    def solve(self) -> QPSolution:
        """Solve the current problem; failures are reported in ``status``, never raised."""
        t0 = time.perf_counter()
        try:
            res = self._solver(h=self._P, g=self._q, a=self._A, lba=self._l, uba=self._u)
            ok = bool(self._solver.stats().get("success", False))
            x = np.array(res["x"], dtype=float).ravel()
            y = np.array(res["lam_a"], dtype=float).ravel()
        except Exception:  # a failing solve is reported, never propagated
            return QPSolution(QPStatus.FAILED, 0, time.perf_counter() - t0,
                              np.full(self.n, np.nan), None)
        dt = time.perf_counter() - t0
        it = int(self._solver.stats().get("iter_count", 0) or 0)
        if not ok or not np.all(np.isfinite(x)):
            return QPSolution(QPStatus.FAILED, it, dt, np.full(self.n, np.nan), None)
        return QPSolution(QPStatus.SOLVED, it, dt, x, y)

    def solve_problem(self, problem: QPProblem) -> QPSolution:
        """Update all data from ``problem`` (same shapes) and solve."""
        if problem.n != self.n or problem.m != self.m:
            raise ValueError(f"problem must have n = {self.n} and m = {self.m}, "
                             f"got n = {problem.n}, m = {problem.m}")
        self.update(q=problem.q, l=problem.l, u=problem.u, P=problem.P, A=problem.A)
        return self.solve()
