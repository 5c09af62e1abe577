"""What the QP backends share, below the factory: the shape check and a dense copy of the data.

:func:`check_same_shape` is what a backend's ``solve_problem`` checks before it replaces all
the data; :class:`DenseQPData` is the base of the backends that keep a dense float copy of the
QP (the exact DAQP backend, the box active-set backend, the certified solver). The backends
import this module, the factory (:mod:`~mpc_muscle.qp.backend`) imports the backends: one way.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from .problem import QPProblem

__all__ = ["DenseQPData", "check_same_shape"]


class _Shaped(Protocol):
    n: int
    m: int


def check_same_shape(backend: _Shaped, problem: QPProblem) -> None:
    """Raise ``ValueError`` unless ``problem`` has the ``n`` and ``m`` of ``backend``.

    What a backend's ``solve_problem`` checks before it replaces all the data.
    """
    if problem.n != backend.n or problem.m != backend.m:
        raise ValueError(f"problem must have n = {backend.n} and m = {backend.m}, "
                         f"got n = {problem.n}, m = {problem.m}")


class DenseQPData:
    """A backend's own dense float copy of the QP data, ``_P``, ``_q``, ``_A``, ``_l``, ``_u``.

    Base of the backends that keep the data themselves: set from a :class:`QPProblem` at
    construction, replaced by :meth:`update` (each given part copied as a float array).

    Parameters
    ----------
    problem : QPProblem
        The first data; fixes ``n`` and ``m``.
    """

    def __init__(self, problem: QPProblem) -> None:
        self.n, self.m = problem.n, problem.m
        self._P = np.array(problem.P, dtype=float)
        self._A = np.array(problem.A, dtype=float)
        self._q = np.array(problem.q, dtype=float)
        self._l = np.array(problem.l, dtype=float)
        self._u = np.array(problem.u, dtype=float)

    def update(self, q: ArrayLike | None = None, l: ArrayLike | None = None,
               u: ArrayLike | None = None, P: ArrayLike | None = None,
               A: ArrayLike | None = None) -> None:
        """Replace vectors and / or (dense) matrices; ``None`` keeps a part."""
        for attr, v in (("_q", q), ("_l", l), ("_u", u), ("_P", P), ("_A", A)):
            if v is not None:
                setattr(self, attr, np.array(v, dtype=float))
