"""Any solver installed for qpsolvers, by name, behind the same interface as OSQP's backend.

Stateless (the problem is handed to qpsolvers at every solve): meant for comparisons and
independent references, not for the 10 ms control loop.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import one_of
from .problem import QPProblem
from .solution import QPSolution, QPStatus

Array = NDArray[np.float64]


def available_solvers() -> list[str]:
    """Names of the QP solvers qpsolvers can use here."""
    import qpsolvers

    return list(qpsolvers.available_solvers)


class QpsolversBackend:
    """Solve :class:`QPProblem` instances with ``qpsolvers.solve_problem(solver=name)``.

    Parameters
    ----------
    problem : QPProblem
        Initial problem (its vectors are replaced by :meth:`update`).
    solver : str
        A name from :func:`available_solvers` (e.g. ``"quadprog"``, ``"daqp"``).
    **options
        Forwarded to the solver through qpsolvers.
    """

    def __init__(self, problem: QPProblem, solver: str, **options: Any) -> None:
        one_of("solver", solver, available_solvers())   # the installed qpsolvers solvers
        self.name = f"qpsolvers:{solver}"
        self.solver = solver
        self.options = options
        self.problem = problem
        self.n, self.m = problem.n, problem.m
        self._x0: Array | None = None

    def update(self, q: ArrayLike | None = None, l: ArrayLike | None = None,
               u: ArrayLike | None = None, P: ArrayLike | None = None,
               A: ArrayLike | None = None) -> None:
        """Replace parts of the problem (validated through :class:`QPProblem`)."""
        pr = self.problem
        # array-likes: QPProblem.__post_init__ converts and checks them
        parts: dict[str, Any] = {"P": pr.P if P is None else P, "q": pr.q if q is None else q,
                                 "A": pr.A if A is None else A, "l": pr.l if l is None else l,
                                 "u": pr.u if u is None else u}
        self.problem = QPProblem(**parts)

    def update_vectors(self, q: ArrayLike, l: ArrayLike, u: ArrayLike) -> None:
        """Per-step update of ``q``, ``l``, ``u``."""
        self.update(q=q, l=l, u=u)

    def warm_start(self, x: ArrayLike | None = None, y: ArrayLike | None = None) -> None:
        """Set the initial guess for solvers that accept one (ignored by the others)."""
        self._x0 = None if x is None else np.asarray(x, dtype=float)

    def solve(self) -> QPSolution:
        """Solve through qpsolvers; failures are reported in ``status``, never raised."""
        import qpsolvers

        pr = self.problem
        G, h = _inequalities(pr)
        # copies: some wrapped solvers (quadprog) need writable buffers
        qp = qpsolvers.Problem(np.array(pr.P), np.array(pr.q), G, h)
        t0 = time.perf_counter()
        try:
            sol = qpsolvers.solve_problem(qp, solver=self.solver, **self.options)
        except Exception:
            return QPSolution(QPStatus.FAILED, 0, time.perf_counter() - t0,
                              np.full(pr.n, np.nan))
        dt = time.perf_counter() - t0
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            return QPSolution(QPStatus.FAILED, 0, dt, np.full(pr.n, np.nan))
        y = None
        if sol.z is not None and pr.m:
            zz = np.asarray(sol.z, dtype=float)
            up, lo = zz[: len(_finite_rows(pr.u))], zz[len(_finite_rows(pr.u)):]
            y = np.zeros(pr.m)
            y[_finite_rows(pr.u)] += up
            y[_finite_rows(-pr.l)] -= lo
        it = int(sol.extras.get("iter", 0)) if isinstance(sol.extras, dict) else 0
        return QPSolution(QPStatus.SOLVED, it, dt, np.asarray(sol.x, dtype=float), y)

    def solve_problem(self, problem: QPProblem) -> QPSolution:
        """Solve ``problem`` (replacing the stored one)."""
        self.problem = problem
        return self.solve()


def _finite_rows(b: Array) -> NDArray[np.intp]:
    # |b| >= 1e30 is OSQP's "infinity" and means no bound here too
    return np.flatnonzero(np.isfinite(b) & (np.abs(b) < 1e30))


def _inequalities(pr: QPProblem) -> tuple[Array | None, Array | None]:
    """``l <= A x <= u`` as ``G x <= h`` (rows with infinite bounds dropped)."""
    iu, il = _finite_rows(pr.u), _finite_rows(-pr.l)
    if iu.size + il.size == 0:
        return None, None
    G = np.vstack([pr.A[iu], -pr.A[il]])
    h = np.concatenate([pr.u[iu], -pr.l[il]])
    return G, h
