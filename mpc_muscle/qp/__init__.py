"""QP layer: problem / solution dataclasses, backends and MPC condensing (Eq. 5.43-5.47)."""

from .box_active_set import BoxActiveSet
from .condensing import (
    Condensed,
    output_prediction_matrices,
    prediction_matrices,
    qp_matrices,
    weights,
)
from .osqp_backend import OSQPBackend
from .problem import QPProblem
from .qpsolvers_backend import QpsolversBackend, available_solvers
from .solution import QPSolution, QPStatus

__all__ = [
    "BoxActiveSet",
    "Condensed",
    "OSQPBackend",
    "QPProblem",
    "QPSolution",
    "QPStatus",
    "QpsolversBackend",
    "available_solvers",
    "make_backend",
    "output_prediction_matrices",
    "prediction_matrices",
    "qp_matrices",
    "weights",
]


def make_backend(problem: QPProblem, solver: str = "osqp", **settings: object) -> object:
    """Backend by name: ``"osqp"`` (stateful) or ``"qpsolvers:<name>"`` / ``"<name>"``."""
    if solver == "osqp":
        return OSQPBackend(problem, **settings)
    name = solver.split(":", 1)[1] if solver.startswith("qpsolvers:") else solver
    return QpsolversBackend(problem, name, **settings)
