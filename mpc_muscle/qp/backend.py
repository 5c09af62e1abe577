"""The QP backend protocol and the one factory that maps a solver name to a backend.

qpsolvers' layering: callers hand a :class:`~mpc_muscle.qp.problem.QPProblem` to a backend and
get a :class:`~mpc_muscle.qp.solution.QPSolution` back; osqp-python's lifecycle: a backend is
set up once for a problem's pattern, then updated in place every step (vectors, and matrix
values when the model changes) and warm-started. The backends import only the problem, the
solution and :mod:`~mpc_muscle.qp.dense` (their shared dense data), never this factory. Callers
never parse solver names or touch a library's handles: :func:`parse_solver` validates a name,
:func:`make_backend` builds it.

Names: ``"osqp"`` (stateful OSQP), ``"daqp"`` (exact dual active set, dense), ``"active-set"``
(exact primal-dual active set for box-constrained QPs, ``A = I``), ``"qpsolvers:<name>"`` (any
solver installed for qpsolvers; a bare installed name is accepted too). The MPC's own exact
paths (``"active-set"`` with a cache of affine laws, ``"explicit"`` with all of them built) work
on the parametric box QP of :class:`~mpc_muscle.qp.box_active_set.BoxActiveSet` directly, not
through this protocol, because they key their cache on the parameter vector.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .box_active_set import solve_box_qp
from .dense import DenseQPData, check_same_shape
from .problem import QPProblem
from .solution import QPSolution, QPStatus

__all__ = [
    "EXACT_BOX_SOLVERS",
    "BoxQPBackend",
    "DenseQPData",
    "QPBackend",
    "check_same_shape",
    "make_backend",
    "parse_solver",
]

#: solver names of the MPC's exact parametric box-QP paths (input bounds only)
EXACT_BOX_SOLVERS = ("active-set", "explicit")


@runtime_checkable
class QPBackend(Protocol):
    """What a QP backend offers: set up on a problem at construction, then per step."""

    name: str
    n: int
    m: int

    def update(self, q: ArrayLike | None = None, l: ArrayLike | None = None,
               u: ArrayLike | None = None, P: ArrayLike | None = None,
               A: ArrayLike | None = None) -> None:
        """Replace vectors and / or matrix values (same shapes and patterns)."""

    def update_vectors(self, q: NDArray[np.float64], l: NDArray[np.float64],
                       u: NDArray[np.float64]) -> None:
        """Per-step update of ``q``, ``l``, ``u`` (finite float64 arrays)."""

    def warm_start(self, x: ArrayLike | None = None, y: ArrayLike | None = None) -> None:
        """Primal / dual starting point of the next solve (ignored where not supported)."""

    def solve(self) -> QPSolution:
        """Solve the current problem; failures are reported in ``status``, never raised."""

    def solve_problem(self, problem: QPProblem) -> QPSolution:
        """Update all data from ``problem`` (same shapes) and solve."""


def parse_solver(solver: Any) -> str:
    """Return the canonical name of ``solver`` (see the module docs).

    ``ValueError`` listing the names for an unknown ``solver``. ``"qpsolvers:<name>"`` and a
    bare qpsolvers name both become ``"qpsolvers:<name>"``.
    """
    if not isinstance(solver, str):
        raise ValueError(f"solver must be a string, got {solver!r}")
    if solver in ("osqp", "daqp", *EXACT_BOX_SOLVERS):
        return solver
    from .qpsolvers_backend import available_solvers

    name = solver.split(":", 1)[1] if solver.startswith("qpsolvers:") else solver
    names = available_solvers()
    if name not in names:
        raise ValueError(f"solver must be 'osqp', 'daqp', 'active-set', 'explicit' or one of "
                         f"the qpsolvers solvers {names} (as 'qpsolvers:<name>'), got "
                         f"{solver!r}")
    return f"qpsolvers:{name}"


def make_backend(problem: QPProblem, solver: str = "osqp", **settings: Any) -> QPBackend:
    """Return the backend called ``solver`` (see :func:`parse_solver`), set up on ``problem``.

    ``settings`` go to the backend (OSQP settings such as ``eps_abs``; qpsolvers options;
    ``var_scale`` for OSQP's variable scaling).
    """
    name = parse_solver(solver)
    if name == "osqp":
        from .osqp_backend import OSQPBackend

        return OSQPBackend(problem, **settings)
    if name == "daqp":
        from .exact_backend import ExactDenseBackend

        return ExactDenseBackend(problem)
    if name == "active-set":
        return BoxQPBackend(problem)
    if name == "explicit":
        raise ValueError("solver='explicit' is the MPC's precomputed parametric box QP, not a "
                         "general backend; use 'active-set' or 'daqp'")
    from .qpsolvers_backend import QpsolversBackend

    return QpsolversBackend(problem, name.split(":", 1)[1], **settings)


class BoxQPBackend(DenseQPData):
    """Exact active-set solver for box-constrained QPs (``A`` the identity, finite bounds).

    Each solve is warm-started from the previous active set
    (:func:`~mpc_muscle.qp.box_active_set.solve_box_qp`).
    """

    name = "active-set"

    def __init__(self, problem: QPProblem) -> None:
        n = problem.n
        if problem.m != n or not np.array_equal(problem.A, np.eye(n)):
            raise ValueError("the active-set backend solves box QPs: A must be the identity")
        super().__init__(problem)
        self._key: tuple[int, ...] | None = None

    def update(self, q: ArrayLike | None = None, l: ArrayLike | None = None,
               u: ArrayLike | None = None, P: ArrayLike | None = None,
               A: ArrayLike | None = None) -> None:
        """Replace vectors and / or ``P`` (``A`` must stay the identity)."""
        if A is not None and not np.array_equal(np.asarray(A), np.eye(self.n)):
            raise ValueError("the active-set backend solves box QPs: A must be the identity")
        super().update(q=q, l=l, u=u, P=P)

    def update_vectors(self, q: NDArray[np.float64], l: NDArray[np.float64],
                       u: NDArray[np.float64]) -> None:
        """Per-step update of ``q``, ``l``, ``u``."""
        self.update(q=q, l=l, u=u)

    def warm_start(self, x: ArrayLike | None = None, y: ArrayLike | None = None) -> None:
        """Start from the active set the multipliers ``y`` point at (or from all free)."""
        if y is None:
            self._key = None
        else:
            yy = np.asarray(y, dtype=float)
            self._key = tuple(int(np.sign(v)) for v in yy)

    def solve(self) -> QPSolution:
        """Exact solution; ``FAILED`` for infinite bounds or non-finite data."""
        import time

        t0 = time.perf_counter()
        if not (np.all(np.isfinite(self._l)) and np.all(np.isfinite(self._u))
                and np.all(np.isfinite(self._q)) and np.all(self._l < self._u)):
            return QPSolution(QPStatus.FAILED, 0, time.perf_counter() - t0,
                              np.full(self.n, np.nan))
        v, key, it = solve_box_qp(self._P, self._q, self._l, self._u, self._key)
        self._key = key
        g = self._P @ v + self._q
        y = np.where(np.asarray(key) != 0, -g, 0.0)     # multipliers, OSQP's sign convention
        return QPSolution(QPStatus.SOLVED, it, time.perf_counter() - t0, v, y)

    def solve_problem(self, problem: QPProblem) -> QPSolution:
        """Update all data from ``problem`` and solve."""
        self.update(q=problem.q, l=problem.l, u=problem.u, P=problem.P, A=problem.A)
        return self.solve()
