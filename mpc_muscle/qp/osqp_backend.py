"""Stateful OSQP backend: set up once, then per step ``update`` the vectors and warm start.

osqp-python's lifecycle (``setup()`` once, ``update(q=, l=, u=)`` and ``Px=`` when the model
changes, warm start from the previous solution), wrapped so that every OSQP status maps to a
:class:`~mpc_muscle.qp.solution.QPStatus`. Polishing is off: OSQP 1.x writes "Polishing not
needed - no active set detected at optimal point" to stdout even with ``verbose=False``
(seen in the fault campaign, where it corrupted ``--json`` output). Whether an answer is exact
is not OSQP's word anyway: the MPC checks it with a duality-gap bound
(:mod:`~mpc_muscle.qp.certificate`) and solves the QP exactly (DAQP) otherwise.
"""

from __future__ import annotations

import functools
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import SolverError
from .dense import check_same_shape
from .problem import QPProblem
from .solution import QPSolution, QPStatus


@functools.lru_cache(maxsize=1)
def status_map() -> dict[int, QPStatus]:
    """OSQP status value -> ours, every member of ``osqp.SolverStatus``.

    A function so that ``osqp`` (70 ms to import, with jinja2 for its code generation) loads
    only when an OSQP problem is built.
    """
    import osqp

    S = osqp.SolverStatus
    return {
        int(S.OSQP_SOLVED): QPStatus.SOLVED,
        int(S.OSQP_SOLVED_INACCURATE): QPStatus.SOLVED_INACCURATE,
        int(S.OSQP_PRIMAL_INFEASIBLE): QPStatus.PRIMAL_INFEASIBLE,
        int(S.OSQP_PRIMAL_INFEASIBLE_INACCURATE): QPStatus.PRIMAL_INFEASIBLE_INACCURATE,
        int(S.OSQP_DUAL_INFEASIBLE): QPStatus.DUAL_INFEASIBLE,
        int(S.OSQP_DUAL_INFEASIBLE_INACCURATE): QPStatus.DUAL_INFEASIBLE_INACCURATE,
        int(S.OSQP_MAX_ITER_REACHED): QPStatus.MAX_ITER_REACHED,
        int(S.OSQP_TIME_LIMIT_REACHED): QPStatus.TIME_LIMIT_REACHED,
        int(S.OSQP_NON_CVX): QPStatus.NON_CONVEX,
        int(S.OSQP_SIGINT): QPStatus.INTERRUPTED,
        int(S.OSQP_UNSOLVED): QPStatus.UNSOLVED,
    }


def __getattr__(name: str) -> Any:
    """``STATUS_MAP``, the former module constant, built on first use (:func:`status_map`)."""
    if name == "STATUS_MAP":
        return status_map()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: Settings used by the MPC: tolerances tight enough that the move is within ~1e-6 V of the
#: exact optimum at Hp = Hu = 5 (OSQP's 1e-3 defaults are off by about a volt there). On 100
#: random closed loops with rate limits and soft output bounds (2,840 QP solves) these
#: certified 532 solves; polishing would certify 2,505 but prints to stdout (module docs).
DEFAULT_SETTINGS: dict[str, Any] = {
    "verbose": False,
    "eps_abs": 1e-8,
    "eps_rel": 1e-8,
    "polishing": False,
    "warm_starting": True,
    "max_iter": 4000,
    "check_termination": 5,
}


#: what :class:`OSQPBackend` calls on the extension's solver object directly
_EXT_CALLS = ("update_data_vec", "solve", "info", "solution")


def map_status(status_val: int) -> QPStatus:
    """Map an OSQP ``info.status_val`` to :class:`QPStatus` (unknown values: FAILED)."""
    return status_map().get(int(status_val), QPStatus.FAILED)


def _triu_pattern(n: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Row / column indices of a dense upper triangle in CSC order (column-major)."""
    rows, cols = [], []
    for j in range(n):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
    return np.asarray(rows, dtype=np.intp), np.asarray(cols, dtype=np.intp)


class OSQPBackend:
    """OSQP set up once for a fixed sparsity pattern, updated in place every step.

    ``P`` is stored as its full upper triangle and ``A`` as its full dense pattern, so that a
    model change can be pushed with :meth:`update` (``P=`` / ``A=``) without a new setup.

    Parameters
    ----------
    problem : QPProblem
        The first problem; fixes ``n``, ``m`` and the matrix patterns.
    var_scale : array_like, shape ``(n,)``, optional
        Positive variable scaling ``x = d * x~``: OSQP solves the problem in ``x~`` (``D P D``,
        ``d q``, ``A D``); every input and output of this class stays in ``x``. Used by the
        MPC to bring the output-bound slack, whose weight is ~1e4 times the moves', to the
        moves' scale (OSQP's own Ruiz equilibration leaves 127 of 1,684 such QPs unsolved at
        4000 iterations from a cold start, 79 with the slack scaled).
    **settings
        OSQP settings overriding :data:`DEFAULT_SETTINGS` (OSQP 1.x names: ``eps_abs``,
        ``eps_rel``, ``polishing``, ``warm_starting``, ``max_iter``, ``rho``, ...).
    """

    name = "osqp"

    def __init__(self, problem: QPProblem, var_scale: ArrayLike | None = None,
                 **settings: Any) -> None:
        self.settings = {**DEFAULT_SETTINGS, **settings}
        n, m = problem.n, problem.m
        self.n, self.m = n, m
        d: NDArray[np.float64] = (np.ones(n) if var_scale is None
                                  else np.asarray(var_scale, dtype=float).ravel())
        if d.shape != (n,) or not np.all(np.isfinite(d)) or not np.all(d > 0.0):
            raise ValueError(f"var_scale must have {n} positive finite entries")
        self._d = d
        self._scaled = not np.all(d == 1.0)
        self._Pr, self._Pc = _triu_pattern(n)
        Ar = np.repeat(np.arange(m), n)
        Ac = np.tile(np.arange(n), m)
        order = np.lexsort((Ar, Ac))  # CSC: column-major
        self._Ar, self._Ac = Ar[order], Ac[order]
        Ps, As = self._scale_P(problem.P), self._scale_A(problem.A)
        import osqp
        import scipy.sparse as sp

        P = sp.csc_matrix((Ps[self._Pr, self._Pc], (self._Pr, self._Pc)), shape=(n, n))
        A = sp.csc_matrix((As[self._Ar, self._Ac] if m else np.zeros(0),
                           (self._Ar, self._Ac)), shape=(m, n))
        # scipy drops nothing here (explicit entries from the coordinate form are kept)
        self._solver = osqp.OSQP()
        try:
            self._solver.setup(P, np.array(problem.q) * d, A, np.array(problem.l),
                               np.array(problem.u), **self.settings)
        except Exception as exc:  # osqp raises ValueError / OSQPException
            raise SolverError(f"OSQP setup failed: {exc}") from exc
        self._inf = float(self._solver.constant("OSQP_INFTY"))
        self.problem = problem
        # the extension's solver object behind osqp-python's wrapper (osqp >= 1.0: the same
        # object in 1.0.3 and 1.1.x), for the per-step calls; None: the public API only
        ext = getattr(self._solver, "_solver", None)
        self._ext = ext if all(hasattr(ext, a) for a in _EXT_CALLS) else None

    def _scale_P(self, P: ArrayLike) -> NDArray[np.float64]:
        Pd = np.asarray(P, dtype=float)
        return Pd * np.outer(self._d, self._d) if self._scaled else Pd

    def _scale_A(self, A: ArrayLike) -> NDArray[np.float64]:
        Ad = np.asarray(A, dtype=float)
        return Ad * self._d[None, :] if self._scaled and Ad.size else Ad

    # -- per-step interface -------------------------------------------------------------------
    def update(self, q: ArrayLike | None = None, l: ArrayLike | None = None,
               u: ArrayLike | None = None, P: ArrayLike | None = None,
               A: ArrayLike | None = None) -> None:
        """Update vectors (``q``, ``l``, ``u``) and / or matrix values (``P``, ``A``, dense).

        Bounds beyond ``+-OSQP_INFTY`` are clipped to it (OSQP's convention for no bound).
        """
        kw: dict[str, Any] = {}
        if q is not None:
            kw["q"] = np.asarray(q, dtype=float) * self._d
        if l is not None:
            kw["l"] = np.maximum(np.asarray(l, dtype=float), -self._inf)
        if u is not None:
            kw["u"] = np.minimum(np.asarray(u, dtype=float), self._inf)
        if kw:
            self._solver.update(**kw)
        if P is not None or A is not None:
            mk: dict[str, Any] = {}
            if P is not None:
                Pd = self._scale_P(P)
                mk["Px"] = np.ascontiguousarray(Pd[self._Pr, self._Pc])
            if A is not None and self.m:
                Ad = self._scale_A(A)
                mk["Ax"] = np.ascontiguousarray(Ad[self._Ar, self._Ac])
            if mk:
                self._solver.update(**mk)

    def update_vectors(self, q: NDArray[np.float64], l: NDArray[np.float64],
                       u: NDArray[np.float64]) -> None:
        """Per-step update of finite float64 vectors (bounds clipped to ``+-OSQP_INFTY``).

        Straight to the extension's ``update_data_vec`` where there is one: osqp-python's
        ``update`` looks ``OSQP_INFTY`` up twice through ``importlib`` and fills a cache for
        its derivatives (unused here), 19.4 us against 2.3 us per call (Hp = Hu = 5, measured
        with benchmarks/bench_mpc.py).
        """
        if self._scaled:
            q = q * self._d
        inf = self._inf
        l = np.maximum(l, -inf)
        u = np.minimum(u, inf)
        if self._ext is not None:
            self._ext.update_data_vec(q=q, l=l, u=u)
        else:
            self._solver.update(q=q, l=l, u=u)

    def warm_start(self, x: ArrayLike | None = None, y: ArrayLike | None = None) -> None:
        """Set the primal / dual starting point of the next solve."""
        self._solver.warm_start(x=None if x is None else np.asarray(x, dtype=float) / self._d,
                                y=None if y is None else np.asarray(y, dtype=float))

    def solve(self) -> QPSolution:
        """Solve the current problem; never raises for solver failures (see ``status``).

        Through the extension's ``solve`` where there is one: osqp-python's ``solve`` copies
        every field of the solver's info into a namespace per call (44 us against 6 us with
        reading the solution, Hp = Hu = 5, measured with benchmarks/bench_mpc.py).
        """
        t0 = time.perf_counter()
        try:
            ext = self._ext
            if ext is not None:
                ext.solve()
                info, sol = ext.info, ext.solution
                x, y = np.array(sol.x, dtype=float), np.array(sol.y, dtype=float)
            else:
                res = self._solver.solve(raise_error=False)
                info, x, y = res.info, np.array(res.x, dtype=float), np.array(res.y, dtype=float)
            status, it = map_status(info.status_val), int(info.iter)
        except Exception:  # a failing solve is reported, never propagated
            return QPSolution(QPStatus.FAILED, 0, time.perf_counter() - t0,
                              np.full(self.n, np.nan), None)
        dt = time.perf_counter() - t0
        if status is not QPStatus.SOLVED and not np.all(np.isfinite(x)):
            x = np.full(self.n, np.nan)
        elif self._scaled:
            x = x * self._d
        return QPSolution(status, it, dt, x, y)

    def solve_problem(self, problem: QPProblem) -> QPSolution:
        """Update all data from ``problem`` (same shapes) and solve."""
        check_same_shape(self, problem)
        self.update(q=problem.q, l=problem.l, u=problem.u, P=problem.P, A=problem.A)
        return self.solve()
