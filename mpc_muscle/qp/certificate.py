"""A posteriori error bound of an approximate QP solution from its duality gap.

For the strictly convex QP ``min f(x) = 0.5 x^T P x + q^T x  s.t.  l <= A x <= u`` with
optimum ``x*`` and any multipliers ``y`` (OSQP's sign convention), the dual function

    g(y) = -0.5 w^T P^-1 w - sum_i (u_i max(y_i, 0) - l_i max(-y_i, 0)),   w = q + A^T y,

is a lower bound of ``f(x*)`` (weak duality; components of ``y`` that point at an infinite bound
are set to zero first, which keeps ``g`` finite). For a feasible ``x`` the optimality of ``x*``
gives ``0.5 ||x - x*||_P^2 <= f(x) - f(x*) <= f(x) - g(y) = gap``, hence for any component

    |x_j - x*_j| <= sqrt(2 gap (P^-1)_jj)                       (Cauchy-Schwarz in the P norm).

An iterative solver's answer (OSQP stops on residuals, which do not bound the error of ``x`` on
ill-conditioned or degenerate problems) is accepted only when this bound is small.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: |bound| at or beyond this means "no bound" (OSQP's infinity).
_INF = 1e30


class DualityCertificate:
    """Error bound of approximate solutions of QPs that share the Hessian ``P``.

    Holds ``L^-1`` of the Cholesky factor ``P = L L^T`` (``r^T P^-1 r = |L^-1 r|^2``, and the
    diagonal of ``P^-1``): the MPC's Hessians are small and dense, and one product with it
    costs less than a call of a triangular solver (scipy's ``cho_solve`` took ~40 us a step).

    Parameters
    ----------
    P : ndarray, shape ``(n, n)``
        Symmetric positive definite Hessian.

    Raises
    ------
    ValueError
        ``P`` is not positive definite.
    """

    def __init__(self, P: Array) -> None:
        P = np.array(P, dtype=float)
        try:
            L = np.linalg.cholesky(P)
        except np.linalg.LinAlgError:
            raise ValueError("P must be positive definite for the duality certificate") from None
        self.P = P
        Li: Array = np.tril(np.linalg.inv(L))
        #: ``L^-1`` (lower triangular) and ``P^-1 = L^-T L^-1``
        self.Li = self._Li = Li
        self.pinv: Array = Li.T @ Li
        self._pinv_diag: Array = np.einsum("ij,ij->j", Li, Li)   # diag(L^-T L^-1)

    @property
    def pinv_diag(self) -> Array:
        """The diagonal of ``P^-1``."""
        return self._pinv_diag

    def pinv_norm2(self, r: Array) -> float:
        """``r^T P^-1 r``."""
        w = self._Li @ r
        return float(w @ w)

    def gap(self, q: Array, A: Array, l: Array, u: Array, x: Array, y: Array) -> float:
        """``f(x) - g(y)`` [cost units] for a feasible ``x``, in cancellation-free form.

        With the dual residual ``r = P x + q + A^T y`` the gap is
        ``0.5 r^T P^-1 r + sum_i y_i+ (u_i - (A x)_i) + y_i- ((A x)_i - l_i)``: a sum of
        non-negative terms (for feasible ``x``), each as small as the residuals, instead of
        the difference of two numbers of the size of the cost (whose rounding, ~1e-11 for
        the MPC's costs, would hide errors of 1e-6 V).
        """
        return self._gap(q, A, l, u, x, y, A @ x)

    def _gap(self, q: Array, A: Array, l: Array, u: Array, x: Array, y: Array,
             Ax: Array) -> float:
        # multipliers pointing at an infinite bound are set to zero (g stays finite)
        yy = np.where(((y > 0.0) & (u >= _INF)) | ((y < 0.0) & (l <= -_INF)), 0.0, y)
        r = self.P @ x
        r += q
        r += yy @ A
        yp, ym = np.maximum(yy, 0.0), np.minimum(yy, 0.0)
        # the bounds clipped to +-_INF: a zero multiplier times an infinite slack is 0, not NaN
        comp = float(yp @ (np.minimum(u, _INF) - Ax) + ym @ (np.maximum(l, -_INF) - Ax))
        gap = 0.5 * self.pinv_norm2(r) + max(comp, 0.0)
        return gap if math.isfinite(gap) else math.inf

    def bound(self, q: Array, A: Array, l: Array, u: Array, x: Array, y: Array,
              index: int = 0, max_violation: float = 1e-8) -> float:
        """Bound on ``|x_index - x*_index|``.

        ``inf`` when ``x`` is not feasible to ``max_violation`` (absolute, on the rows of ``A``)
        or the data are not finite.
        """
        # one sum for both finiteness tests (an overflow to inf only refuses a certificate)
        if not math.isfinite(float(x.sum()) + float(y.sum())):
            return math.inf
        Ax = A @ x
        viol = max(float(np.max(l - Ax, initial=0.0)), float(np.max(Ax - u, initial=0.0)))
        if not viol <= max_violation:
            return math.inf
        return math.sqrt(2.0 * self._gap(q, A, l, u, x, y, Ax) * self._pinv_diag[index])
