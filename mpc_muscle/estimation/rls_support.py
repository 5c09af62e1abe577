"""What :class:`~.rls.RLS` needs besides the recursion.

Its diagnostics record :class:`RLSInfo`, the checks of its constructor arguments and the
triangular / covariance helpers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, cast

import numpy as np
from numpy.typing import NDArray

from .._validate import finite_array, finite_float, positive_int

__all__ = [
    "DEFAULT_TRACE_FACTOR",
    "RLSInfo",
    "RLSSettings",
    "covariance_matrix",
    "frozen_copy",
    "kept_sign",
    "new_prior",
    "project",
    "refactor_period",
    "solve_upper",
    "trace_bound",
    "window_length",
]

#: Default covariance bound, as a multiple of ``trace(P0)`` (only reachable with forgetting).
DEFAULT_TRACE_FACTOR = 10.0


@dataclass(frozen=True, slots=True)
class RLSInfo:
    """Diagnostics of the last :meth:`~.rls.RLS.update` call.

    Attributes
    ----------
    k : int
        Number of accepted samples since construction or :meth:`~.rls.RLS.reset`.
    ok : bool
        ``True`` when the last sample was accepted (``False`` before the first update too).
    status : str
        ``"initial"`` (no update yet), ``"ok"``, ``"rejected_nonfinite"`` (state unchanged),
        ``"rejected_outlier"`` (the innovation test refused the sample; state unchanged),
        ``"outlier_restart"`` (the test accepted a persistent change after refusing it: the
        sample is not learnt from; regressors should be re-synchronised with measurements),
        ``"trace_rescaled"`` or ``"trace_reset"`` (the covariance bound acted), or
        ``"covariance_reset"`` (``max_trace = inf`` and ``trace(P)`` passed 1e100, the onset of
        an overflow: ``P`` was re-initialised to ``P0``, ``theta`` kept).
    error : float
        A-priori prediction error ``eps(k) = y(k) - phi(k)^T theta(k-1)`` of the last accepted
        sample, Eq. 5.23 [unit of ``y``, e.g. mm]; ``nan`` before the first one.
    rejected : int
        Number of rejected samples (non-finite or outliers).
    outliers : int
        Of those, samples refused by the innovation test.
    trace_events : int
        Number of times the covariance bound (or the blow-up guard) rescaled or reset ``P``.
    projected : bool
        ``True`` when the returned ``theta`` differs from the least-squares estimate because of
        the parameter projection.
    refactorizations : int
        Number of QR factorisations of the window estimator (one per accepted sample).
    """

    k: int
    ok: bool
    status: str
    error: float
    rejected: int
    trace_events: int
    projected: bool
    refactorizations: int
    outliers: int = 0


@dataclass(frozen=True)
class RLSSettings:
    """What an :class:`~mpc_muscle.estimation.rls.RLS` was configured with (``RLS.settings``).

    Read-only arrays; ``theta0`` is the prior of the last ``reset``. ``sign`` is the kept sign
    of ``theta[sign_index]`` (0.0 without one); ``inv_forgetting`` is ``1 / forgetting`` as the
    update multiplies by it; ``check_trace``: the ``max_trace`` bound is tested (forgetting
    < 1 and a finite bound). ``compiled``: the standard update runs compiled (the ``compiled``
    argument and numba, no window); ``refactor_every``: the (unused) argument, None without a
    window.
    """

    theta0: NDArray[np.float64]
    P0: NDArray[np.float64]
    forgetting: float
    inv_forgetting: float
    window: int | None
    max_trace: float
    check_trace: bool
    on_trace: str
    sign_index: int | None
    sign: float
    min_abs: float
    projection: Callable[[NDArray[np.float64]], Any] | None
    innovation_gate: Any
    compiled: bool = False
    refactor_every: int | None = None


def frozen_copy(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return a read-only copy of ``a``."""
    c = np.array(a, dtype=float)
    c.setflags(write=False)
    return c


def solve_upper(R: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``R^-1 b`` for an upper-triangular ``R`` (LAPACK trtrs)."""
    from scipy.linalg import solve_triangular  # loaded on use (~0.2 s at import)

    return np.asarray(solve_triangular(R, b, lower=False, check_finite=False))


def window_covariance(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return ``P = F^-1 = R^-1 R^-T`` (exactly symmetric), shape ``(n, n)``.

    ``R`` ``(n, n)`` is the upper-triangular square root ``R^T R = F`` of the window estimator
    (:class:`~.rls.RLS` with ``window``).
    """
    Ri = solve_upper(R, np.eye(R.shape[0]))
    P = Ri @ Ri.T
    return cast("NDArray[np.float64]", 0.5 * (P + P.T))


def covariance_matrix(name: str, value: Any, n: int) -> NDArray[np.float64]:
    """Return ``P0`` as a symmetric positive-definite ``(n, n)`` matrix or raise ValueError.

    ``value``: a scalar ``zeta > 0`` (``zeta I``), a positive ``(n,)`` vector (a diagonal) or a
    symmetric positive-definite ``(n, n)`` matrix.
    """
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be a positive scalar, ({n},) vector or ({n}, {n}) SPD matrix, "
            f"got {value!r}"
        ) from None
    if a.ndim == 0:
        zeta = finite_float(name, float(a), lo=0.0, lo_open=True)
        return zeta * np.eye(n)
    if a.ndim == 1:
        if a.shape != (n,) or not np.all(np.isfinite(a)) or not np.all(a > 0.0):
            raise ValueError(
                f"{name} as a vector must have shape ({n},) with finite entries in (0, inf), "
                f"got {a!r}"
            )
        return np.diag(a)
    if a.shape != (n, n) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite ({n}, {n}) matrix, got shape {a.shape}")
    scale = float(np.max(np.abs(a))) if a.size else 0.0
    if not np.allclose(a, a.T, rtol=0.0, atol=1e-12 * max(scale, 1e-300)):
        raise ValueError(f"{name} must be symmetric positive definite, got a non-symmetric matrix")
    a = 0.5 * (a + a.T)
    try:
        np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        raise ValueError(
            f"{name} must be symmetric positive definite (all eigenvalues in (0, inf))"
        ) from None
    return cast("NDArray[np.float64]", a)


def window_length(window: int | None, n: int, lam: float, forgetting: Any) -> int | None:
    """Return the window ``L >= n`` [samples] or None.

    A window needs ``lam = 1`` (no forgetting). With a window, scipy.linalg (its solver) is
    imported here, at construction, so that no update pays the import.
    """
    if window is None:
        return None
    L = positive_int("window", window, minimum=n)
    if lam != 1.0:
        raise ValueError(
            f"forgetting must be 1.0 when window is set (window = {L} samples); "
            f"a rectangular window and exponential forgetting are alternatives, "
            f"got forgetting = {forgetting!r}"
        )
    import scipy.linalg  # noqa: F401 - the window form's solver (solve_upper), loaded now
    return L


def trace_bound(max_trace: float | None, tr0: float) -> float:
    """Return the covariance bound on ``trace(P)``.

    ``DEFAULT_TRACE_FACTOR tr0`` for None, else in ``[tr0, inf]``.
    """
    if max_trace is None:
        return DEFAULT_TRACE_FACTOR * tr0
    try:
        mt = float(max_trace)
    except (TypeError, ValueError):
        raise ValueError(f"max_trace must be a real number, got {max_trace!r}") from None
    if math.isnan(mt) or mt < tr0:
        raise ValueError(
            f"max_trace must be in [trace(P0), inf] = [{tr0:g}, inf], got {max_trace!r}"
        )
    return mt


def kept_sign(sign_index: int | None, min_abs: float,
              theta0: NDArray[np.float64]) -> tuple[int | None, float]:
    """``(sign_index, sign of theta0[sign_index])``, ``(None, 1.0)`` without a sign index."""
    if sign_index is None:
        if min_abs != 0.0:
            raise ValueError("min_abs needs sign_index (the parameter it applies to)")
        return None, 1.0
    i = positive_int("sign_index", sign_index, minimum=0, maximum=theta0.size - 1)
    s = float(theta0[i])
    if s == 0.0:
        raise ValueError(
            f"theta0[sign_index] must be non-zero (its sign is kept), "
            f"got theta0[{i}] = 0"
        )
    return i, math.copysign(1.0, s)


def new_prior(theta0: Any, n: int, sign_index: int | None,
              sign: float) -> NDArray[np.float64]:
    """Return a checked copy of the prior ``theta0`` of :meth:`~.rls.RLS.reset`, shape ``(n,)``.

    The prior must keep the sign of ``theta0[sign_index]``.
    """
    t = finite_array("theta0", theta0, ndim=1)
    if t.shape != (n,):
        raise ValueError(f"theta0 must have shape ({n},), got {t.shape}")
    if sign_index is not None and t[sign_index] * sign <= 0.0:
        raise ValueError(
            f"theta0[{sign_index}] must keep the sign of the original theta0 "
            f"({'+' if sign > 0 else '-'}), got {t[sign_index]!r}"
        )
    return cast("NDArray[np.float64]", t.copy())


def project(theta: NDArray[np.float64], sign_index: int | None, sign: float, min_abs: float,
            projection: Callable[[NDArray[np.float64]], Any] | None
            ) -> tuple[NDArray[np.float64], bool]:
    """``(projected theta, whether it changed)``; ``theta`` (shape ``(n,)``) is not modified.

    The sign projection ``theta_i <- s max(s theta_i, m)`` (``i = sign_index``, ``s = sign``,
    ``m = min_abs``), then the caller's ``projection``.
    """
    th = theta.copy()
    projected = False
    i = sign_index
    if i is not None and th[i] * sign < min_abs:
        # keep the sign of theta0[i] and |theta[i]| >= min_abs (a controller divides by it)
        th[i] = sign * min_abs if min_abs > 0.0 else 0.0
        projected = True
    if projection is not None:
        out = np.asarray(projection(th.copy()), dtype=float)
        if out.shape != theta.shape:
            raise ValueError(
                f"projection must return shape ({theta.size},), got {out.shape}"
            )
        if not np.array_equal(out, th):
            projected = True
        th = out
    return th, projected


def refactor_period(refactor_every: int | None, L: int | None) -> int:
    """Return the (legacy) refactorisation period: 0 without a window, else ``>= 1`` (default 1)."""
    if L is None:
        return 0
    if refactor_every is None:
        return 1
    return positive_int("refactor_every", refactor_every, minimum=1)
