"""Exact dense QP solves with a dual active-set method (DAQP).

The MPC's QPs are small and dense (``n <= Hu + 1``, ``m <= 2 Hu + 2 Hp + 1``). An operator
splitting method (OSQP) reaches them only approximately, and on degenerate vertices (a soft
output bound pinned at several points of the horizon with the slack at zero) it can need tens
of thousands of iterations. DAQP (Arnstrom, Bemporad & Axehill, IEEE TAC 2022), a dual
active-set method written for exactly these embedded MPC problems, solves them exactly:
6.5e-13 worst deviation from quadprog on 1,684 random soft- and rate-bounded MPC QPs with
primal / dual tolerances 1e-12, 11 us median and 69 us p99 per solve (through CasADi's conic
interface the same solver costs 140 us; qpOASES, bundled with CasADi too, prints a banner
for every new problem). It is the exact second solver behind OSQP, and the uncached exact
path of the box-constrained active-set MPC.
"""

from __future__ import annotations

import time

import daqp
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .dense import DenseQPData, check_same_shape
from .problem import QPProblem
from .solution import QPSolution, QPStatus

#: |bound| at or beyond this means "no bound" (OSQP's and DAQP's infinity).
_INF = 1e30
#: DAQP settings: its default primal tolerance (1e-6) leaves ~1e-3 errors on these problems.
SETTINGS = {"primal_tol": 1e-12, "dual_tol": 1e-12}


def solve_dense(P: NDArray[np.float64], q: NDArray[np.float64], A: NDArray[np.float64],
                l: NDArray[np.float64], u: NDArray[np.float64],
                active: NDArray[np.int32] | None = None) -> tuple[NDArray[np.float64],
                                                                   NDArray[np.float64], int, int]:
    """``min 0.5 x^T P x + q^T x, l <= A x <= u`` by DAQP.

    Rows beyond ``A``'s (``len(l) > A.shape[0]``) are simple bounds on the first variables,
    DAQP's convention. ``active`` (DAQP ``sense`` with 1 for a row assumed active) warm-starts
    the active set. Returns ``(x, multipliers, exitflag, iterations)``; exitflag 1 = optimal.
    """
    sense = np.zeros(l.size, dtype=np.int32) if active is None else active
    x, _, flag, info = daqp.solve(P, q, A, np.minimum(u, _INF), np.maximum(l, -_INF), sense,
                                  **SETTINGS)
    return (np.asarray(x, dtype=float), np.asarray(info["lam"], dtype=float), int(flag),
            int(info["iterations"]))


class ExactDenseBackend(DenseQPData):
    """DAQP on a dense QP, behind the interface of the other backends.

    ``update`` / ``update_vectors`` / ``warm_start`` / ``solve`` (-> :class:`QPSolution`, status
    ``SOLVED`` only for DAQP's exit flag 1, an exact KKT point). One persistent ``daqp.Model``
    (its factorisation kept until ``P`` or ``A`` change; per step only ``q`` and the bounds go
    in) warm-starts each solve from the active set of the previous one; ``daqp.solve``, which
    sets up and factorises anew every call, cost 11.4 / 29.2 / 167 us against 4.7 / 7.0 /
    12.1 us at Hp = Hu = 5 / 20 / 40 (benchmarks/bench_mpc.py).

    Parameters
    ----------
    problem : QPProblem
        Fixes ``n``, ``m`` and the first data.
    """

    name = "daqp"

    def __init__(self, problem: QPProblem) -> None:
        super().__init__(problem)
        self._model: daqp.Model | None = None
        self._matrices_stale = False
        self._sense: NDArray[np.int32] | None = None   # a warm start asked for
        self._last_ok = False

    def update(self, q: ArrayLike | None = None, l: ArrayLike | None = None,
               u: ArrayLike | None = None, P: ArrayLike | None = None,
               A: ArrayLike | None = None) -> None:
        """Replace vectors and / or (dense) matrices; ``None`` keeps a part."""
        super().update(q=q, l=l, u=u, P=P, A=A)
        if P is not None or A is not None:
            self._matrices_stale = True

    def update_vectors(self, q: NDArray[np.float64], l: NDArray[np.float64],
                       u: NDArray[np.float64]) -> None:
        """Per-step update of ``q``, ``l``, ``u`` (float64 arrays, kept by reference)."""
        self._q, self._l, self._u = q, l, u

    def warm_start(self, x: ArrayLike | None = None, y: ArrayLike | None = None) -> None:
        """Start the next solve from the rows where ``y`` is non-zero (or cold)."""
        if y is None:
            self._sense = np.zeros(self.m, dtype=np.int32)
        else:
            self._sense = (np.abs(np.asarray(y, dtype=float)) > 0.0).astype(np.int32)

    def _setup(self) -> daqp.Model:
        model = daqp.Model()
        sense = self._sense if self._sense is not None else np.zeros(self.m, dtype=np.int32)
        flag, _ = model.setup(np.array(self._P), np.array(self._q), np.array(self._A),
                              np.minimum(self._u, _INF), np.maximum(self._l, -_INF), sense)
        if flag < 0:
            raise ValueError(f"DAQP setup failed (exit flag {flag})")
        settings = model.settings
        settings.update(SETTINGS)
        model.settings = settings
        self._sense = None
        self._matrices_stale = False
        return model

    def solve(self) -> QPSolution:
        """Solve the current problem; failures are reported in ``status``, never raised."""
        t0 = time.perf_counter()
        try:
            model = self._model
            if model is None or self._matrices_stale or not self._last_ok:
                # new matrices, or after a failure: a fresh workspace (cold unless warm_start)
                model = self._model = self._setup()
            else:
                sense, self._sense = self._sense, None
                ret = model.update(f=self._q, bupper=np.minimum(self._u, _INF),
                                   blower=np.maximum(self._l, -_INF), sense=sense)
                if isinstance(ret, int) and ret < 0:   # refused: set up again
                    self._sense = sense
                    model = self._model = self._setup()
            x, _, flag, info = model.solve()
            x = np.asarray(x, dtype=float)
            lam = np.asarray(info["lam"], dtype=float)
            it = int(info["iterations"])
        except Exception:  # a failing solve is reported, never propagated
            self._last_ok = False
            return QPSolution(QPStatus.FAILED, 0, time.perf_counter() - t0,
                              np.full(self.n, np.nan), None)
        dt = time.perf_counter() - t0
        if flag != 1 or not np.all(np.isfinite(x)):
            self._last_ok = False
            status = QPStatus.PRIMAL_INFEASIBLE if flag == -1 else QPStatus.FAILED
            return QPSolution(status, it, dt, np.full(self.n, np.nan), None)
        self._last_ok = True
        return QPSolution(QPStatus.SOLVED, it, dt, x, lam)

    def solve_problem(self, problem: QPProblem) -> QPSolution:
        """Update all data from ``problem`` (same shapes) and solve."""
        check_same_shape(self, problem)
        self.update(q=problem.q, l=problem.l, u=problem.u, P=problem.P, A=problem.A)
        return self.solve()
