"""Output-error fit of the Bouc-Wen part of the hysteresis-ARX hybrid (CasADi + IPOPT).

:func:`fit_hysteresis_arx` solves ``min_p sum_k (y(k) - yhat(k; p))^2`` over the free run
``yhat`` of the hybrid of Eq. 4.25 / 5.56 with its ARX part held fixed, for ``p = (alpha, A,
beta, gamma(, n))``: single shooting over the hybrid's symbolic step (``mapaccum``) with the
smooth ``|x| ~ sqrt(x^2 + eps^2)`` and the class I conditions of Table 4.1 as constraints (SPEC
section 4; the thesis tuned Tables 4.2, 4.3 and 5.3 by trial and error).
"""

from __future__ import annotations

import itertools
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_float, one_of, positive_float, positive_int
from ..dynamics.arx import ARX
from ..dynamics.boucwen import FORMS, BoucWen, bibo_class, increment
from ..dynamics.hybrid import HysteresisARX
from ..exceptions import IdentificationError
from ._fit_support import SAMPLES_PER_PARAM, check_pair, nlpsol_options, solve_nlp
from .metrics import fit_percent

__all__ = ["HYBRID_PARAM_NAMES", "BoucWenFit", "fit_hysteresis_arx"]

#: Names of the hysteresis parameters of the hybrid, in the order of ``HysteresisARX.params``.
HYBRID_PARAM_NAMES: tuple[str, ...] = ("alpha", "A", "beta", "gamma", "n")

# (lbw, ubw, lbg, ubg) of the NLP
_Bounds = tuple[list[float], list[float], list[float], list[float]]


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


@dataclass(frozen=True)
class _HybridData:
    """The checked record and settings of one fit (units of ``arx``)."""

    arx: ARX
    u: NDArray[np.float64]     # input u(0) .. u(N-1), shape (N,)
    y: NDArray[np.float64]     # measured l(0) .. l(N-1), shape (N,)
    n: float                   # Bouc-Wen exponent (the start when fitted) [-]
    fit_n: bool
    form: str
    eps: float                 # smoothing of |.| in the NLP [output unit]
    l_init: float              # l(0) [output unit]
    w_init: float              # w(0) [output unit]
    y_dev_max: float           # max(max |y - y_op|, ptp y) [output unit]
    den: float                 # ||y - mean y||^2 [output unit^2]

    @property
    def n_free(self) -> int:
        return 5 if self.fit_n else 4


def _check_hybrid(u: ArrayLike, y: ArrayLike, arx: ARX, n: float, fit_n: bool, form: str,
                  smooth_eps: float, y0: float | None, w0: float) -> _HybridData:
    if not isinstance(arx, ARX):
        raise IdentificationError(f"arx must be an ARX model, got {type(arx).__name__}")
    one_of("form", form, FORMS, error=IdentificationError)
    n_free = 5 if fit_n else 4
    min_len = max(SAMPLES_PER_PARAM * n_free, arx.na + arx.nb + arx.nk + 2)
    ua, ya = check_pair(u, y, arx.input_unit, arx.output_unit, min_len)
    n_val = finite_float("n", n, "-", lo=1.0)
    eps = positive_float("smooth_eps", smooth_eps, arx.output_unit)
    w_init = finite_float("w0", w0, arx.output_unit)
    l_init = float(ya[0]) if y0 is None else finite_float("y0", y0, arx.output_unit)
    yd = ya - arx.y_op
    y_dev_max = max(float(np.max(np.abs(yd))), float(np.ptp(ya)))
    den = float(np.sum((ya - ya.mean()) ** 2))
    return _HybridData(arx, ua, ya, n_val, fit_n, form, eps, l_init, w_init, y_dev_max, den)


def _hybrid_step(arx: ARX, form: str, eps: float, n_fixed: float | None) -> ca.Function:
    """Return ``step(x, u, q) -> x_next`` of the hybrid with the smooth |.|.

    ``q = [alpha, A, beta, gamma(, n)]`` physical, ``u`` the input deviation from ``u_op``.
    """
    x = ca.SX.sym("x", arx.nx + 1)
    u = ca.SX.sym("u")
    q = ca.SX.sym("q", 4 if n_fixed is not None else 5)
    alpha, A, beta, gamma = q[0], q[1], q[2], q[3]
    n: Any = n_fixed if n_fixed is not None else q[4]
    xa = x[: arx.nx]
    w = x[arx.nx]
    xn = arx.step_expression(xa, u, ca.DM(arx.theta))
    l_next = xn[0] + float(arx.theta[0]) * (1 - alpha) * (w - xa[0])
    e2 = eps * eps
    w_next = w + increment(w, l_next - xa[0], A, beta, gamma, n, form,
                           lambda v: ca.sqrt(v * v + e2))
    rest = [xn[i] for i in range(1, arx.nx)]
    return ca.Function("hysteresis_arx_smooth", [x, u, q], [ca.vertcat(l_next, *rest, w_next)],
                       ["x", "u", "q"], ["x_next"])


def _hybrid_nlp(d: _HybridData, class_I: bool, eps_class: float,
                n_max: float, max_increment: float | None = None
                ) -> tuple[dict[str, Any], NDArray[np.float64], _Bounds]:
    """Single-shooting NLP in the scaled ``qs = q / s``: ``(nlp, s, bounds)``.

    Scaling: ``alpha``, ``A`` order one; ``beta``, ``gamma`` in units of ``1 / y_dev_max^n``.
    """
    arx, N = d.arx, d.u.size
    du = d.u - arx.u_op
    yd = d.y - arx.y_op
    s = np.array([1.0, 1.0, d.y_dev_max ** -d.n, d.y_dev_max ** -d.n, 1.0])[: d.n_free]
    step = _hybrid_step(arx, d.form, d.eps, None if d.fit_n else d.n)
    roll = step.mapaccum("hysteresis_arx_roll", N - 1)
    qs = ca.MX.sym("qs", d.n_free)
    q = qs * ca.DM(s)
    xinit = np.zeros(arx.nx + 1)
    xinit[: arx.na] = d.l_init - arx.y_op
    xinit[-1] = d.w_init
    X = roll(ca.DM(xinit), ca.DM(du[:-1]).T, ca.repmat(q, 1, N - 1))
    e = ca.DM(yd[1:]).T - X[0, :]
    cost = ca.sumsqr(e) / d.den
    g = []
    lbg: list[float] = []
    ubg: list[float] = []
    if class_I:
        g += [qs[2] + qs[3], qs[2] - qs[3]]  # beta + gamma >= eps, beta - gamma >= 0 (scaled)
        lbg += [eps_class, 0.0]
        ubg += [math.inf, math.inf]
    if max_increment is not None:
        # the forward difference of Eq. 4.24 (n = 1) keeps w within its bound for every
        # one-sample change up to max_increment: (beta +- gamma) * max_increment <= 1
        lim = 1.0 / (float(s[2]) * max_increment)
        g += [qs[2] + qs[3], qs[2] - qs[3]]
        lbg += [-math.inf, -math.inf]
        ubg += [lim, lim]
    lbw = [0.0, eps_class if class_I else -math.inf, -math.inf, -math.inf]
    ubw = [1.0, math.inf, math.inf, math.inf]
    if d.fit_n:
        lbw.append(1.0)
        ubw.append(finite_float("n_max", n_max, "-", lo=1.0, lo_open=True))
    nlp = {"x": qs, "f": cost, "g": ca.vertcat(*g) if g else ca.MX(0, 1)}
    return nlp, s, (lbw, ubw, lbg, ubg)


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


def _free_run_cost(d: _HybridData, q: Mapping[str, float]) -> float:
    """Exact-|.| cost ``||y - yhat||^2 / ||y - mean y||^2`` (inf if the run is unusable)."""
    yh = _simulate_hybrid(d.arx, q, d.u, d.l_init, d.w_init, d.form)
    return math.inf if yh is None else float(np.sum((d.y - yh) ** 2)) / d.den


def _grid_starts(y_dev_max: float, n: float, fit_n: bool, class_I: bool,
                 cost: Callable[[dict[str, float]], float],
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


def _starting_points(d: _HybridData, x0: Mapping[str, float] | None, grid: bool,
                     class_I: bool, n_grid_starts: int) -> list[dict[str, float]]:
    """``x0`` (checked) and / or the best points of the coarse grid."""
    starts: list[dict[str, float]] = []
    if x0 is not None:
        missing = {"alpha", "A", "beta", "gamma"} - set(x0)
        if missing:
            raise IdentificationError(f"x0 lacks starting values for {sorted(missing)} "
                                      "(keys alpha, A, beta, gamma[, n])")
        st = {k: finite_float(f"x0[{k!r}]", x0[k]) for k in ("alpha", "A", "beta", "gamma")}
        st["n"] = finite_float("x0['n']", x0.get("n", d.n), "-", lo=1.0)
        starts.append(st)
    if grid or x0 is None:
        starts += _grid_starts(d.y_dev_max, d.n, d.fit_n, class_I,
                               lambda q: _free_run_cost(d, q),
                               positive_int("n_grid_starts", n_grid_starts))
    return starts


def _best_solve(nlp: dict[str, Any], s: NDArray[np.float64], bounds: _Bounds,
                starts: list[dict[str, float]], opts: dict[str, Any],
                n_free: int) -> tuple[float, NDArray[np.float64], dict[str, Any],
                                      dict[str, float]]:
    """IPOPT from every start: ``(cost, q_opt physical, stats, start)`` of the lowest cost."""
    lbw, ubw, lbg, ubg = bounds
    best: tuple[float, NDArray[np.float64], dict[str, Any], dict[str, float]] | None = None
    for st in starts:
        q0 = np.array([st[k] for k in HYBRID_PARAM_NAMES[:n_free]])
        q0[0] = min(max(q0[0], 0.0), 1.0)
        wopt, f, stats = solve_nlp(nlp, q0 / s, lbw, ubw, lbg, ubg, opts)
        if not math.isfinite(f):
            continue
        if best is None or f < best[0]:
            best = (f, wopt * s, stats, st)
    if best is None:
        raise IdentificationError("the Bouc-Wen fit failed from every starting point "
                                  "(non-finite cost); check the ARX model and the data")
    return best


def _project_class_I(params: dict[str, float], sb: float, eps_class: float) -> None:
    """Move ``params`` onto class I exactly (``sb``: the scale of ``beta``, ``gamma``)."""
    # IPOPT satisfies the constraints to its tolerance only; the change is of the order of tol,
    # so the fit is unaffected.
    params["A"] = max(params["A"], eps_class)
    params["gamma"] = min(params["gamma"], params["beta"])
    if params["beta"] + params["gamma"] < eps_class * sb:
        params["beta"] = max(params["beta"], 0.5 * eps_class * sb + abs(params["gamma"]))
        params["gamma"] = min(params["gamma"], params["beta"])


def _fitted_params(d: _HybridData, qopt: NDArray[np.float64], s: NDArray[np.float64],
                   class_I: bool, eps_class: float) -> dict[str, float]:
    params = dict(zip(HYBRID_PARAM_NAMES[:d.n_free], (float(v) for v in qopt), strict=True))
    if not d.fit_n:
        params["n"] = d.n
    params["alpha"] = min(max(params["alpha"], 0.0), 1.0)
    if class_I:
        _project_class_I(params, float(s[2]), eps_class)
    return params


def fit_hysteresis_arx(u: ArrayLike, y: ArrayLike, arx: ARX, *, n: float = 1.0,
                       fit_n: bool = False, x0: Mapping[str, float] | None = None,
                       grid: bool = False, form: str = "wen", smooth_eps: float = 1e-6,
                       class_I: bool = True, y0: float | None = None, w0: float = 0.0,
                       eps_class: float = 1e-9,
                       n_max: float = 5.0, n_grid_starts: int = 3, tol: float = 1e-12,
                       max_iter: int = 500, print_level: int = 0,
                       ipopt_options: Mapping[str, Any] | None = None,
                       max_increment: float | None = None) -> BoucWenFit:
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
    max_increment : float, optional
        The largest one-sample change of the output the model must handle [output unit]
        (``n = 1``). The forward difference of Eq. 4.24 then keeps ``w`` within its Table 4.1
        bound ``A / (beta + gamma)`` for every step up to it: ``(beta + gamma) m <= 1`` and
        ``(beta - gamma) m <= 1`` (beyond ``(beta - gamma) m = 2`` the update diverges: a model
        that does is of no use to a predictor at this sampling period). Default: no limit.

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
    d = _check_hybrid(u, y, arx, n, fit_n, form, smooth_eps, y0, w0)
    if max_increment is not None:
        max_increment = positive_float("max_increment", max_increment, "output unit")
        if fit_n or d.n != 1.0:
            raise ValueError("max_increment applies to n = 1 (the thesis's hybrid), got "
                             f"n = {n!r}{' fitted' if fit_n else ''}")
    nlp, s, bounds = _hybrid_nlp(d, class_I, eps_class, n_max, max_increment)
    opts = nlpsol_options(tol, max_iter, print_level, ipopt_options)
    starts = _starting_points(d, x0, grid, class_I, n_grid_starts)
    f, qopt, stats, st = _best_solve(nlp, s, bounds, starts, opts, d.n_free)
    params = _fitted_params(d, qopt, s, class_I, eps_class)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bw = BoucWen(params["A"], params["beta"], params["gamma"], params["n"], form,
                     allow_class_v=True, Ts=arx.Ts)
        model = HysteresisARX(arx, bw, params["alpha"])
    yh = model.simulate(d.u, y0=d.l_init, w0=d.w_init)
    return BoucWenFit(model=model, params=params, fit_percent=fit_percent(d.y, yh),
                      bibo_class=bibo_class(params["A"], params["beta"], params["gamma"]),
                      cost=f, status=str(stats.get("return_status", "")),
                      success=bool(stats.get("success", False)),
                      iterations=int(stats.get("iter_count", -1)),
                      time=time.perf_counter() - t_start, start=dict(st),
                      n_starts=len(starts))
