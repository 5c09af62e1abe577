"""Calibration of the virtual rig's physical parameters to rig logs by simulation error.

Each log's command ``u(k)`` is replayed open loop on a :class:`~mpc_muscle.rig.VirtualRig`
built with the log's settings (load, valves, supply pressure, command mode, ``Ts``; those a log
does not record come from ``rig``) and the candidate parameters, from the rig's rest state
(0 MPa, valves closed, static equilibrium: logs are taken to start at rest, as the rig's
``reset``). The prediction is the noise-free sensor reading (sensor noise and quantisation set
to zero for the replay; the physics is the rig's own, unchanged), compared with the logged
displacement [mm] and, when logged, pressure [MPa]. Residuals are divided by the channel's
standard deviation and by ``sqrt(N)`` of their log, so every log and channel weighs alike (times
an optional per-channel weight); the cost is half their sum of squares.

Parameters are fitted in log scale ``z = ln(x / x_prior)`` (linear relative scale for bounds
containing 0); the Jacobian of the diagnosis is by central differences of step 1e-2 in ``z``
(1 %: the rig's residual is piecewise smooth, with kinks at valve seating, dead band and end
stops, that a smaller forward step mistakes for slopes).
Identifiability is judged on the white-noise covariance at the optimum, ``A^-1 B A^-1`` with
``A = J^T J`` and ``B = sum_g s_g^2 J_g^T J_g`` (``s_g^2``: the residual variance of each log
and channel). The reported standard errors add the residuals' autocorrelation and their
dependence across logs (the same noise in two logs) and the 95 % intervals follow the cost
itself (profile likelihood, :mod:`.calibration_intervals`); residuals that do not look like the
sensor noise, logs with the same noise and a parameter at a bound raise a
``CalibrationWarning``. The first fit is started
again from seeded random points while its cost is far above the noise floor
(:mod:`.calibration_solve`). A parameter is *not identifiable* when it has no effect on the
logs (a zero Jacobian column), is stuck on a bound, or has a relative standard error above
``max_rel_se`` (with the weakest direction of the column-scaled Jacobian when it is
near-collinear with others); it is then kept at its prior value, never invented, and the others
are refitted without it (one at a time, the worst first).

Solver choice, measured (2-core laptop-class machine, default rig, Ts = 0.1 s, 100 substeps per
sample, a 30 s log): one replay of the exact Python rig takes 40 ms, a forward-difference
Jacobian of 4 parameters 160 ms, and ``scipy.optimize.least_squares`` (bounded trust region
``"trf"``) recovered 4 parameters from +-30 % errors to within 1.2 % in 32 replays, 1.7 s.
For CasADi + IPOPT the rig must be written again symbolically: a CasADi substep of only the
valve, orifice and force-balance part (no Bouc-Wen friction, end stops or valve seating),
``mapaccum``-ed over the 30 000 substeps, took 0.33 s to build, 15 ms per evaluation and 133 ms
per Jacobian of 4 parameters (SX virtual machine), so at best ~1.4x less per Gauss-Newton
iteration for a partial model, and a second home for the physics that every rig change would
have to follow. ``method="auto"`` is therefore ``least_squares(method="trf")`` on the rig itself.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import one_of
from ..exceptions import CalibrationWarning, IdentificationError
from ..ident.logs import Log, read_log
from ..metrics import fit_percent
from .calibration_intervals import (
    ResidualCheck,
    long_run_covariance,
    polish,
    profile_intervals,
    residual_checks,
    shared_noise,
)
from .calibration_solve import diagnose, solve, solve_with_restarts
from .parameters import RigParameters, unit_of
from .plant import VirtualRig
from .simulation_error import (
    FIT_CHANNELS,
    LogSettings,
    SimulationError,
    checked_parameters,
    parameter_bounds,
    simulate_log,
)

__all__ = ["Calibration", "calibrate", "default_parameters", "unit_of"]

Array = NDArray[np.float64]

_METHODS = ("auto", "trf", "dogbox")


def default_parameters(logs: Iterable[Log], rig: VirtualRig | None = None) -> list[str]:
    """Return the default calibration set for ``logs`` (identifiable from l and p).

    Rubber stiffness in contraction, pressure-dependent friction and compliance always; for
    proportional-valve logs the two orifice areas and the dead band, for On/Off logs the On/Off
    area, for pressure-mode logs the regulator lag (settings a log does not record: ``rig``'s).
    """
    names = ["k_contract", "friction_f1", "compliance"]
    kinds = {(s.valves, s.mode) for s in (LogSettings.of(log, rig) for log in logs)}
    if any(m == "pressure" for _, m in kinds):
        names.append("tau_regulator")
    if ("proportional", "valve") in kinds:
        names[:0] = ["supply_area", "discharge_area", "dead_band"]
    if ("onoff", "valve") in kinds:
        names.insert(0, "onoff_area")
    return names


@dataclass(frozen=True, eq=False)
class Calibration:
    """Result of :func:`calibrate`.

    Attributes
    ----------
    parameters : dict of str to float
        Calibrated value of each requested parameter (non-identifiable ones at their prior),
        in the field's unit (``models/virtual-rig.toml``).
    std_errors : dict of str to float
        Standard error of each (NaN for the non-identifiable ones), same unit, with the
        residuals' autocorrelation and dependence across logs
        (:func:`~mpc_muscle.rig.calibration_intervals.long_run_covariance`); a local slope:
        :attr:`intervals` follow the cost itself.
    fit_percent : dict of str to float
        Fit [%] (:func:`mpc_muscle.metrics.fit_percent`) of the calibrated rig per channel,
        the mean over the logs that have the channel.
    fit_percent_per_log : tuple of dict
        ``{channel: fit [%]}`` of the calibrated rig per log (in the order given).
    prior_fit_percent : tuple of dict
        The same for the prior rig.
    non_identifiable : dict of str to str
        Parameter -> why it is not identifiable from these logs (kept at the prior).
    rig_parameters : RigParameters
        All parameters of the calibrated rig.
    prior : RigParameters
        The parameters the fit started from.
    cost : float
        Final cost, half the sum of the scaled squared residuals [-].
    nfev : int
        Replays of all logs (Jacobian columns and intervals included).
    method : str
        The solver (``"scipy least_squares trf"``).
    logs : tuple of Log
        The logs.
    settings : tuple of LogSettings
        How each log was replayed.
    converged : bool
        Whether the last fit met its tolerances (``False``: ``max_nfev`` ran out).
    seed : int
        Sensor-noise seed of :attr:`rig`.
    intervals : dict of str to (float, float)
        ``(low, high)`` confidence interval of each parameter at :attr:`level` (NaN for the
        non-identifiable ones), same unit: profile likelihood with a threshold scaled by the
        residuals' autocorrelation (:mod:`~mpc_muscle.rig.calibration_intervals`). It holds
        for a model that describes the logs; see :attr:`warnings`.
    level : float
        Confidence level of :attr:`intervals` [-].
    checks : tuple of ResidualCheck
        Residuals of each log and channel against the sensor-noise model.
    warnings : tuple of str
        The problems the checks found (each also a ``CalibrationWarning``): the model does
        not describe the logs, so the intervals describe the best fit of this model, not
        necessarily the true values; logs that share their sensor noise
        (:func:`~mpc_muscle.rig.calibration_intervals.shared_noise`); parameters that ran to a
        bound.
    at_bound : dict of str to (str, float)
        Parameter -> ``("lower" | "upper", bound)`` for those the fit ran to a bound (field's
        unit); they are among :attr:`non_identifiable` and kept at the prior, not calibrated.
    """

    parameters: dict[str, float]
    std_errors: dict[str, float]
    fit_percent: dict[str, float]
    fit_percent_per_log: tuple[dict[str, float], ...]
    prior_fit_percent: tuple[dict[str, float], ...]
    non_identifiable: dict[str, str]
    rig_parameters: RigParameters
    prior: RigParameters
    cost: float
    nfev: int
    method: str
    logs: tuple[Log, ...]
    settings: tuple[LogSettings, ...]
    converged: bool = True
    seed: int = 0
    intervals: dict[str, tuple[float, float]] = field(default_factory=dict)
    level: float = 0.95
    checks: tuple[ResidualCheck, ...] = ()
    warnings: tuple[str, ...] = ()
    at_bound: dict[str, tuple[str, float]] = field(default_factory=dict)

    def status(self, name: str) -> str:
        """``"fitted"``, ``"at bound"`` or ``"not identifiable"`` (the last two: at the prior)."""
        if name in self.at_bound:
            return "at bound"
        return "not identifiable" if name in self.non_identifiable else "fitted"

    @property
    def rig(self) -> VirtualRig:
        """A calibrated :class:`VirtualRig` with the settings of the first log."""
        return self.settings[0].rig(self.rig_parameters, self.seed)

    def predict(self, index: int = 0, prior: bool = False) -> dict[str, Array]:
        """Return log ``index`` simulated on the calibrated (or the prior) rig.

        ``{"displacement": (N,) [mm], "pressure": (N,) [MPa]}``, noise-free (see
        :func:`~mpc_muscle.rig.simulate_log`).
        """
        params = self.prior if prior else self.rig_parameters
        return simulate_log(self.logs[index], params, self.settings[index])

    def notes(self) -> dict[str, str]:
        """Return the notes of the calibrated fields for the rig TOML (value, interval)."""
        n = len(self.logs)
        logs = f"{n} log{'s' if n != 1 else ''}"
        warn = f"; {len(self.warnings)} CalibrationWarning(s)" if self.warnings else ""
        out = {}
        for name, v in self.parameters.items():
            p0 = getattr(self.prior, name)
            if name in self.non_identifiable:
                out[name] = (f"not identifiable from the {logs} of the calibration "
                             f"({self.non_identifiable[name]}); kept at the prior {p0:.6g}")
            else:
                a, b = self.intervals.get(name, (math.nan, math.nan))
                out[name] = (f"calibrated from {logs}: {v:.6g}, {100 * self.level:g} % interval "
                             f"[{a:.6g}, {b:.6g}], std error {self.std_errors[name]:.2g} "
                             f"(prior {p0:.6g}{warn})")
        return out

    def save(self, path: str | Path) -> Path:
        """Write the calibrated rig TOML (``RigParameters.load(path)`` reads it); return it."""
        return self.rig_parameters.save(path, notes=self.notes())

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary: values, standard errors, fits, non-identifiable, cost."""
        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {"parameters": {k: num(v) for k, v in self.parameters.items()},
                "std_errors": {k: num(v) for k, v in self.std_errors.items()},
                "intervals": {k: [num(a), num(b)] for k, (a, b) in self.intervals.items()},
                "level": self.level,
                "prior": {k: num(getattr(self.prior, k)) for k in self.parameters},
                "fit_percent": self.fit_percent,
                "fit_percent_per_log": [{"source": log.source, **f} for log, f in
                                        zip(self.logs, self.fit_percent_per_log, strict=True)],
                "prior_fit_percent_per_log": [{"source": log.source, **f} for log, f in
                                              zip(self.logs, self.prior_fit_percent, strict=True)],
                "status": {k: self.status(k) for k in self.parameters},
                "at_bound": {k: {"side": side, "bound": b}
                             for k, (side, b) in self.at_bound.items()},
                "units": {k: unit_of(k) for k in self.parameters},
                "non_identifiable": self.non_identifiable, "cost": self.cost,
                "nfev": self.nfev, "method": self.method, "converged": self.converged,
                "residual_checks": [c.to_dict() for c in self.checks],
                "warnings": list(self.warnings)}

    def summary(self) -> str:
        """Return a text table: parameters, fits per log, a legend of the columns, warnings.

        A parameter kept at the prior shows ``at bound`` (the fit ran to a bound: not
        calibrated) or ``= prior`` (not identifiable) in the calibrated column, never the prior
        as if calibrated (:func:`~mpc_muscle.rig.calibration_table.calibration_table`).
        """
        from .calibration_table import calibration_table

        return calibration_table(self)


# ------------------------------------------------------------------------------------------


def _read(i: int, source: Any) -> Log:
    """Return ``read_log(source)``, named ``logs[i]`` when it has no path of its own."""
    try:
        log = read_log(source)
    except ValueError as exc:
        raise IdentificationError(f"logs[{i}]: {exc}") from None
    if log.source in ("", "Run"):
        log = replace(log, source=f"logs[{i}] ({log.source or 'Log'})")
    return log


def _parameter_names(parameters: Sequence[str] | None, logs: list[Log],
                     rig: VirtualRig | None = None) -> list[str]:
    """Return ``parameters`` checked as distinct ``RigParameters`` fields (default set: None)."""
    valid = [f.name for f in fields(RigParameters)]
    if parameters is None:
        return default_parameters(logs, rig)
    if isinstance(parameters, str):
        parameters = [parameters]
    names = list(parameters)
    if not names:
        raise IdentificationError("parameters: give at least one RigParameters field name")
    for name in names:
        if name not in valid:
            raise IdentificationError(f"parameter {name!r} is not a RigParameters field; "
                                      f"valid: {', '.join(valid)}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise IdentificationError(f"parameters: {dup} given more than once")
    return names


def calibrate(logs: Any, parameters: Sequence[str] | None = None,
              rig: VirtualRig | None = None, *,
              bounds: Mapping[str, tuple[float, float]] | None = None,
              weights: Mapping[str, float] | None = None, x0: Mapping[str, float] | None = None,
              method: str = "auto", max_nfev: int | None = None,
              max_rel_se: float = 0.1, level: float = 0.95, restarts: int = 3,
              restart_seed: int = 0) -> Calibration:
    """Fit rig parameters to logs by simulation error (see the module docstring).

    Parameters
    ----------
    logs : Log, Run, path or a sequence of them
        Rig logs (anything :func:`mpc_muscle.ident.read_log` reads) with ``command``,
        ``displacement`` [mm] and optionally ``pressure`` [MPa], each starting at rest.
    parameters : sequence of str, optional
        :class:`RigParameters` field names to fit (default: :func:`default_parameters`).
    rig : VirtualRig, optional
        Prior parameters (default ``RigParameters.load()``) and the settings (load [kg],
        valves, supply pressure [MPa]) of logs that do not record them; its seed is the
        calibrated rig's.
    bounds : dict, optional
        ``{name: (low, high)}`` in the field's unit (default ``x0/3 .. 3 x0``, narrowed to
        values the rig accepts).
    weights : dict, optional
        ``{channel: weight}`` on the std-scaled residuals (default 1; 0 leaves a channel out).
    x0 : dict, optional
        Start values (the prior) of any fields, overriding ``rig``'s.
    method : {"auto", "trf", "dogbox"}
        ``scipy.optimize.least_squares`` method (``"auto"``: ``"trf"``).
    max_nfev : int, optional
        Most residual evaluations of the solver per fit, Jacobians not counted (default
        ``50 * n_parameters``); :attr:`Calibration.converged` says whether it sufficed.
    max_rel_se : float
        Relative standard error above which a parameter counts as not identifiable (judged on
        the white-noise standard error: what the logs tell about it).
    level : float
        Confidence level of :attr:`Calibration.intervals`, in (0, 1).
    restarts : int
        Most restarts of the first fit from random starts while its cost stays above 10x the
        sensor noise's (a local minimum; :mod:`~mpc_muscle.rig.calibration_solve`), >= 0.
    restart_seed : int
        Seed of those starts.

    Returns
    -------
    Calibration

    Warns
    -----
    CalibrationWarning
        Residuals autocorrelated beyond white sensor noise, or an RMS residual far from the
        sensors' noise floor (:class:`~mpc_muscle.rig.calibration_intervals.ResidualCheck`);
        logs with the same noise sample by sample
        (:func:`~mpc_muscle.rig.calibration_intervals.shared_noise`); a parameter that ran to
        a bound (kept at the prior, :attr:`Calibration.at_bound`).

    Raises
    ------
    IdentificationError
        (a ``ValueError``) a parameter that is not a ``RigParameters`` field, bounds that do
        not contain the start value, a log that is too short (fewer than 10 samples per
        parameter), has NaN, gaps or non-uniform time (the message names log, column or
        parameter).
    """
    single = isinstance(logs, (str, os.PathLike, Log)) or hasattr(logs, "measured")
    items = [logs] if single else list(logs)
    if not items:
        raise IdentificationError("logs: give at least one log")
    logs_ = [_read(i, s) for i, s in enumerate(items)]
    names = _parameter_names(parameters, logs_, rig)
    one_of("method", method, _METHODS, error=IdentificationError)
    max_rel_se = float(max_rel_se)
    if not max_rel_se > 0:
        raise IdentificationError(f"max_rel_se must be > 0, got {max_rel_se!r}")
    level = float(level)
    if not 0 < level < 1:
        raise IdentificationError(f"level must be in (0, 1) [-], got {level!r}")
    if isinstance(restarts, bool) or not isinstance(restarts, int) or restarts < 0:
        raise IdentificationError(f"restarts must be an integer >= 0, got {restarts!r}")
    base = rig.params if rig is not None else RigParameters.load()
    x0 = dict(x0 or {})
    for name in x0:
        _parameter_names([name], logs_)
    prior = checked_parameters(base, x0, f"x0 {x0}")
    lo, hi = parameter_bounds(names, prior, bounds)
    settings = [LogSettings.of(log, rig) for log in logs_]
    prob = SimulationError(logs_, settings, prior, names, lo, hi, weights or {})
    n = len(names)
    z = np.zeros(n)
    J0 = prob.jacobian(z, range(n))
    prior_pred = prob.predictions(z)  # held: the prior's fit without replaying it again
    reasons: dict[str, str] = {}
    at_bound: dict[str, tuple[str, float]] = {}
    active = []
    for c in range(n):
        if not np.any(J0[:, c]):
            reasons[names[c]] = "no effect on the logs (its column of the Jacobian is zero)"
        else:
            active.append(c)
    solver = "trf" if method == "auto" else method
    se_all, iv_lo, iv_hi = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    cost = prob.cost(z)
    converged, first = True, True
    while active:
        res = (solve_with_restarts(prob, z, active, solver, max_nfev or 50 * n, restarts,
                                   restart_seed) if first else
               solve(prob, z, active, solver, max_nfev or 50 * n))
        first = False
        z = z.copy()
        z[active] = res.x
        cost, converged = float(res.cost), bool(res.status > 0)
        J = prob.jacobian(z, active)
        _se, worst = diagnose(prob, z, active, J, max_rel_se)
        if worst is None:
            z = polish(prob, z, active, J)
            V = long_run_covariance(prob, z, J)
            se_all[active] = np.sqrt(np.maximum(np.diag(V), 0.0))
            break
        reasons[names[worst[0]]] = worst[1]
        c = worst[0]
        tol = 1e-6 * max(1.0, abs(prob.zhi[c] - prob.zlo[c]))
        if z[c] <= prob.zlo[c] + tol or z[c] >= prob.zhi[c] - tol:
            side = "lower" if z[c] <= prob.zlo[c] + tol else "upper"
            at_bound[names[c]] = (side, float((lo if side == "lower" else hi)[c]))
        active.remove(worst[0])
        z[worst[0]] = 0.0  # back to the prior: not identifiable values are not invented
    cost = prob.cost(z)
    pred = prob.predictions(z)  # held: the profile below replays more than the cache keeps
    if active:
        iv_lo[active], iv_hi[active] = profile_intervals(prob, z, active, J, V, level)
    checks = residual_checks(prob, pred)
    found = tuple(f"{c.source} {c.channel}: {'; '.join(c.problems)}" for c in checks
                  if c.problems)
    for text in found:
        warnings.warn(f"calibration residuals do not look like the sensor noise, the intervals "
                      f"describe this model's best fit: {text}", CalibrationWarning, stacklevel=2)
    shared = tuple(shared_noise(prob, pred))
    bound_texts = tuple(
        f"{name} ran to its {side} bound {b:.6g} {unit_of(name)}: not calibrated, kept at the "
        f"prior {getattr(prior, name):.6g} (the logs pull it beyond the bounds: a model error, "
        "a parameter that changed and is not calibrated, or bounds= too narrow)"
        for name, (side, b) in at_bound.items())
    for text in shared + bound_texts:
        warnings.warn(f"calibration: {text}", CalibrationWarning, stacklevel=2)
    found += shared + bound_texts
    cal = _result(prob, z, se_all, reasons, cost, f"scipy least_squares {solver}",
                  converged, 0 if rig is None else rig.seed, pred, prior_pred)
    x_lo, x_hi = prob.to_x(iv_lo), prob.to_x(iv_hi)
    return replace(cal, intervals={nm: (float(a), float(b)) for nm, a, b in
                                   zip(names, x_lo, x_hi, strict=True)},
                   level=level, checks=tuple(checks), warnings=found, at_bound=at_bound)


def _result(prob: SimulationError, z: Array, se_z: Array, reasons: dict[str, str], cost: float,
            method: str, converged: bool, seed: int, pred: list[dict[str, Array]],
            prior_pred: list[dict[str, Array]]) -> Calibration:
    x = prob.to_x(z)
    se_x = np.where(prob.log_scale, x * se_z, prob.scale * se_z)
    params = prob.params(z)
    fits: list[dict[str, float]] = []
    prior_fits: list[dict[str, float]] = []
    for log, chans, p1, p0 in zip(prob.logs, prob.channels, pred, prior_pred, strict=True):
        for p, out in ((p1, fits), (p0, prior_fits)):
            out.append({ch: fit_percent(log.channels[ch], p[ch]) for ch, _ in chans})
    mean_fit = {ch: float(np.mean([f[ch] for f in fits if ch in f]))
                for ch in FIT_CHANNELS if any(ch in f for f in fits)}
    return Calibration(
        parameters={n: float(v) for n, v in zip(prob.names, x, strict=True)},
        std_errors={n: float(v) for n, v in zip(prob.names, se_x, strict=True)},
        fit_percent=mean_fit, fit_percent_per_log=tuple(fits),
        prior_fit_percent=tuple(prior_fits), non_identifiable=dict(reasons),
        rig_parameters=params, prior=prob.prior, cost=cost, nfev=prob.nfev, method=method,
        logs=tuple(prob.logs), settings=tuple(prob.settings), converged=converged, seed=seed)
