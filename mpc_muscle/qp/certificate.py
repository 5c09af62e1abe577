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
        from scipy.linalg import cho_factor, cho_solve  # loaded on use (~0.2 s at import)

        self._cho_solve = cho_solve
        P = np.asarray(P, dtype=float)
        try:
            self._cho = cho_factor(P, lower=True)
        except np.linalg.LinAlgError:
            raise ValueError("P must be positive definite for the duality certificate") from None
        self.P = P
        self._pinv_diag = np.diag(self._cho_solve(self._cho, np.eye(P.shape[0])))

    def gap(self, q: Array, A: Array, l: Array, u: Array, x: Array, y: Array) -> float:
        """``f(x) - g(y)`` [cost units] for a feasible ``x``, in cancellation-free form.

        With the dual residual ``r = P x + q + A^T y`` the gap is
        ``0.5 r^T P^-1 r + sum_i y_i+ (u_i - (A x)_i) + y_i- ((A x)_i - l_i)``: a sum of
        non-negative terms (for feasible ``x``), each as small as the residuals, instead of
        the difference of two numbers of the size of the cost (whose rounding, ~1e-11 for
        the MPC's costs, would hide errors of 1e-6 V).
        """
        yy = np.array(y, dtype=float)
        yy[(yy > 0.0) & (u >= _INF)] = 0.0
        yy[(yy < 0.0) & (l <= -_INF)] = 0.0
        Ax = A @ x
        r = self.P @ x + q + A.T @ yy
        yp, ym = np.maximum(yy, 0.0), np.maximum(-yy, 0.0)
        comp = float(yp @ np.where(yp > 0.0, u - Ax, 0.0) + ym @ np.where(ym > 0.0, Ax - l, 0.0))
        gap = 0.5 * float(r @ self._cho_solve(self._cho, r)) + max(comp, 0.0)
        return gap if math.isfinite(gap) else math.inf

    def bound(self, q: Array, A: Array, l: Array, u: Array, x: Array, y: Array,
              index: int = 0, max_violation: float = 1e-8) -> float:
        """Bound on ``|x_index - x*_index|``.

        ``inf`` when ``x`` is not feasible to ``max_violation`` (absolute, on the rows of ``A``)
        or the data are not finite.
        """
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            return math.inf
        Ax = A @ x
        viol = max(float(np.max(l - Ax, initial=0.0)), float(np.max(Ax - u, initial=0.0)))
        if viol > max_violation:
            return math.inf
        return math.sqrt(2.0 * self.gap(q, A, l, u, x, y) * self._pinv_diag[index])
