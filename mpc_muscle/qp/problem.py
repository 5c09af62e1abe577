"""The quadratic program exchanged between the controllers and the QP backends.

``minimise 0.5 x^T P x + q^T x  subject to  l <= A x <= u`` (OSQP's form; the condensed MPC
QP of Eq. 5.46-5.47 written with ``P = 2 H`` and ``q = -G``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


def _vec(name: str, v: ArrayLike, n: int) -> NDArray[np.float64]:
    a = np.array(v, dtype=float).ravel()
    if a.shape != (n,):
        raise ValueError(f"{name} must have {n} entries, got {a.size}")
    if np.any(np.isnan(a)):
        raise ValueError(f"{name} must not contain NaN")
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class QPProblem:
    """Convex QP ``min 0.5 x^T P x + q^T x  s.t.  l <= A x <= u``.

    Attributes
    ----------
    P : ndarray, shape ``(n, n)``
        Symmetric positive semi-definite Hessian (dense; both triangles stored).
    q : ndarray, shape ``(n,)``
        Linear cost.
    A : ndarray, shape ``(m, n)``
        Constraint matrix (``m = 0`` for an unconstrained problem).
    l, u : ndarray, shape ``(m,)``
        Lower and upper constraint bounds; ``-inf`` / ``+inf`` for one-sided rows.
    """

    P: NDArray[np.float64]
    q: NDArray[np.float64]
    A: NDArray[np.float64]
    l: NDArray[np.float64]
    u: NDArray[np.float64]

    def __post_init__(self) -> None:
        P = np.array(self.P, dtype=float)
        if P.ndim != 2 or P.shape[0] != P.shape[1] or P.shape[0] == 0:
            raise ValueError(f"P must be a non-empty square matrix, got shape {P.shape}")
        if not np.all(np.isfinite(P)):
            raise ValueError("P must contain only finite values")
        if not np.allclose(P, P.T, rtol=1e-10, atol=1e-12 * max(1.0, float(np.abs(P).max()))):
            raise ValueError("P must be symmetric")
        n = P.shape[0]
        A = np.array(self.A, dtype=float)
        if A.size == 0:
            A = np.zeros((0, n))
        if A.ndim != 2 or A.shape[1] != n:
            raise ValueError(f"A must have shape (m, {n}), got {A.shape}")
        if not np.all(np.isfinite(A)):
            raise ValueError("A must contain only finite values")
        m = A.shape[0]
        q = _vec("q", self.q, n)
        if not np.all(np.isfinite(q)):
            raise ValueError("q must contain only finite values")
        lo = _vec("l", self.l, m)
        hi = _vec("u", self.u, m)
        if np.any(lo > hi):
            raise ValueError("l must be <= u for every constraint row")
        P.setflags(write=False)
        A.setflags(write=False)
        for k, v in (("P", P), ("q", q), ("A", A), ("l", lo), ("u", hi)):
            object.__setattr__(self, k, v)

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return int(self.P.shape[0])

    @property
    def m(self) -> int:
        """Number of constraint rows."""
        return int(self.A.shape[0])

    def with_vectors(self, q: ArrayLike | None = None, l: ArrayLike | None = None,
                     u: ArrayLike | None = None) -> QPProblem:
        """Return a copy with new ``q``, ``l`` and / or ``u`` (same matrices)."""
        # array-likes: __post_init__ converts and checks them (the fields then hold ndarrays)
        vectors: dict[str, Any] = {"q": self.q if q is None else q, "l": self.l if l is None else l,
                                   "u": self.u if u is None else u}
        return replace(self, **vectors)

    def objective(self, x: ArrayLike) -> float:
        """``0.5 x^T P x + q^T x``."""
        xv = np.asarray(x, dtype=float)
        return float(0.5 * xv @ self.P @ xv + self.q @ xv)

    def max_violation(self, x: ArrayLike) -> float:
        """Largest constraint violation ``max(l - A x, A x - u, 0)``."""
        if self.m == 0:
            return 0.0
        Ax = self.A @ np.asarray(x, dtype=float)
        return float(max(0.0, np.max(self.l - Ax), np.max(Ax - self.u)))
