"""Bouc-Wen identification with CasADi + IPOPT: the hysteresis-ARX hybrid and the oscillator.

Two output-error problems, both ``min_p sum_k (y(k) - yhat(k; p))^2`` over the free-run
simulation ``yhat``:

* :func:`fit_hysteresis_arx` estimates ``alpha, A, beta, gamma`` (and optionally ``n``) of the
  hybrid of Eq. 4.25 / 5.56 with its ARX part held fixed, by single shooting over the hybrid's
  symbolic step (``mapaccum``) with the smooth ``|x| ~ sqrt(x^2 + eps^2)`` and the class I
  conditions of Table 4.1 as constraints (SPEC section 4; the thesis tuned Tables 4.2, 4.3 and
  5.3 by trial and error).
* :func:`fit_boucwen_oscillator` estimates the physical parameters of the Noel-Schoukens
  Bouc-Wen oscillator (:class:`~mpc_muscle.dynamics.oscillator.BoucWenOscillator`) from
  force-displacement data by multiple shooting at the data rate: one shooting interval per
  sample (``upsample`` RK4 steps, :meth:`BoucWenOscillator.data_rate_function`), the states at
  every sample free and the continuity conditions as equality constraints, which keeps the
  lightly damped oscillator's problem well conditioned from a poor starting guess.
"""

from __future__ import annotations

import itertools
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Mapping

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_float, positive_float, positive_int
from ..dynamics.arx import ARX
from ..dynamics.boucwen import FORMS, BoucWen, bibo_class, increment
from ..dynamics.hybrid import HysteresisARX
from ..dynamics.oscillator import (
    INTERP_METHODS,
    BoucWenOscillator,
    OscillatorParameters,
    upsample_input,
)
from ..exceptions import IdentificationError

__all__ = [
    "BoucWenFit",
    "OscillatorFit",
    "fit_hysteresis_arx",
    "fit_boucwen_oscillator",
    "fit_percent",
]

#: Names of the hysteresis parameters of the hybrid, in the order of ``HysteresisARX.params``.
HYBRID_PARAM_NAMES: tuple[str, ...] = ("alpha", "A", "beta", "gamma", "n")

# Minimum number of samples per free parameter (the fit must be overdetermined).
_SAMPLES_PER_PARAM = 10


# -- helpers -------------------------------------------------------------------------------------
def fit_percent(y: ArrayLike, yhat: ArrayLike) -> float:
    """MATLAB ``compare`` fit ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` [%].

    Parameters
    ----------
    y, yhat : array_like, shape ``(N,)``
        Measured and simulated outputs (same unit).
    """
    ya = np.asarray(y, dtype=float)
    yh = np.asarray(yhat, dtype=float)
    den = float(np.linalg.norm(ya - ya.mean()))
    if den == 0.0:
        raise IdentificationError("fit_percent: y is constant, the fit is undefined")
    return 100.0 * (1.0 - float(np.linalg.norm(ya - yh)) / den)


def _data(name: str, value: Any, unit: str, min_len: int) -> NDArray[np.float64]:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise IdentificationError(f"{name} must be an array of real numbers [{unit}]") from None
    if a.ndim != 1:
        raise IdentificationError(f"{name} must be a 1-D array [{unit}], got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = int(np.count_nonzero(~np.isfinite(a)))
        first = int(np.flatnonzero(~np.isfinite(a))[0])
        raise IdentificationError(f"{name} contains {bad} non-finite value(s) (NaN or inf), "
                                  f"the first at index {first} [{unit}]")
    if a.size < min_len:
        raise IdentificationError(f"{name}: too few samples for the fit: got {a.size}, "
                                  f"need at least {min_len}")
    return a


def _check_pair(u: Any, y: Any, u_unit: str, y_unit: str,
                min_len: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    ua = _data("u", u, u_unit, min_len)
    ya = _data("y", y, y_unit, min_len)
    if ua.size != ya.size:
        raise IdentificationError(f"u and y must have the same length, got {ua.size} and "
                                  f"{ya.size}")
    scale = max(float(np.max(np.abs(ua))), 1e-300)
    if float(np.ptp(ua)) <= 1e-12 * scale:
        raise IdentificationError(f"u is constant ({ua[0]:g} {u_unit}): the input does not "
                                  "excite the system, nothing can be identified")
    yscale = max(float(np.max(np.abs(ya))), 1e-300)
    if float(np.ptp(ya)) <= 1e-12 * yscale:
        raise IdentificationError(f"y is constant ({ya[0]:g} {y_unit}): the output shows no "
                                  "response, nothing can be identified")
    return ua, ya


def _solve(nlp: dict[str, Any], w0: NDArray[np.float64], lbw: Any, ubw: Any, lbg: Any,
           ubg: Any, opts: dict[str, Any]) -> tuple[NDArray[np.float64], float, dict[str, Any]]:
    solver = ca.nlpsol("solver", "ipopt", nlp, opts)
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
    return np.asarray(sol["x"]).ravel(), float(sol["f"]), solver.stats()


def _ipopt_opts(tol: float, max_iter: int, print_level: int,
                extra: Mapping[str, Any] | None) -> dict[str, Any]:
    ipopt: dict[str, Any] = {"tol": tol, "max_iter": max_iter, "print_level": print_level,
                             "sb": "yes", "mu_strategy": "adaptive"}
    if extra:
        ipopt.update(extra)
    return {"ipopt": ipopt, "print_time": False}


# -- hysteresis-ARX hybrid -----------------------------------------------------------------------
@dataclass(frozen=True)
class BoucWenFit:
    """Result of :func:`fit_hysteresis_arx`.

    Attributes
    ----------
    model : HysteresisARX
        The fitted hybrid (the given ARX with the fitted Bouc-Wen part).
    params : dict of str to float
        ``alpha`` [-], ``A`` [-], ``beta``, ``gamma`` [1/(output unit)^n], ``n`` [-].
    fit_percent : float
        Free-run fit ``100 (1 - ||y - yhat|| / ||y - mean y||)`` of the fitted model on the data
        [%] (exact ``|.|``, :meth:`HysteresisARX.simulate`).
    bibo_class : str
        Table 4.1 class of ``(A, beta, gamma)``, ``"I"`` .. ``"V"``.
    cost : float
        Optimal NLP cost ``||y - yhat||^2 / ||y - mean y||^2`` (smooth ``|.|``) [-].
    status : str
        IPOPT return status of the best start (``"Solve_Succeeded"`` on success).
    success : bool
        IPOPT reported success.
    iterations : int
        IPOPT iterations of the best start.
    time : float
        Wall time of the whole fit, grid search included [s].
    start : dict of str to float
        Starting values of the best IPOPT run.
    n_starts : int
        Number of IPOPT runs (1 unless a grid of starts was searched).
    """

    model: HysteresisARX
    params: dict[str, float]
    fit_percent: float
    bibo_class: str
    cost: float
    status: str
    success: bool
    iterations: int
    time: float
    start: dict[str, float] = field(default_factory=dict)
    n_starts: int = 1


def _hybrid_step(arx: ARX, form: str, eps: float, n_fixed: float | None) -> ca.Function:
    """``step(x, u, q) -> x_next`` of the hybrid with the smooth |.|, ``q = [alpha, A, beta,
    gamma(, n)]`` physical, ``u`` the input deviation from ``u_op``."""
    x = ca.SX.sym("x", arx.nx + 1)
    u = ca.SX.sym("u")
    q = ca.SX.sym("q", 4 if n_fixed is not None else 5)
    alpha, A, beta, gamma = q[0], q[1], q[2], q[3]
    n: Any = n_fixed if n_fixed is not None else q[4]
    xa = x[: arx.nx]
    w = x[arx.nx]
    xn = arx._f_sym(xa, u, ca.DM(arx.theta))
    l_next = xn[0] + float(arx.theta[0]) * (1 - alpha) * (w - xa[0])
    e2 = eps * eps
    w_next = w + increment(w, l_next - xa[0], A, beta, gamma, n, form,
                           lambda v: ca.sqrt(v * v + e2))
    rest = [xn[i] for i in range(1, arx.nx)]
    return ca.Function("hysteresis_arx_smooth", [x, u, q], [ca.vertcat(l_next, *rest, w_next)],
                       ["x", "u", "q"], ["x_next"])


def _simulate_hybrid(arx: ARX, q: Mapping[str, float], u: NDArray[np.float64], y0: float,
                     w0: float, form: str) -> NDArray[np.float64] | None:
    """Exact-|.| free run of the hybrid, ``None`` if the parameters are unusable."""
    try:
        bw = BoucWen(q["A"], q["beta"], q["gamma"], q["n"], form, allow_class_v=True)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = HysteresisARX(arx, bw, min(max(q["alpha"], 0.0), 1.0))
            with np.errstate(all="ignore"):
                yh = m.simulate(u, y0=y0, w0=w0)
    except (ValueError, OverflowError, ZeroDivisionError):
        return None
    return yh if np.all(np.isfinite(yh)) else None


def fit_hysteresis_arx(u: ArrayLike, y: ArrayLike, arx: ARX, *, n: float = 1.0,
                       fit_n: bool = False, x0: Mapping[str, float] | None = None,
                       grid: bool = False, form: str = "wen", smooth_eps: float = 1e-6,
                       class_I: bool = True, y0: float | None = None, w0: float = 0.0,
                       eps_class: float = 1e-9,
                       n_max: float = 5.0, n_grid_starts: int = 3, tol: float = 1e-12,
                       max_iter: int = 500, print_level: int = 0,
                       ipopt_options: Mapping[str, Any] | None = None) -> BoucWenFit:
    """Fit the Bouc-Wen part of the hysteresis-ARX hybrid (Eq. 4.25, 5.56) by output error.

    Solves, with the ARX coefficients ``theta`` of ``arx`` held fixed, ::

        min  sum_k (y(k) - yhat(k))^2 / sum_k (y(k) - mean y)^2
        over alpha, A, beta, gamma (, n)
        s.t. 0 <= alpha <= 1,  n in [1, n_max],
             class I (Table 4.1): A >= eps, beta + gamma >= eps, beta - gamma >= 0

    where ``yhat`` is the free run of the hybrid from ``l(0) = y0``, ``w(0) = w0`` (past inputs
    at ``u_op``), single-shot through ``mapaccum`` of its symbolic step with
    ``|x| ~ sqrt(x^2 + smooth_eps^2)``. The decision variables are scaled to order one
    (``beta``, ``gamma`` by ``max |y - y_op|^n``).

    Parameters
    ----------
    u : array_like, shape ``(N,)``
        Input u(0) .. u(N-1) [input unit of ``arx``, e.g. MPa for G1].
    y : array_like, shape ``(N,)``
        Measured displacement l(0) .. l(N-1) [output unit, e.g. mm].
    arx : ARX
        Linear part (its ``a_1`` carries the hysteresis; ``y_op``, ``u_op`` apply).
    n : float
        Bouc-Wen exponent, held fixed unless ``fit_n`` (then the starting value if ``x0`` has
        no ``"n"``), ``n >= 1``.
    fit_n : bool
        Also estimate ``n`` (bounded to ``[1, n_max]``).
    x0 : mapping, optional
        Starting guess ``{"alpha", "A", "beta", "gamma"[, "n"]}``. Default: the best point of a
        coarse class I grid (as with ``grid=True``).
    grid : bool
        Evaluate the free-run cost on a coarse grid of class I starting points and run IPOPT from
        the ``n_grid_starts`` best (and from ``x0`` if given); keep the lowest cost.
    form : {"wen", "printed"}
        Bouc-Wen form (SPEC section 3).
    smooth_eps : float
        Smoothing of ``|.|`` in the NLP [output unit], ``> 0``.
    class_I : bool
        Impose the class I conditions as constraints (otherwise only ``0 <= alpha <= 1``).
    y0 : float, optional
        Initial displacement l(0) [output unit] (past outputs equal, at rest); default the
        measured ``y[0]`` (pass the known rest value when ``y[0]`` is noisy).
    w0 : float
        Initial hysteretic variable w(0) (deviation) [output unit].
    eps_class : float
        Margin of the strict class I inequalities ``A > 0``, ``beta + gamma > 0`` (scaled).
    n_max : float
        Upper bound of ``n`` when fitted.
    n_grid_starts : int
        IPOPT runs from the best grid points.
    tol, max_iter, print_level : float, int, int
        IPOPT options.
    ipopt_options : mapping, optional
        Further IPOPT options.

    Returns
    -------
    BoucWenFit
        Fitted model, parameters, free-run fit %, Table 4.1 class and solver diagnostics.

    Raises
    ------
    IdentificationError
        Too few samples, non-finite data, constant input or output, unknown form.
    """
    t_start = time.perf_counter()
    if not isinstance(arx, ARX):
        raise IdentificationError(f"arx must be an ARX model, got {type(arx).__name__}")
    if form not in FORMS:
        raise IdentificationError(f"form must be one of {FORMS}, got {form!r}")
    n_free = 5 if fit_n else 4
    min_len = max(_SAMPLES_PER_PARAM * n_free, arx.na + arx.nb + arx.nk + 2)
    ua, ya = _check_pair(u, y, arx.input_unit, arx.output_unit, min_len)
    n_val = finite_float("n", n, "-", lo=1.0)
    eps = positive_float("smooth_eps", smooth_eps, arx.output_unit)
    w_init = finite_float("w0", w0, arx.output_unit)
    l_init = float(ya[0]) if y0 is None else finite_float("y0", y0, arx.output_unit)
    N = ua.size
    du = ua - arx.u_op
    yd = ya - arx.y_op
    y_dev_max = max(float(np.max(np.abs(yd))), float(np.ptp(ya)))
    den = float(np.sum((ya - ya.mean()) ** 2))

    # Scaling: alpha, A order one; beta, gamma in units of 1 / y_dev_max^n.
    n_scale = n_val
    s = np.array([1.0, 1.0, y_dev_max ** -n_scale, y_dev_max ** -n_scale, 1.0])[:n_free]

    step = _hybrid_step(arx, form, eps, None if fit_n else n_val)
    roll = step.mapaccum("hysteresis_arx_roll", N - 1)
    qs = ca.MX.sym("qs", n_free)
    q = qs * ca.DM(s)
    xinit = np.zeros(arx.nx + 1)
    xinit[: arx.na] = l_init - arx.y_op
    xinit[-1] = w_init
    X = roll(ca.DM(xinit), ca.DM(du[:-1]).T, ca.repmat(q, 1, N - 1))
    e = ca.DM(yd[1:]).T - X[0, :]
    cost = ca.sumsqr(e) / den
    g = []
    lbg: list[float] = []
    ubg: list[float] = []
    if class_I:
        g += [qs[2] + qs[3], qs[2] - qs[3]]  # beta + gamma >= eps, beta - gamma >= 0 (scaled)
        lbg += [eps_class, 0.0]
        ubg += [math.inf, math.inf]
    lbw = [0.0, eps_class if class_I else -math.inf, -math.inf, -math.inf]
    ubw = [1.0, math.inf, math.inf, math.inf]
    if fit_n:
        lbw.append(1.0)
        ubw.append(finite_float("n_max", n_max, "-", lo=1.0, lo_open=True))
    nlp = {"x": qs, "f": cost, "g": ca.vertcat(*g) if g else ca.MX(0, 1)}
    opts = _ipopt_opts(tol, max_iter, print_level, ipopt_options)

    def named(vec: NDArray[np.float64]) -> dict[str, float]:
        d = dict(zip(HYBRID_PARAM_NAMES, (float(v) for v in vec)))
        if not fit_n:
            d["n"] = n_val
        return d

    def free_run_cost(qd: Mapping[str, float]) -> float:
        yh = _simulate_hybrid(arx, qd, ua, l_init, w_init, form)
        return math.inf if yh is None else float(np.sum((ya - yh) ** 2)) / den

    starts: list[dict[str, float]] = []
    if x0 is not None:
        missing = {"alpha", "A", "beta", "gamma"} - set(x0)
        if missing:
            raise IdentificationError(f"x0 lacks starting values for {sorted(missing)} "
                                      "(keys alpha, A, beta, gamma[, n])")
        st = {k: finite_float(f"x0[{k!r}]", x0[k]) for k in ("alpha", "A", "beta", "gamma")}
        st["n"] = finite_float("x0['n']", x0.get("n", n_val), "-", lo=1.0)
        starts.append(st)
    if grid or x0 is None:
        starts += _grid_starts(y_dev_max, n_val, fit_n, class_I, free_run_cost,
                               positive_int("n_grid_starts", n_grid_starts))

    best: tuple[float, NDArray[np.float64], dict[str, Any], dict[str, float]] | None = None
    for st in starts:
        q0 = np.array([st[k] for k in HYBRID_PARAM_NAMES[:n_free]])
        q0[0] = min(max(q0[0], 0.0), 1.0)
        wopt, f, stats = _solve(nlp, q0 / s, lbw, ubw, lbg, ubg, opts)
        if not math.isfinite(f):
            continue
        if best is None or f < best[0]:
            best = (f, wopt * s, stats, st)
    if best is None:
        raise IdentificationError("the Bouc-Wen fit failed from every starting point "
                                  "(non-finite cost); check the ARX model and the data")
    f, qopt, stats, st = best
    params = named(qopt)
    params["alpha"] = min(max(params["alpha"], 0.0), 1.0)
    if class_I:
        # IPOPT satisfies the constraints to its tolerance only; project onto class I exactly
        # (a change of the order of tol, so the fit is unaffected).
        sb = float(s[2])
        params["A"] = max(params["A"], eps_class)
        params["gamma"] = min(params["gamma"], params["beta"])
        if params["beta"] + params["gamma"] < eps_class * sb:
            params["beta"] = max(params["beta"], 0.5 * eps_class * sb + abs(params["gamma"]))
            params["gamma"] = min(params["gamma"], params["beta"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bw = BoucWen(params["A"], params["beta"], params["gamma"], params["n"], form,
                     allow_class_v=True, Ts=arx.Ts)
        model = HysteresisARX(arx, bw, params["alpha"])
    yh = model.simulate(ua, y0=l_init, w0=w_init)
    return BoucWenFit(model=model, params=params, fit_percent=fit_percent(ya, yh),
                      bibo_class=bibo_class(params["A"], params["beta"], params["gamma"]),
                      cost=f, status=str(stats.get("return_status", "")),
                      success=bool(stats.get("success", False)),
                      iterations=int(stats.get("iter_count", -1)),
                      time=time.perf_counter() - t_start, start=dict(st),
                      n_starts=len(starts))


def _grid_starts(y_dev_max: float, n: float, fit_n: bool, class_I: bool, cost: Any,
                 n_best: int) -> list[dict[str, float]]:
    """Coarse grid of (class I) starting points, ranked by the exact free-run cost."""
    # beta is swept through the scale where beta * max|l| ~ 0.1 .. 10 (w saturates within the
    # excursion), gamma as a fraction of beta: class I needs -1 < gamma / beta <= 1.
    pts = []
    ns = (1.0, 2.0) if fit_n else (n,)
    for alpha, A, bs, r, nn in itertools.product((0.5, 0.8, 0.95), (0.5, 1.0, 2.0),
                                                 (0.1, 1.0, 10.0), (-0.5, 0.0, 0.5), ns):
        beta = bs / y_dev_max ** nn
        gamma = r * beta
        if class_I and bibo_class(A, beta, gamma) != "I":
            continue
        pts.append({"alpha": alpha, "A": A, "beta": beta, "gamma": gamma, "n": nn})
    scored = sorted(((cost(p), i) for i, p in enumerate(pts)))
    return [pts[i] for c, i in scored[:n_best] if math.isfinite(c)] or pts[:1]


# -- Bouc-Wen oscillator -------------------------------------------------------------------------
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


def _as_oscillator_params(p0: Any) -> OscillatorParameters:
    if isinstance(p0, OscillatorParameters):
        return p0
    if isinstance(p0, Mapping):
        return OscillatorParameters(**{k: float(v) for k, v in p0.items()})
    return OscillatorParameters.from_vector(p0)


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
        Force interpolation between samples, see :func:`upsample_input`.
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
    n_free = 6
    ua, ya = _check_pair(u, y, "N", "m", _SAMPLES_PER_PARAM * n_free)
    fs_ = positive_float("fs", fs, "Hz")
    r = positive_int("upsample", upsample)
    if interp not in INTERP_METHODS:
        raise IdentificationError(f"interp must be one of {INTERP_METHODS}, got {interp!r}")
    P0 = _as_oscillator_params(p0)
    periodic = period is not None
    if periodic:
        Np = positive_int("period", period, minimum=_SAMPLES_PER_PARAM * n_free)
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
    else:
        uf, yf = ua, ya
    N = uf.size
    m2 = 2 * r
    if periodic:
        if interp == "zoh":
            cols = np.repeat(uf[:, None], m2 + 1, axis=1)
        else:
            fine = np.append(upsample_input(uf, m2, interp, periodic=True), 0.0)
            fine[-1] = fine[0]
            cols = np.lib.stride_tricks.sliding_window_view(fine, m2 + 1)[::m2]
        n_int = N
    else:
        if interp == "zoh":
            cols = np.repeat(uf[:-1, None], m2 + 1, axis=1)
        else:
            cols = np.lib.stride_tricks.sliding_window_view(
                upsample_input(uf, m2, interp), m2 + 1)[::m2]
        n_int = N - 1

    # Parameter scaling by the starting values; the Wen products b = beta gamma, g = beta delta.
    b0 = P0.beta * P0.gamma
    g0 = P0.beta * P0.delta
    pstart = np.array([P0.m_L, P0.c_L, P0.k_L, P0.alpha, b0, g0])
    ps = np.where(np.abs(pstart) > 0, np.abs(pstart), 1.0)
    ps[4] = ps[5] = max(abs(b0), abs(g0), 1e-12)

    # Initial states from the data: y, spectral y' and y'', z from the force balance at p0.
    v_d, a_d = _spectral_derivatives(yf, fs_, periodic)
    z_d = uf - P0.m_L * a_d - P0.c_L * v_d - P0.k_L * yf
    Xg = np.vstack([yf, v_d, z_d])
    xs = np.maximum(np.max(np.abs(Xg), axis=1), 1e-12)

    osc = BoucWenOscillator(P0, smooth_eps=smooth_eps)
    F = osc.data_rate_function(fs_, r)
    Fm = F.map(n_int, "thread", 2) if parallel else F.map(n_int)
    n_nodes = N
    Xs = ca.MX.sym("Xs", 3, n_nodes)
    qs = ca.MX.sym("qs", n_free)
    q = qs * ca.DM(ps)
    p_full = ca.vertcat(q[0], q[1], q[2], q[3], 1.0, q[4], q[5], P0.nu)
    X = Xs * ca.repmat(ca.DM(xs), 1, n_nodes)
    Xstart = X if periodic else X[:, : n_int]
    Xnext = Fm(Xstart, ca.DM(cols.T), ca.repmat(p_full, 1, n_int))
    Xtarget = ca.horzcat(X[:, 1:], X[:, :1]) if periodic else X[:, 1:]
    gap = (Xnext - Xtarget) / ca.repmat(ca.DM(xs), 1, n_int)
    ynorm = float(np.mean(yf ** 2))
    cost = ca.sumsqr(X[0, :] - ca.DM(yf).T) / (N * ynorm)
    w = ca.vertcat(qs, ca.vec(Xs))
    nlp = {"x": w, "f": cost, "g": ca.vec(gap)}
    w0 = np.concatenate([pstart / ps, (Xg / xs[:, None]).ravel(order="F")])
    # Generous boxes: parameters within a factor `bound_factor` of the start (m_L > 0; c_L, k_L,
    # alpha >= 0), states within `bound_factor` times the initial guess's peak. They do not bind
    # at a sensible solution but keep IPOPT's trial points away from RK4 overflow.
    bf = positive_float("bound_factor", bound_factor)
    lbw = np.full(w0.size, -bf)
    ubw = np.full(w0.size, bf)
    lbw[:4] = [1.0 / bf, 0.0, 0.0, 0.0]
    opts = _ipopt_opts(tol, max_iter, print_level, ipopt_options)
    wopt, f, stats = _solve(nlp, w0, lbw, ubw, 0.0, 0.0, opts)
    elapsed = time.perf_counter() - t_start

    qopt = wopt[:n_free] * ps
    beta = P0.beta
    params = OscillatorParameters(m_L=qopt[0], c_L=max(qopt[1], 0.0), k_L=max(qopt[2], 0.0),
                                  alpha=max(qopt[3], 0.0), beta=beta, gamma=qopt[4] / beta,
                                  delta=qopt[5] / beta, nu=P0.nu)
    x_first = wopt[n_free: n_free + 3] * xs
    model = BoucWenOscillator(params)
    try:
        yh = model.simulate(uf, fs_, r, interp, x0=x_first, periodic=periodic,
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
                         n_samples=N)

