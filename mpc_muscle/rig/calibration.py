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
Standard errors come from the Jacobian at the optimum, ``cov = A^-1 B A^-1`` with ``A = J^T J``
and ``B = sum_g s_g^2 J_g^T J_g`` (``s_g^2``: the residual variance of each log and channel).
A parameter is *not identifiable* when it has no effect on the logs (a zero Jacobian column), is
stuck on a bound, or has a relative standard error above ``max_rel_se`` (with the weakest
direction of the column-scaled Jacobian when it is near-collinear with others); it is then kept
at its prior value, never invented, and the others are refitted without it (one at a time, the
worst first).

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
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import IdentificationError
from ..ident.logs import Log, read_log
from ..metrics import fit_percent
from .parameters import RigParameters
from .plant import VirtualRig
from .simulation_error import (
    FIT_CHANNELS,
    LogSettings,
    SimulationError,
    checked_parameters,
    parameter_bounds,
    simulate_log,
)

__all__ = ["Calibration", "calibrate", "default_parameters"]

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
        Standard error of each (NaN for the non-identifiable ones), same unit.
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
        Replays of all logs (Jacobian columns included).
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
        """Return the notes of the calibrated fields for the rig TOML (value +- std error)."""
        n = len(self.logs)
        logs = f"{n} log{'s' if n != 1 else ''}"
        out = {}
        for name, v in self.parameters.items():
            p0 = getattr(self.prior, name)
            if name in self.non_identifiable:
                out[name] = (f"not identifiable from the {logs} of the calibration "
                             f"({self.non_identifiable[name]}); kept at the prior {p0:.6g}")
            else:
                out[name] = (f"calibrated from {logs}: {v:.6g} +- {self.std_errors[name]:.2g}"
                             f" (prior {p0:.6g})")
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
                "prior": {k: num(getattr(self.prior, k)) for k in self.parameters},
                "fit_percent": self.fit_percent,
                "fit_percent_per_log": [{"source": log.source, **f} for log, f in
                                        zip(self.logs, self.fit_percent_per_log)],
                "prior_fit_percent_per_log": [{"source": log.source, **f} for log, f in
                                              zip(self.logs, self.prior_fit_percent)],
                "non_identifiable": self.non_identifiable, "cost": self.cost,
                "nfev": self.nfev, "method": self.method, "converged": self.converged}

    def summary(self) -> str:
        """Return a text table: parameters with standard errors, then fits per log."""
        lines = [f"{'parameter':<18} {'prior':>11} {'calibrated':>11} {'std error':>10} "
                 f"{'rel.':>7}  status"]
        for name, v in self.parameters.items():
            se = self.std_errors[name]
            rel = f"{100 * se / abs(v):6.2f}%" if math.isfinite(se) and v else "      -"
            status = ("not identifiable: " + self.non_identifiable[name]
                      if name in self.non_identifiable else "fitted")
            lines.append(f"{name:<18} {getattr(self.prior, name):>11.5g} {v:>11.5g} "
                         f"{se:>10.3g} {rel:>7}  {status}")
        lines.append("")
        lines.append(f"{'log':<40} {'channel':<13} {'prior fit':>10} {'fit':>8}")
        for log, prior, fit in zip(self.logs, self.prior_fit_percent, self.fit_percent_per_log):
            for ch, f in fit.items():
                lines.append(f"{log.source[-40:]:<40} {ch:<13} {prior[ch]:>9.2f}% {f:>7.2f}%")
        lines.append(f"cost {self.cost:.4g}, {self.nfev} replays, {self.method}"
                     + ("" if self.converged else ", NOT CONVERGED (raise max_nfev)"))
        return "\n".join(lines)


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


def _weakest_direction(J: Array, names: list[str]) -> tuple[float, str]:
    """Return min / max singular value of the column-scaled ``J`` and the weakest direction."""
    norms = np.linalg.norm(J, axis=0)
    _, s, Vt = np.linalg.svd(J / np.where(norms > 0, norms, 1.0), full_matrices=False)
    v = Vt[-1]
    order = [int(i) for i in np.argsort(-np.abs(v)) if abs(v[i]) >= 0.2]
    text = " ".join(f"{v[i]:+.2f} ln {names[i]}" for i in order)
    return float(s[-1] / s[0]), text


def _diagnose(prob: SimulationError, z: Array, active: list[int], J: Array,
              max_rel_se: float) -> tuple[Array, tuple[int, str] | None]:
    """Return the standard errors of ``z[active]`` and the worst non-identifiable one."""
    se = np.sqrt(np.maximum(np.diag(prob.covariance(z, J)), 0.0))
    names = [prob.names[c] for c in active]
    x = prob.to_x(z)
    worst: tuple[float, int, str] | None = None
    for j, c in enumerate(active):
        tol = 1e-6 * max(1.0, abs(prob.zhi[c] - prob.zlo[c]))
        rel = se[j] if prob.log_scale[c] else se[j] * prob.scale[c] / max(abs(x[c]), 1e-300)
        if z[c] <= prob.zlo[c] + tol or z[c] >= prob.zhi[c] - tol:
            cand = (math.inf, c, f"at its bound {x[c]:.6g}: the fit pushes it outside the bounds")
        elif rel > max_rel_se:
            cand = (rel, c, f"relative standard error {100 * rel:.0f} % > "
                            f"{100 * max_rel_se:.0f} %")
        else:
            continue
        if worst is None or cand[0] >= worst[0]:
            worst = cand
    if worst is not None and len(active) > 1 and math.isfinite(worst[0]):
        ratio, direction = _weakest_direction(J, names)
        if ratio < 0.05 and prob.names[worst[1]] in direction:
            worst = (worst[0], worst[1], worst[2] + f"; near-collinear, the weakest direction "
                     f"is {direction} (only the combination is identified)")
    return se, None if worst is None else (worst[1], worst[2])


def calibrate(logs: Any, parameters: Sequence[str] | None = None,
              rig: VirtualRig | None = None, *,
              bounds: Mapping[str, tuple[float, float]] | None = None,
              weights: Mapping[str, float] | None = None, x0: Mapping[str, float] | None = None,
              method: str = "auto", max_nfev: int | None = None,
              max_rel_se: float = 0.1) -> Calibration:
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
        Relative standard error above which a parameter counts as not identifiable.

    Returns
    -------
    Calibration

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
    if method not in _METHODS:
        raise IdentificationError(f"method must be one of {_METHODS}, got {method!r}")
    max_rel_se = float(max_rel_se)
    if not max_rel_se > 0:
        raise IdentificationError(f"max_rel_se must be > 0, got {max_rel_se!r}")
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
    active = []
    for c in range(n):
        if not np.any(J0[:, c]):
            reasons[names[c]] = "no effect on the logs (its column of the Jacobian is zero)"
        else:
            active.append(c)
    solver = "trf" if method == "auto" else method
    se_all = np.full(n, np.nan)
    cost = prob.cost(z)
    converged = True
    while active:
        res = _solve(prob, z, active, solver, max_nfev or 50 * n)
        z = z.copy()
        z[active] = res.x
        cost, converged = float(res.cost), bool(res.status > 0)
        J = prob.jacobian(z, active)
        se, worst = _diagnose(prob, z, active, J, max_rel_se)
        if worst is None:
            se_all[active] = se
            break
        reasons[names[worst[0]]] = worst[1]
        active.remove(worst[0])
        z[worst[0]] = 0.0  # back to the prior: not identifiable values are not invented
    if not active:
        cost = prob.cost(z)
    return _result(prob, z, se_all, reasons, cost, f"scipy least_squares {solver}",
                   converged, 0 if rig is None else rig.seed, prior_pred)


def _solve(prob: SimulationError, z: Array, active: list[int], solver: str,
           max_nfev: int) -> Any:
    """Fit ``z[active]`` (the others fixed) with ``least_squares`` and our Jacobian."""
    def embed(za: Array) -> Array:
        zz = z.copy()
        zz[active] = za
        return zz

    from scipy.optimize import least_squares  # loaded where used (~0.2 s)

    return least_squares(lambda za: prob.residual(embed(za)),
                         z[active], jac=lambda za: prob.jacobian(embed(za), active),
                         bounds=(prob.zlo[active], prob.zhi[active]), method=solver,
                         x_scale=1.0, ftol=1e-8, xtol=1e-8, gtol=1e-8, max_nfev=max_nfev)


def _result(prob: SimulationError, z: Array, se_z: Array, reasons: dict[str, str], cost: float,
            method: str, converged: bool, seed: int,
            prior_pred: list[dict[str, Array]]) -> Calibration:
    x = prob.to_x(z)
    se_x = np.where(prob.log_scale, x * se_z, prob.scale * se_z)
    params = prob.params(z)
    fits: list[dict[str, float]] = []
    prior_fits: list[dict[str, float]] = []
    for log, chans, pred, pred0 in zip(prob.logs, prob.channels, prob.predictions(z), prior_pred):
        for p, out in ((pred, fits), (pred0, prior_fits)):
            out.append({ch: fit_percent(log.channels[ch], p[ch]) for ch, _ in chans})
    mean_fit = {ch: float(np.mean([f[ch] for f in fits if ch in f]))
                for ch in FIT_CHANNELS if any(ch in f for f in fits)}
    return Calibration(
        parameters={n: float(v) for n, v in zip(prob.names, x)},
        std_errors={n: float(v) for n, v in zip(prob.names, se_x)},
        fit_percent=mean_fit, fit_percent_per_log=tuple(fits),
        prior_fit_percent=tuple(prior_fits), non_identifiable=dict(reasons),
        rig_parameters=params, prior=prob.prior, cost=cost, nfev=prob.nfev, method=method,
        logs=tuple(prob.logs), settings=tuple(prob.settings), converged=converged, seed=seed)
