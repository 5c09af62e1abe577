"""QP layer: problem / solution dataclasses, backends and MPC condensing (Eq. 5.43-5.47)."""

from .backend import EXACT_BOX_SOLVERS, BoxQPBackend, QPBackend, make_backend, parse_solver
from .box_active_set import BoxActiveSet
from .certificate import DualityCertificate
from .certified import CERTIFY_TOL, CertifiedSolution, CertifiedSolver
from .condensing import (
    Condensed,
    output_prediction_matrices,
    prediction_matrices,
    qp_matrices,
    weights,
)
from .exact_backend import ExactDenseBackend
from .osqp_backend import OSQPBackend
from .problem import QPProblem
from .qpsolvers_backend import QpsolversBackend, available_solvers
from .solution import QPSolution, QPStatus

__all__ = [
    "CERTIFY_TOL",
    "EXACT_BOX_SOLVERS",
    "BoxActiveSet",
    "BoxQPBackend",
    "CertifiedSolution",
    "CertifiedSolver",
    "Condensed",
    "DualityCertificate",
    "ExactDenseBackend",
    "OSQPBackend",
    "QPBackend",
    "QPProblem",
    "QPSolution",
    "QPStatus",
    "QpsolversBackend",
    "available_solvers",
    "make_backend",
    "output_prediction_matrices",
    "parse_solver",
    "prediction_matrices",
    "qp_matrices",
    "weights",
]

