"""Result of one QP solve, with the backend's status mapped to ours."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


class QPStatus(str, enum.Enum):
    """Solver status, common to every backend (OSQP's list, which is the longest)."""

    SOLVED = "solved"
    SOLVED_INACCURATE = "solved_inaccurate"
    PRIMAL_INFEASIBLE = "primal_infeasible"
    PRIMAL_INFEASIBLE_INACCURATE = "primal_infeasible_inaccurate"
    DUAL_INFEASIBLE = "dual_infeasible"
    DUAL_INFEASIBLE_INACCURATE = "dual_infeasible_inaccurate"
    MAX_ITER_REACHED = "max_iter_reached"
    TIME_LIMIT_REACHED = "time_limit_reached"
    NON_CONVEX = "non_convex"
    INTERRUPTED = "interrupted"
    UNSOLVED = "unsolved"
    FAILED = "failed"  # any other failure (exception, no solution returned)


@dataclass
class QPSolution:
    """Solution of a :class:`~mpc_muscle.qp.problem.QPProblem`.

    Attributes
    ----------
    status : QPStatus
        Mapped solver status; only :attr:`QPStatus.SOLVED` counts as a solution.
    iterations : int
        Solver iterations (ADMM or active-set iterations; 0 when unknown).
    solve_time : float
        Wall time of the solve call [s].
    x : ndarray, shape ``(n,)``
        Primal solution (NaN-filled when no solution was found).
    y : ndarray, shape ``(m,)`` or None
        Constraint multipliers when the backend provides them (OSQP sign convention:
        positive at an active upper bound, negative at an active lower bound).
    """

    status: QPStatus
    iterations: int
    solve_time: float
    x: NDArray[np.float64]
    y: NDArray[np.float64] | None = None

    @property
    def ok(self) -> bool:
        """True when the status is :attr:`QPStatus.SOLVED` and ``x`` is finite."""
        return self.status is QPStatus.SOLVED and bool(np.all(np.isfinite(self.x)))
