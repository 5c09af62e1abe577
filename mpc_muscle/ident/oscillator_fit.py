"""Output-error fit of the Bouc-Wen benchmark oscillator by multiple shooting (CasADi + IPOPT).

:func:`fit_boucwen_oscillator` estimates the physical parameters of the Noel-Schoukens Bouc-Wen
oscillator (:class:`~mpc_muscle.dynamics.oscillator.BoucWenOscillator`) from force-displacement
data, ``min_p sum_k (y(k) - yhat(k; p))^2``, by multiple shooting at the data rate: one shooting
interval per sample (``upsample`` RK4 steps, :meth:`BoucWenOscillator.data_rate_function`), the
states at every sample free and the continuity conditions as equality constraints, which keeps
the lightly damped oscillator's problem well conditioned from a poor starting guess.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Mapping

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import one_of, positive_float, positive_int
from ..dynamics.oscillator import BoucWenOscillator, OscillatorParameters
from ..dynamics.upsampling import INTERP_METHODS, half_step_samples
from ..exceptions import IdentificationError
from ._fit_support import SAMPLES_PER_PARAM, check_pair, nlpsol_options, solve_nlp

__all__ = ["OscillatorFit", "fit_boucwen_oscillator"]

# Free parameters: m_L, c_L, k_L, alpha, beta gamma, beta delta.
_N_FREE = 6


@dataclass(frozen=True)
class OscillatorFit:
    """Result of :func:`fit_boucwen_oscillator`.

    Attributes
    ----------
    parameters : OscillatorParameters
        Fitted ``m_L, c_L, k_L, alpha, beta, gamma, delta`` (``nu`` as given). ``beta`` is the
        normalisation (fixed at the starting value's ``beta``); only the products
        ``beta gamma`` and ``beta delta`` are identifiable for ``nu = 1``.
    model : BoucWenOscillator
        Oscillator with the fitted parameters (exact ``|.|``).
    products : dict of str to float
        ``{"beta_gamma": beta gamma, "beta_delta": beta delta}`` [1/m for nu = 1].
    rms_error : float
        RMS of the free-run error on the fitted record (the period average when periodic) [m].
    x0 : ndarray, shape ``(3,)``
        Fitted state ``[y, y', z]`` at the first fitted sample [m, m/s, N].
    cost : float
        Optimal NLP cost ``mean((y - yhat)^2) / mean(y^2)`` [-].
    status : str
        IPOPT return status.
    success : bool
        IPOPT reported success.
    iterations : int
        IPOPT iterations.
    time : float
        Wall time of the fit [s] (NLP construction and solution; without the final check).
    n_samples : int
        Samples in the fitted record (one period when periodic).
    """

    parameters: OscillatorParameters
    model: BoucWenOscillator
    products: dict[str, float]
    rms_error: float
    x0: NDArray[np.float64]
    cost: float
    status: str
    success: bool
    iterations: int
    time: float
    n_samples: int


@dataclass(frozen=True)
class _Shooting:
    """The multiple-shooting NLP and the scalings that map its solution back."""

    nlp: dict[str, Any]
    w0: NDArray[np.float64]    # scaled start [parameters, states column by column]
    ps: NDArray[np.float64]    # parameter scaling, shape (6,) [SI]
    xs: NDArray[np.float64]    # state scaling, shape (3,) [m, m/s, N]


def _as_oscillator_params(p0: Any) -> OscillatorParameters:
    if isinstance(p0, OscillatorParameters):
        return p0
    if isinstance(p0, Mapping):
        return OscillatorParameters(**{k: float(v) for k, v in p0.items()})
    return OscillatorParameters.from_vector(p0)


def _period_average(ua: NDArray[np.float64], ya: NDArray[np.float64], period: int,
                    skip_periods: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One period of ``u`` and the mean of ``y`` over the periods after ``skip_periods``."""
    Np = positive_int("period", period, minimum=SAMPLES_PER_PARAM * _N_FREE)
    n_per = ua.size // Np
    skip = positive_int("skip_periods", skip_periods, minimum=0)
    if ua.size % Np != 0:
        raise IdentificationError(f"the record length {ua.size} is not a multiple of "
                                  f"period = {Np} samples")
    if n_per <= skip:
        raise IdentificationError(f"{n_per} period(s) of {Np} samples leave none after "
                                  f"skip_periods = {skip}")
    U = ua.reshape(n_per, Np)
    if float(np.max(np.abs(U - U[0]))) > 1e-9 * float(np.max(np.abs(ua))):
        raise IdentificationError(f"u is not periodic with period = {Np} samples")
    uf = U[0]
    yf = ya.reshape(n_per, Np)[skip:].mean(axis=0)
    if float(np.ptp(uf)) <= 1e-12 * max(float(np.max(np.abs(uf))), 1e-300):
        raise IdentificationError("u is constant over a period: not exciting")
    return uf, yf


def _spectral_derivatives(y: NDArray[np.float64], fs: float,
                          periodic: bool) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """First and second time derivatives by FFT (mirror-extended if not periodic)."""
    x = y if periodic else np.concatenate([y, y[::-1]])
    n = x.size
    w = 2j * np.pi * np.fft.rfftfreq(n, 1.0 / fs)
    X = np.fft.rfft(x)
    if n % 2 == 0:
        w[-1] = 0.0  # the Nyquist bin has no well-defined derivative
    v = np.fft.irfft(w * X, n)
    a = np.fft.irfft(w * w * X, n)
    return v[: y.size], a[: y.size]


def _shooting_nlp(uf: NDArray[np.float64], yf: NDArray[np.float64], cols: NDArray[np.float64],
                  fs: float, r: int, P0: OscillatorParameters, periodic: bool,
                  smooth_eps: tuple[float, float] | None, parallel: bool) -> _Shooting:
    """Multiple shooting at the data rate; for a periodic record ``x(N) = x(0)``."""
    N = uf.size
    n_int = cols.shape[0]  # periodic: N, else N - 1
    # Parameter scaling by the starting values; the Wen products b = beta gamma, g = beta delta.
    b0 = P0.beta * P0.gamma
    g0 = P0.beta * P0.delta
    pstart = np.array([P0.m_L, P0.c_L, P0.k_L, P0.alpha, b0, g0])
    ps = np.where(np.abs(pstart) > 0, np.abs(pstart), 1.0)
    ps[4] = ps[5] = max(abs(b0), abs(g0), 1e-12)

    # Initial states from the data: y, spectral y' and y'', z from the force balance at p0.
    v_d, a_d = _spectral_derivatives(yf, fs, periodic)
    z_d = uf - P0.m_L * a_d - P0.c_L * v_d - P0.k_L * yf
    Xg = np.vstack([yf, v_d, z_d])
    xs = np.maximum(np.max(np.abs(Xg), axis=1), 1e-12)

    osc = BoucWenOscillator(P0, smooth_eps=smooth_eps)
    F = osc.data_rate_function(fs, r)
    Fm = F.map(n_int, "thread", 2) if parallel else F.map(n_int)
    Xs = ca.MX.sym("Xs", 3, N)
    qs = ca.MX.sym("qs", _N_FREE)
    q = qs * ca.DM(ps)
    p_full = ca.vertcat(q[0], q[1], q[2], q[3], 1.0, q[4], q[5], P0.nu)
    X = Xs * ca.repmat(ca.DM(xs), 1, N)
    Xstart = X if periodic else X[:, : n_int]
    Xnext = Fm(Xstart, ca.DM(cols.T), ca.repmat(p_full, 1, n_int))
    Xtarget = ca.horzcat(X[:, 1:], X[:, :1]) if periodic else X[:, 1:]
    gap = (Xnext - Xtarget) / ca.repmat(ca.DM(xs), 1, n_int)
    ynorm = float(np.mean(yf ** 2))
    cost = ca.sumsqr(X[0, :] - ca.DM(yf).T) / (N * ynorm)
    nlp = {"x": ca.vertcat(qs, ca.vec(Xs)), "f": cost, "g": ca.vec(gap)}
    w0 = np.concatenate([pstart / ps, (Xg / xs[:, None]).ravel(order="F")])
    return _Shooting(nlp, w0, ps, xs)


def _box(n: int, bound_factor: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Generous boxes on the ``n`` scaled decision variables.

    Parameters within a factor ``bound_factor`` of the start (``m_L > 0``; ``c_L, k_L,
    alpha >= 0``), states within ``bound_factor`` times the initial guess's peak. They do not
    bind at a sensible solution but keep IPOPT's trial points away from RK4 overflow.
    """
    bf = positive_float("bound_factor", bound_factor)
    lbw = np.full(n, -bf)
    ubw = np.full(n, bf)
    lbw[:4] = [1.0 / bf, 0.0, 0.0, 0.0]
    return lbw, ubw


def _fit_result(sh: _Shooting, wopt: NDArray[np.float64], f: float, stats: dict[str, Any],
                elapsed: float, P0: OscillatorParameters, uf: NDArray[np.float64],
                yf: NDArray[np.float64], fs: float, r: int, interp: str,
                periodic: bool) -> OscillatorFit:
    """Return the fit from the NLP solution, with the free-run RMS error on the fitted record."""
    qopt = wopt[:_N_FREE] * sh.ps
    beta = P0.beta
    params = OscillatorParameters(m_L=qopt[0], c_L=max(qopt[1], 0.0), k_L=max(qopt[2], 0.0),
                                  alpha=max(qopt[3], 0.0), beta=beta, gamma=qopt[4] / beta,
                                  delta=qopt[5] / beta, nu=P0.nu)
    x_first = wopt[_N_FREE: _N_FREE + 3] * sh.xs
    model = BoucWenOscillator(params)
    try:
        yh = model.simulate(uf, fs, r, interp, x0=x_first, periodic=periodic,
                            warmup_periods=1 if periodic else 0)
        rms = float(np.sqrt(np.mean((yf - yh) ** 2)))
    except FloatingPointError:
        rms = math.inf
    return OscillatorFit(parameters=params, model=model,
                         products={"beta_gamma": float(qopt[4]), "beta_delta": float(qopt[5])},
                         rms_error=rms, x0=x_first, cost=f,
                         status=str(stats.get("return_status", "")),
                         success=bool(stats.get("success", False)),
                         iterations=int(stats.get("iter_count", -1)), time=elapsed,
                         n_samples=uf.size)


def fit_boucwen_oscillator(u: ArrayLike, y: ArrayLike, fs: float = 750.0, *,
                           p0: OscillatorParameters | Mapping[str, float] | ArrayLike,
                           upsample: int = 20, period: int | None = None,
                           skip_periods: int = 1, interp: str = "fft",
                           smooth_eps: tuple[float, float] | None = None,
                           tol: float = 1e-10, max_iter: int = 300, print_level: int = 0,
                           ipopt_options: Mapping[str, Any] | None = None,
                           bound_factor: float = 100.0,
                           parallel: bool = True) -> OscillatorFit:
    """Fit the Bouc-Wen oscillator's physical parameters to force-displacement data.

    Model (Noel & Schoukens benchmark; ``nu`` held at ``p0.nu``)::

        m_L y'' + c_L y' + k_L y + z = u
        z' = alpha y' - beta (gamma |y'| |z|^(nu-1) z + delta y' |z|^nu)

    Output-error fit by multiple shooting at the data rate: decision variables are the scaled
    parameters ``m_L, c_L, k_L, alpha, beta gamma, beta delta`` and the state ``[y, y', z]`` at
    every sample; the constraints ``x(k+1) = F(x(k), u; p)`` use ``upsample`` RK4 steps per
    interval on the interpolated force (as :meth:`BoucWenOscillator.simulate`). For a periodic
    record (``period``) the periods after the first ``skip_periods`` are averaged (noise /
    sqrt(periods)) and the periodic steady state ``x(P) = x(0)`` is imposed, so the start-up
    transient plays no part; otherwise the initial state is free.

    Because only ``beta gamma`` and ``beta delta`` enter the model for ``nu = 1`` (the triple
    ``(beta, gamma, delta)`` is overparametrised), ``beta`` is held at ``p0.beta`` and ``gamma``,
    ``delta`` are reported relative to it; the products are in :attr:`OscillatorFit.products`.

    Parameters
    ----------
    u : array_like, shape ``(N,)``
        Force [N] at ``t = k / fs``.
    y : array_like, shape ``(N,)``
        Displacement [m] at ``t = k / fs``.
    fs : float
        Sampling rate [Hz].
    p0 : OscillatorParameters, mapping or array_like of shape ``(8,)``
        Starting values ``[m_L, c_L, k_L, alpha, beta, gamma, delta, nu]`` (SI units); they also
        set the parameter scaling.
    upsample : int
        RK4 steps per sample (benchmark: 20, i.e. 15 kHz at fs = 750 Hz).
    period : int, optional
        Period of ``u`` in samples if the record is periodic (benchmark multisine: 8192).
    skip_periods : int
        Leading periods dropped (transient) before averaging, when ``period`` is given.
    interp : {"fft", "spline", "zoh"}
        Force interpolation between samples, see
        :func:`~mpc_muscle.dynamics.upsampling.upsample_input`.
    smooth_eps : tuple of float, optional
        ``(eps_v [m/s], eps_z [N])`` smoothing of ``|.|`` in the NLP (default: exact ``|.|``).
    tol, max_iter, print_level : float, int, int
        IPOPT options.
    ipopt_options : mapping, optional
        Further IPOPT options.
    bound_factor : float
        Box on the scaled decision variables: parameters within ``[start / bound_factor,
        start * bound_factor]`` (``m_L``; ``c_L, k_L, alpha`` from 0; the products within
        ``+- bound_factor max(|beta gamma|, |beta delta|)`` at the start), states within
        ``bound_factor`` times the peaks of the data-based initial guess.
    parallel : bool
        Evaluate the shooting intervals with CasADi's thread map.

    Returns
    -------
    OscillatorFit
        Parameters, products, free-run RMS error on the fitted record, solver diagnostics.

    Raises
    ------
    IdentificationError
        Too few samples, non-finite data, constant input, a record that is not periodic with
        ``period``, or fewer than one period left after ``skip_periods``.
    """
    t_start = time.perf_counter()
    ua, ya = check_pair(u, y, "N", "m", SAMPLES_PER_PARAM * _N_FREE)
    fs_ = positive_float("fs", fs, "Hz")
    r = positive_int("upsample", upsample)
    one_of("interp", interp, INTERP_METHODS, error=IdentificationError)
    P0 = _as_oscillator_params(p0)
    periodic = period is not None
    uf, yf = _period_average(ua, ya, period, skip_periods) if period is not None else (ua, ya)
    cols = half_step_samples(uf, r, interp, periodic=periodic)
    sh = _shooting_nlp(uf, yf, cols, fs_, r, P0, periodic, smooth_eps, parallel)
    lbw, ubw = _box(sh.w0.size, bound_factor)
    opts = nlpsol_options(tol, max_iter, print_level, ipopt_options)
    wopt, f, stats = solve_nlp(sh.nlp, sh.w0, lbw, ubw, 0.0, 0.0, opts)
    elapsed = time.perf_counter() - t_start
    return _fit_result(sh, wopt, f, stats, elapsed, P0, uf, yf, fs_, r, interp, periodic)
