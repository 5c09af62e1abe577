"""Recursive least squares for online ARX parameter estimation (thesis section 5.5).

Two estimators behind one class :class:`RLS`:

* standard RLS with optional exponential forgetting ``lambda`` (Eq. 5.19-5.24), and
* rectangular-window RLS over the last ``L`` samples (Eq. 5.26-5.35, with the printed typos of
  Eq. 5.31, 5.33 and 5.35 corrected, SPEC section 5).

Both are exact recursive forms of a regularised batch least-squares problem (``P0^-1`` is the
prior information of ``theta0``), which the tests check sample by sample:

* standard: ``theta(k) = (P0^-1 + sum_i phi(i) phi(i)^T)^-1 (P0^-1 theta0 + sum_i phi(i) y(i))``,
* forgetting: the same with weights ``lambda^(k-i)`` on the data and ``lambda^k`` on ``P0^-1``,
* window: the same with the sums over ``i = k-L+1 .. k`` only.

The regression convention is the thesis's, ``y(k) = theta^T phi(k)`` (SPEC section 1), e.g.
``phi(k) = [l(k-1), l(k-2), u(k-1), u(k-2)]`` with ``l`` in mm and ``u`` in V (Eq. 5.36-5.38).
"""

from __future__ import annotations

import copy as _copy
import math
from collections.abc import Callable
from typing import Literal, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_array, finite_float
from . import rls_standard as _rs
from .outliers import InnovationGate
from .rls_support import DEFAULT_TRACE_FACTOR as DEFAULT_TRACE_FACTOR  # re-exported; lives there
from .rls_support import (
    RLSInfo,
    RLSSettings,
    covariance_matrix,
    frozen_copy,
    kept_sign,
    new_prior,
    project,
    refactor_period,
    solve_upper,
    trace_bound,
    window_covariance,
    window_length,
)

__all__ = ["RLS", "RLSInfo", "RLSSettings"]

# Samples with |phi|^2 above this are treated as corrupt (they would overflow phi^T P phi).
_PHI_SQ_MAX = 1e150
_PHI_PRESCALE = 1e-160
_OUTCOME = {_rs.OK: "ok", _rs.TRACE_RESET: "trace_reset", _rs.TRACE_RESCALED: "trace_rescaled",
            _rs.COVARIANCE_RESET: "covariance_reset"}


class RLS:
    r"""Recursive least squares, standard / exponential forgetting / rectangular window.

    Standard RLS with forgetting factor ``lambda`` (Eq. 5.19-5.24; ``lambda = 1`` is the thesis
    algorithm)::

        eps(k)   = y(k) - phi(k)^T theta(k-1)                                   (5.23)
        K(k)     = P(k-1) phi(k) / (lambda + phi(k)^T P(k-1) phi(k))            (5.21)
        theta(k) = theta(k-1) + K(k) eps(k)                                     (5.22)
        P(k)     = (P(k-1) - K(k) phi(k)^T P(k-1)) / lambda                     (5.20)
        P(0)     = zeta I                                                       (5.24)

    Rectangular window of ``L`` samples (Eq. 5.26-5.35, corrected, SPEC section 5), with
    ``F(k) = P(k)^-1 = P0^-1 + sum_{i=k-L+1}^{k} phi(i) phi(i)^T``::

        H(k)     = F(k-1) - phi(k-L) phi(k-L)^T                          (5.31 corrected)
        F(k)     = H(k) + phi(k) phi(k)^T                                       (5.32)
        theta(k) = theta(k-1) + P(k) phi(k) [y(k) - phi(k)^T theta(k-1)]
                              - P(k) phi(k-L) [y(k-L) - phi(k-L)^T theta(k-1)]  (5.33 corrected)

    The window estimator is the square-root form of Eq. 5.27-5.33 (the same estimate as the
    recursion Eq. 5.33 in exact arithmetic): each accepted sample, Householder QR triangularises
    the stacked window problem ``[R0; Phi_L] theta ~ [R0 theta0; Y_L]`` (``R0^T R0 = P0^-1``;
    ``Phi_L``, ``Y_L`` the last L samples), ``R^T R = F(k)``, ``theta(k) = R^-1 z``. Cost: one
    QR of an ``(L + n) x (n + 1)`` matrix (~10-20 us for L = 100). Error: ``~ cond(F)^(1/2)``,
    nothing accumulating, against ``cond(F)`` for the information-matrix solve (4.2e-9 relative
    at ``cond(F) = 7e6`` against an exact rational reference) and worse for the Sherman-Morrison
    pair Eq. 5.34-5.35. Until ``L`` samples are accepted it equals standard RLS.

    Parameters
    ----------
    theta0 : array_like, shape (n,)
        Initial (prior) parameter vector ``theta(0)``; finite.
    P0 : float or array_like
        Initial covariance ``P(0)``: a scalar ``zeta > 0`` for ``zeta I`` (thesis: 1e3), a
        positive vector of shape ``(n,)`` for a diagonal, or a symmetric positive-definite matrix
        of shape ``(n, n)``. ``P0^-1`` is the weight of the prior ``theta0``.
    forgetting : float
        Exponential forgetting factor ``lambda`` in ``(0, 1]``; 1 = no forgetting. Typical
        tracking values are 0.95-0.995 (memory of about ``1 / (1 - lambda)`` samples).
    window : int or None
        Rectangular window length ``L`` [samples], ``L >= n``; ``None`` for standard RLS. A window
        and ``forgetting < 1`` are alternatives and cannot be combined.
    max_trace : float or None
        Bound on ``trace(P)`` against covariance wind-up under forgetting when the data are not
        exciting: exceeded after an update, the ``on_trace`` action is taken. Default
        ``10 * trace(P0)``, ``>= trace(P0)``; ``math.inf`` disables it (a guard still re-initialises
        ``P`` before it overflows, status ``"covariance_reset"``). Not checked without forgetting
        (standard or window), where ``P(k) <= P0`` (Loewner order) holds by construction.
    on_trace : {"rescale", "reset"}
        ``"rescale"`` (default) scales ``P`` so that ``trace(P) = max_trace`` (keeps its shape;
        while the bound is active the excited directions then adapt as with ``lambda = 1``);
        ``"reset"`` sets ``P = P0`` (keeps ``theta``).
    sign_index : int or None
        Index of a parameter whose sign must be kept (e.g. the input gain ``b1``); its sign is
        taken from ``theta0[sign_index]``, which must be non-zero.
    min_abs : float
        Minimum magnitude of ``theta[sign_index]`` (e.g. 1e-3), so that a controller dividing by
        the input gain never divides by about zero [unit of that parameter].
    projection : callable or None
        Extra projection ``theta -> theta`` (shape ``(n,)`` in and out), applied after the sign
        projection.
    refactor_every : int or None
        Accepted for compatibility and validated; unused (the window estimator runs QR per sample).
    innovation_gate : InnovationGate, optional
        Outlier test on the a-priori error ``eps(k)`` (:class:`~.outliers.InnovationGate`): a
        sample it refuses leaves the state unchanged (status ``"rejected_outlier"``). Default
        None (every finite sample is used, as in the thesis); the adaptive MPC's default
        estimator uses one.
    compiled : bool
        Run the standard update's arithmetic compiled by numba (default, ~1 us) rather than
        with numpy (:mod:`~.rls_standard`, the reference; also the path without numba).

    Attributes
    ----------
    theta, theta_unprojected : ndarray, shape (n,)
        Current estimate after projection / unconstrained least-squares estimate (copies).
    P : ndarray, shape (n, n)
        Current covariance ``P(k)`` (a copy), symmetric.
    n_params, forgetting, window, max_trace : int, float, int or None, float
        ``n``; ``lambda``; ``L`` [samples]; the covariance bound (``inf`` when disabled).
    k, rejected : int
        Numbers of accepted and of rejected samples.
    last_update_ok : bool
        Whether the last sample was accepted.
    last_error : float
        A-priori prediction error of the last accepted sample, Eq. 5.23 [unit of ``y``].
    info : RLSInfo
        Diagnostics of the last update.

    Notes
    -----
    *Robustness.* A sample with non-finite ``phi`` or ``y``, or ``|phi|^2 > 1e150`` (it would
    overflow the update), is rejected without a numpy warning: ``theta``, ``P`` and the window
    stay untouched, ``last_update_ok`` becomes ``False``, ``rejected`` grows by one. ``P`` stays
    exactly symmetric: every correction is the outer product of one vector with itself.

    *Thesis typos corrected* (SPEC section 5): Eq. 5.31 prints ``phi(k-L) y(k-L)`` for
    ``phi(k-L) phi(k-L)^T``; Eq. 5.33 lacks the ``+`` after ``theta(k-1)``; the downdate
    Eq. 5.35 must divide by ``1 - phi(k-L)^T P(k-1) phi(k-L)`` (printed ``1 + ...``).

    *Projection.* The recursion always runs on the unconstrained least-squares estimate (so the
    batch identities above keep holding); :attr:`theta` and the value returned by
    :meth:`update` are its projection. With ``sign_index=i, min_abs=m`` the projection is
    ``theta_i <- s * max(s * theta_i, m)``, ``s = sign(theta0_i)``.

    Examples
    --------
    >>> import numpy as np
    >>> from mpc_muscle.estimation import RLS          # also mm.RLS
    >>> rls = RLS([1.1209, 0.2517, 0.2564, 0.1995], P0=1e3, sign_index=2, min_abs=1e-3)  # (5.37)
    >>> theta = rls.update([1.0, 0.5, 2.0, 1.0], 1.9)    # phi = [l(k-1) l(k-2) u(k-1) u(k-2)]
    >>> rls.k, rls.last_update_ok, theta.shape
    (1, True, (4,))
    >>> _ = rls.update([np.nan, 0.5, 2.0, 1.0], 1.9)     # rejected, state unchanged
    >>> rls.k, rls.rejected, rls.info.status
    (1, 1, 'rejected_nonfinite')
    """

    __slots__ = (
        "_L", "_P", "_P0", "_P0inv", "_P0inv_theta0", "_P_valid", "_Phi", "_Pphi", "_R0aug", "_Rw",
        "_Y", "_check_trace", "_count", "_error", "_gate", "_has_projection", "_head", "_inv_lam",
        "_k", "_kern", "_lam", "_max_trace", "_min_abs", "_n", "_ok", "_on_reset", "_outliers",
        "_projected", "_projection", "_refactor_every", "_refactorizations", "_rejected", "_sign",
        "_sign_index", "_status", "_theta", "_theta0", "_theta_out", "_trace_events")

    def __init__(self, theta0: ArrayLike, P0: float | ArrayLike = 1e3, forgetting: float = 1.0,
                 window: int | None = None, *, max_trace: float | None = None,
                 on_trace: Literal["rescale", "reset"] = "rescale", sign_index: int | None = None,
                 min_abs: float = 0.0,
                 projection: Callable[[NDArray[np.float64]], ArrayLike] | None = None,
                 refactor_every: int | None = None,
                 innovation_gate: InnovationGate | None = None, compiled: bool = True) -> None:
        theta0_a = finite_array("theta0", theta0, ndim=1, min_len=1).copy()
        n = theta0_a.size
        self._n = n
        self._theta0 = theta0_a
        self._P0 = covariance_matrix("P0", P0, n)
        P0inv = np.linalg.inv(self._P0)
        self._P0inv = 0.5 * (P0inv + P0inv.T)
        self._P0inv_theta0 = self._P0inv @ theta0_a
        self._R0aug = np.empty((n, n + 1))       # [R0, R0 theta0], R0^T R0 = P0^-1 (window)
        self._R0aug[:, :n] = np.linalg.cholesky(self._P0inv).T
        self._lam = finite_float("forgetting", forgetting, lo=0.0, hi=1.0, lo_open=True)
        self._inv_lam = 1.0 / self._lam
        self._L = window_length(window, n, self._lam, forgetting)
        self._max_trace = trace_bound(max_trace, float(np.trace(self._P0)))
        # Without forgetting P(k) <= P0, so only the forgetting estimator can exceed the bound.
        self._check_trace = self._lam < 1.0 and math.isfinite(self._max_trace)
        if on_trace not in ("rescale", "reset"):
            raise ValueError(f"on_trace must be 'rescale' or 'reset', got {on_trace!r}")
        self._on_reset = on_trace == "reset"

        self._sign_index, self._sign = kept_sign(sign_index, min_abs, theta0_a)
        self._min_abs = finite_float("min_abs", min_abs, lo=0.0)
        if projection is not None and not callable(projection):
            raise ValueError(f"projection must be a callable theta -> theta, got {projection!r}")
        self._projection = projection
        self._has_projection = self._sign_index is not None or projection is not None
        if innovation_gate is not None and not isinstance(innovation_gate, InnovationGate):
            raise ValueError(f"innovation_gate must be an InnovationGate, got {innovation_gate!r}")
        self._gate = innovation_gate
        self._refactor_every = refactor_period(refactor_every, self._L)
        # the update's arithmetic compiled (loaded now, not in a control period), else numpy
        kern = _rs.compiled() if compiled and self._L is None else None
        self._kern = kern if kern is not None else (_rs.innovation, _rs.correct)
        self._Pphi = np.zeros(n)
        self.reset()

    # -- state -------------------------------------------------------------------------------
    def reset(self, theta0: ArrayLike | None = None) -> None:
        """Restore ``theta(0)`` and ``P(0) = P0``, empty the window and clear the counters.

        Parameters
        ----------
        theta0 : array_like, shape (n,), optional
            New prior estimate; default the one given at construction.
        """
        if theta0 is not None:
            self._theta0 = new_prior(theta0, self._n, self._sign_index, self._sign)
            self._P0inv_theta0 = self._P0inv @ self._theta0
        self._R0aug[:, self._n] = self._R0aug[:, : self._n] @ self._theta0
        self._theta = self._theta0.copy()
        self._P = self._P0.copy()
        self._P_valid = True
        self._Rw = self._R0aug[:, : self._n].copy()
        if self._L is not None:
            self._Phi: NDArray[np.float64] | None = np.zeros((self._L, self._n))
            self._Y: NDArray[np.float64] | None = np.zeros(self._L)
        else:
            self._Phi = None
            self._Y = None
        self._head = 0
        self._count = 0
        self._k = 0
        self._ok = False
        self._status = "initial"
        self._error = math.nan
        self._rejected = 0
        self._outliers = 0
        if self._gate is not None:
            self._gate.reset()
        self._trace_events = 0
        self._refactorizations = 0
        self._project()

    def copy(self) -> RLS:
        """Independent deep copy (state, window and counters)."""
        return _copy.deepcopy(self)

    # -- the step ----------------------------------------------------------------------------
    def update(self, phi: ArrayLike, y: float) -> NDArray[np.float64]:
        """Take one sample ``(phi(k), y(k))`` and return the new estimate ``theta(k)``.

        Parameters
        ----------
        phi : array_like, shape (n,)
            Regression vector ``phi(k)``, e.g. ``[l(k-1), l(k-2), u(k-1), u(k-2)]`` (Eq. 5.38).
        y : float
            Measured output ``y(k)``, e.g. ``l(k)`` [mm].

        Returns
        -------
        ndarray, shape (n,)
            ``theta(k)`` after projection (a copy). For a rejected (non-finite) sample this is
            the unchanged previous estimate and :attr:`last_update_ok` is ``False``.

        Raises
        ------
        ValueError
            If ``phi`` does not have shape ``(n,)`` or ``y`` is not a scalar (programming
            errors, as opposed to bad data, which are rejected softly).
        """
        if type(phi) is not np.ndarray or phi.dtype != np.float64:
            phi = np.asarray(phi, dtype=float)
        if phi.shape != (self._n,):
            raise ValueError(f"phi must have shape ({self._n},), got {phi.shape}")
        if type(y) is not float:
            if np.ndim(y) != 0:
                raise ValueError(f"y must be a scalar, got shape {np.shape(y)}")
            y = float(y)
        # Bad data are rejected before any arithmetic on the state. The pre-scaling keeps this
        # test itself from overflowing (and warning) for finite |phi_i| up to 1e308, and the
        # result is +inf or nan for any non-finite entry.
        if not ((phi * _PHI_PRESCALE).dot(phi) <= _PHI_SQ_MAX * _PHI_PRESCALE
                and math.isfinite(y)):
            self._reject()
        elif self._L is None:
            self._update_standard(phi, y)
        else:
            self._update_window(phi, y)
        return self.theta

    def _reject(self, status: str = "rejected_nonfinite") -> None:
        self._ok = False
        self._status = status
        self._rejected += 1
        if status == "rejected_outlier":
            self._outliers += 1

    def _outlier(self, eps: float) -> bool:
        """Return True (and the sample is not used) when the innovation test rejects ``eps``.

        Or when it accepts it as the end of a run of rejections (a real change: the caller's
        regressors may hold predictions for the rejected samples, so this one is not learnt from).
        """
        if self._gate is None:
            return False
        ok = self._gate.accept(eps)
        if ok and not self._gate.restarted:
            return False
        self._reject("rejected_outlier" if not ok else "outlier_restart")
        return True

    def _update_standard(self, phi: NDArray[np.float64], y: float) -> None:
        P, th, w = self._P, self._theta, self._Pphi
        inn, cor = self._kern
        den, eps = inn(P, th, phi, y, self._lam, w)   # lambda + phi^T P phi, eps (5.21, 5.23)
        # Nothing has been written yet: an overflow (absurd P or theta) leaves the state intact.
        if not (math.isfinite(den) and math.isfinite(eps)):
            self._reject()
            return
        if not den > 0.0:      # P lost positive definiteness (rounding): start it afresh
            P[...] = self._P0
            self._status = "covariance_reset"
            self._trace_events += 1
            self._ok, self._rejected = False, self._rejected + 1
            return
        if self._outlier(eps):
            return
        code = cor(P, th, w, den, eps, self._lam, self._inv_lam, self._check_trace,
                   self._max_trace, self._on_reset, self._P0)           # (5.22, 5.20)
        self._status = _OUTCOME[code]
        self._trace_events += code != _rs.OK
        self._accept(eps)

    def _update_window(self, phi: NDArray[np.float64], y: float) -> None:
        th = self._theta
        eps = y - phi.dot(th)                             # a-priori error             (5.23)
        if not math.isfinite(eps):
            self._reject()
            return
        if self._outlier(eps):
            return
        assert self._Phi is not None
        assert self._Y is not None
        assert self._L is not None
        full = self._count == self._L
        n, h = self._n, self._head
        old_phi, old_y = self._Phi[h].copy(), float(self._Y[h])
        self._Phi[h] = phi
        self._Y[h] = y
        cnt = self._count + (0 if full else 1)
        # Eq. 5.27-5.33 in square-root form: QR of the stacked window problem (the rows kept
        # are the last L samples, in ring-buffer order, which QR does not see)
        M = np.empty((n + cnt, n + 1))
        M[:n] = self._R0aug
        M[n:, :n] = self._Phi[:cnt]
        M[n:, n] = self._Y[:cnt]
        R = cast(NDArray[np.float64], np.linalg.qr(M, mode="r"))  # numpy stubs: a QRResult
        Rn = R[:n, :n]
        with np.errstate(all="ignore"):
            new = solve_upper(Rn, R[:n, n])
        if not math.isfinite(new.dot(new)):              # overflow: keep the old state
            self._Phi[h] = old_phi
            self._Y[h] = old_y
            self._reject()
            return
        th[...] = new
        self._Rw = Rn
        self._head = h + 1 if h + 1 < self._L else 0
        self._count = cnt
        self._refactorizations += 1
        self._P_valid = False
        self._status = "ok"
        self._accept(eps)

    def _accept(self, eps: float) -> None:
        self._k += 1
        self._ok = True
        self._error = float(eps)
        if self._has_projection:
            self._project()

    def _project(self) -> None:
        if not self._has_projection:
            self._theta_out = self._theta
            self._projected = False
            return
        self._theta_out, self._projected = project(self._theta, self._sign_index, self._sign,
                                                   self._min_abs, self._projection)

    # -- read-only views ---------------------------------------------------------------------
    def predict(self, phi: ArrayLike) -> float:
        """Return the one-step-ahead prediction ``y_hat = phi^T theta`` [unit of ``y``].

        With the current (projected) theta, for the regression vector ``phi`` of shape ``(n,)``.
        """
        phi = np.asarray(phi, dtype=float)
        if phi.shape != (self._n,):
            raise ValueError(f"phi must have shape ({self._n},), got {phi.shape}")
        return float(phi @ (self._theta_out if self._has_projection else self._theta))

    @property
    def theta(self) -> NDArray[np.float64]:
        """Current estimate after projection, shape ``(n,)`` (a copy)."""
        return np.array(self._theta_out if self._has_projection else self._theta)   # a copy

    @property
    def theta_unprojected(self) -> NDArray[np.float64]:
        """Current unconstrained least-squares estimate, shape ``(n,)`` (a copy)."""
        return cast("NDArray[np.float64]", self._theta.copy())

    @property
    def P(self) -> NDArray[np.float64]:
        """Current covariance ``P(k)``, shape ``(n, n)`` (a copy), symmetric."""
        if not self._P_valid:               # window: P(k) = F(k)^-1 = R^-1 R^-T, on demand
            self._P = window_covariance(self._Rw)
            self._P_valid = True
        return cast("NDArray[np.float64]", self._P.copy())

    @property
    def settings(self) -> RLSSettings:
        """The estimator's configuration, frozen (what the C export of an RLS reads)."""
        return RLSSettings(
            frozen_copy(self._theta0), frozen_copy(self._P0), self._lam, self._inv_lam,
            self._L, self._max_trace, self._check_trace, "reset" if self._on_reset else "rescale",
            self._sign_index, float(self._sign), self._min_abs, self._projection, self._gate,
            self._kern[0] is not _rs.innovation, self._refactor_every if self._L else None)

    @property
    def n_params(self) -> int:
        """Number of parameters ``n``."""
        return int(self._n)

    @property
    def forgetting(self) -> float:
        """Forgetting factor ``lambda`` in ``(0, 1]``."""
        return self._lam

    @property
    def window(self) -> int | None:
        """Window length ``L`` [samples], or ``None`` for standard RLS."""
        return self._L

    @property
    def max_trace(self) -> float:
        """Covariance bound on ``trace(P)`` (``inf`` when disabled)."""
        return self._max_trace

    @property
    def k(self) -> int:
        """Number of accepted samples since construction or :meth:`reset`."""
        return self._k

    @property
    def last_update_ok(self) -> bool:
        """Whether the last sample was accepted (``False`` before the first update)."""
        return self._ok

    @property
    def rejected(self) -> int:
        """Number of rejected samples (non-finite or outliers)."""
        return self._rejected

    @property
    def last_error(self) -> float:
        """A-priori prediction error of the last accepted sample, Eq. 5.23 [unit of ``y``]."""
        return self._error

    @property
    def info(self) -> RLSInfo:
        """Diagnostics of the last update, see :class:`RLSInfo`."""
        return RLSInfo(
            k=self._k, ok=self._ok, status=self._status, error=self._error,
            rejected=self._rejected, trace_events=self._trace_events,
            projected=self._projected, refactorizations=self._refactorizations,
            outliers=self._outliers,
        )

    def __repr__(self) -> str:
        mode = f"window={self._L}" if self._L is not None else f"forgetting={self._lam:g}"
        return f"RLS(n_params={self._n}, {mode}, k={self._k}, theta={self.theta!r})"
