"""Simulation error of the virtual rig on logs: replay, scaled residuals, Jacobian, covariance.

The residuals that :func:`mpc_muscle.rig.calibrate` minimises (see its module for the method).
A log's command is replayed open loop on a :class:`~mpc_muscle.rig.VirtualRig` built with the
log's settings (:class:`LogSettings`) from the rig's rest state; the prediction is the noise-free
sensor reading (sensor noise and quantisation zeroed for the replay, the physics unchanged).
Units: displacement [mm], pressure [MPa], command [V] ([MPa] in pressure mode), time [s].
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from ..exceptions import IdentificationError
from ..ident.logs import Log
from .parameters import RigParameters
from .plant import VirtualRig

__all__ = [
    "FD_STEP",
    "FIT_CHANNELS",
    "LogSettings",
    "SimulationError",
    "channel_weights",
    "checked_parameters",
    "parameter_bounds",
    "simulate_log",
]

Array = NDArray[np.float64]

#: Channels compared by the simulation error (others, e.g. the pulse flowmeters, are not).
FIT_CHANNELS = ("displacement", "pressure")
#: Central-difference step in the scaled parameter ``z`` (1 % of a log-scaled parameter).
FD_STEP = 1e-2
#: Sensor fields zeroed for the replay: the prediction is the noise-free reading.
_NOISELESS = {"pot_noise": 0.0, "pot_resolution": 0.0, "pressure_noise": 0.0,
              "pressure_resolution": 0.0}
_MIN_SAMPLES_PER_PARAMETER = 10
#: Replays :meth:`SimulationError.predictions` keeps (a Jacobian of 15 parameters and more).
_CACHE_ENTRIES = 32


@dataclass(frozen=True)
class LogSettings:
    """Settings of the rig that produced a log (how it is replayed).

    Attributes
    ----------
    load_kg : float
        Hanging load [kg].
    Ts : float
        Sample period [s].
    valves : str
        ``"proportional"`` or ``"onoff"``.
    supply_pressure : float
        Tap pressure [MPa].
    mode : str
        ``"valve"`` (command [V]) or ``"pressure"`` (command [MPa]).
    flowmeters : str
        Flowmeter set (no effect on the fitted channels).
    """

    load_kg: float
    Ts: float
    valves: str = "proportional"
    supply_pressure: float = 0.27
    mode: str = "valve"
    flowmeters: str = "fig6.12"

    @classmethod
    def of(cls, log: Log, rig: VirtualRig | None = None) -> LogSettings:
        """Return the settings recorded in ``log.meta``, the others from ``rig`` (or defaults)."""
        base = {} if rig is None else {
            "load_kg": rig.load_kg, "valves": rig.valves_kind,
            "supply_pressure": rig.supply_pressure, "mode": rig.mode,
            "flowmeters": rig.flowmeters}
        kw: dict[str, Any] = {"load_kg": 0.0, **base}
        for k in ("load_kg", "valves", "supply_pressure", "mode", "flowmeters"):
            if log.meta.get(k) is not None:
                kw[k] = log.meta[k]
        return cls(Ts=float(log.Ts), **kw)

    def rig(self, params: RigParameters, seed: int = 0) -> VirtualRig:
        """Return a :class:`VirtualRig` with these settings and ``params``."""
        return VirtualRig(self.load_kg, self.Ts, self.valves, self.supply_pressure, seed,
                          mode=self.mode, flowmeters=self.flowmeters, params=params)


def simulate_log(log: Log, params: RigParameters, settings: LogSettings | None = None,
           rig: VirtualRig | None = None) -> dict[str, Array]:
    """Replay ``log``'s command open loop on the rig; return the noise-free readings.

    Parameters
    ----------
    log : Log
        The log (its ``command`` channel [V], or [MPa] in pressure mode, is applied from
        ``t(k)`` to ``t(k+1)``).
    params : RigParameters
        The rig's parameters (the sensor noise and quantisation are set to zero).
    settings : LogSettings, optional
        How to build the rig (default: :meth:`LogSettings.of` ``(log, rig)``).
    rig : VirtualRig, optional
        Settings for those the log does not record.

    Returns
    -------
    dict
        ``{"displacement": (N,) [mm], "pressure": (N,) [MPa]}``, sample 0 the rest state.
    """
    s = settings if settings is not None else LogSettings.of(log, rig)
    plant = s.rig(replace(params, **_NOISELESS))
    u = log.channel("command")
    n = u.size
    y, p = np.empty(n), np.empty(n)
    m = plant.reset()
    y[0], p[0] = m.displacement, m.pressure
    step = plant.step
    for k in range(n - 1):
        m = step(float(u[k]))
        y[k + 1], p[k + 1] = m.displacement, m.pressure
    return {"displacement": y, "pressure": p}


def checked_parameters(params: RigParameters, changes: Mapping[str, float],
                       what: str) -> RigParameters:
    """Return ``dataclasses.replace(params, **changes)``; its ``ValueError`` names ``what``."""
    try:
        return replace(params, **changes)
    except (ValueError, TypeError) as exc:
        raise IdentificationError(f"{what}: not valid rig parameters ({exc})") from None


def _shrunk_bound(prior: RigParameters, name: str, x0: float, factor: float) -> float:
    """``x0 * factor`` moved toward ``x0`` (geometric bisection) until the rig accepts it."""
    e = x0 * factor
    for _ in range(40):
        try:
            replace(prior, **{name: e})
            return e
        except ValueError:
            e = math.copysign(math.sqrt(abs(e * x0)), x0)
    return x0


def parameter_bounds(names: list[str], prior: RigParameters,
                     bounds: Mapping[str, tuple[float, float]] | None) -> tuple[Array, Array]:
    """Return the bounds ``(low, high)`` of ``names``, each shape ``(n,)`` in the field's unit.

    ``bounds`` gives some (each must contain the prior value and be valid rig parameters at
    both ends); the others default to ``x0/3 .. 3 x0``, moved toward ``x0`` where the rig
    rejects them (e.g. ``cd <= 1``). A parameter at 0 needs explicit bounds.
    """
    bounds = dict(bounds or {})
    extra = sorted(set(bounds) - set(names))
    if extra:
        raise IdentificationError(f"bounds: {extra} are not among the calibrated parameters "
                                  f"{names}")
    lo, hi = np.empty(len(names)), np.empty(len(names))
    for i, name in enumerate(names):
        x0 = float(getattr(prior, name))
        if name in bounds:
            try:
                a, b = (float(v) for v in bounds[name])
            except (TypeError, ValueError):
                raise IdentificationError(f"bounds[{name!r}] must be (low, high), got "
                                          f"{bounds[name]!r}") from None
            if not (math.isfinite(a) and math.isfinite(b) and a < b):
                raise IdentificationError(f"bounds[{name!r}] = ({a:g}, {b:g}): need finite "
                                          "low < high")
            if not a <= x0 <= b:
                raise IdentificationError(f"bounds[{name!r}] = ({a:g}, {b:g}) do not contain "
                                          f"the start value {name} = {x0:g}")
            for e in (a, b):
                checked_parameters(prior, {name: e}, f"bounds[{name!r}] end {e:g}")
        elif x0 == 0.0:
            raise IdentificationError(f"parameter {name!r} starts at 0: give its bounds "
                                      "(the default bounds are x0/3 .. 3 x0)")
        else:
            a, b = sorted((_shrunk_bound(prior, name, x0, 1 / 3),
                           _shrunk_bound(prior, name, x0, 3.0)))
        lo[i], hi[i] = a, b
    return lo, hi


def channel_weights(log: Log, weights: Mapping[str, float], n_par: int) -> list[tuple[str, float]]:
    """Return ``[(channel, weight / (std sqrt(N)))]`` of ``log``'s channels to fit.

    Checks that the log has at least 10 samples per parameter and finite ``command`` and
    fitted channels (a channel that is absent or all NaN is not fitted, except displacement).
    """
    log.channel("command")
    need = _MIN_SAMPLES_PER_PARAMETER * n_par
    if len(log) < need:
        raise IdentificationError(f"log {log.source!r} is too short: {len(log)} samples for "
                                  f"{n_par} parameters (needs >= {need})")
    unknown = sorted(set(weights) - set(FIT_CHANNELS))
    if unknown:
        raise IdentificationError(f"weights: unknown channels {unknown} (fitted channels: "
                                  f"{', '.join(FIT_CHANNELS)})")
    out = []
    for ch in FIT_CHANNELS:
        w = float(weights.get(ch, 1.0))
        if not (math.isfinite(w) and w >= 0.0):
            raise IdentificationError(f"weights[{ch!r}] must be finite and >= 0, got {w!r}")
        raw = log.channels.get(ch)
        if w == 0.0 or raw is None or (ch != "displacement" and not np.isfinite(raw).any()):
            if ch == "displacement" and w != 0.0:
                log.channel(ch)  # raises naming the log
            continue
        a = log.channel(ch)
        sd = float(np.std(a))
        if sd == 0.0:
            raise IdentificationError(f"log {log.source!r}: column {ch!r} is constant, nothing "
                                      "to fit (give it weight 0)")
        out.append((ch, w / (sd * math.sqrt(len(log)))))
    if not out:
        raise IdentificationError(f"log {log.source!r}: no channel to fit among {FIT_CHANNELS}")
    return out


class SimulationError:
    """Scaled simulation-error residuals of all logs as a function of the scaled parameters.

    ``z = ln(x / x0)`` where the bounds keep the sign of the prior ``x0``, else
    ``z = (x - x0) / scale``; ``z = 0`` is the prior. Residuals are
    ``weight (prediction - measurement) / (std sqrt(N))`` per log and channel, concatenated in
    log order, displacement before pressure (``groups`` holds their slices).

    Parameters
    ----------
    logs : list of Log
        The logs.
    settings : list of LogSettings
        How each log is replayed.
    prior : RigParameters
        The start values (and all fields not calibrated).
    names : list of str
        The calibrated fields, shape ``(n,)``.
    lo, hi : ndarray, shape ``(n,)``
        Bounds in the fields' units.
    weights : dict
        ``{channel: weight}`` (default 1).
    """

    def __init__(self, logs: list[Log], settings: list[LogSettings], prior: RigParameters,
                 names: list[str], lo: Array, hi: Array,
                 weights: Mapping[str, float]) -> None:
        self.logs, self.settings, self.prior, self.names = logs, settings, prior, names
        self.x0 = np.array([float(getattr(prior, n)) for n in names])
        # log scale where the bounds keep the sign of x0, else linear relative to a scale
        self.log_scale = (lo * self.x0 > 0) & (hi * self.x0 > 0)
        self.scale = np.where(self.x0 != 0, np.abs(self.x0), (hi - lo) / 2)
        self.zlo, self.zhi = self.to_z(lo), self.to_z(hi)
        self.channels = [channel_weights(log, weights, len(names)) for log in logs]
        for log, s in zip(logs, settings, strict=True):
            try:
                s.rig(prior)
            except ValueError as exc:
                raise IdentificationError(f"log {log.source!r}: cannot replay it with {s} "
                                          f"({exc})") from None
        self.groups: list[slice] = []
        i = 0
        for log, chans in zip(logs, self.channels, strict=True):
            for _ in chans:
                self.groups.append(slice(i, i + len(log)))
                i += len(log)
        self.m = i
        self.nfev = 0
        self._cache: dict[bytes, list[dict[str, Array]]] = {}

    def to_z(self, x: Array) -> Array:
        """Return the scaled parameters of values ``x``, shape ``(n,)``."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return cast("Array", np.where(self.log_scale, np.log(np.abs(x / self.x0)),
                            (x - self.x0) / self.scale))

    def to_x(self, z: Array) -> Array:
        """Return the values (fields' units) of scaled parameters ``z``, shape ``(n,)``."""
        x = np.where(self.log_scale, self.x0 * np.exp(z), self.x0 + self.scale * z)
        return cast("Array", x)

    def params(self, z: Array) -> RigParameters:
        """Return the prior with the calibrated fields at ``z``."""
        values = dict(zip(self.names, (float(v) for v in self.to_x(z)), strict=True))
        return checked_parameters(self.prior, values, f"candidate {values} (narrow the bounds)")

    def predictions(self, z: Array) -> list[dict[str, Array]]:
        """Return each log's noise-free replay at ``z`` (:func:`simulate_log`), in log order.

        A candidate is replayed once: the last :data:`_CACHE_ENTRIES` are kept (least recently
        used dropped), enough for a Jacobian and the diagnosis at the optimum; ``nfev`` counts
        the replays of all logs. The arrays are shared: do not modify them.
        """
        key = z.tobytes()
        hit = self._cache.pop(key, None)
        if hit is None:
            params = self.params(z)
            self.nfev += 1
            hit = [simulate_log(log, params, s)
                   for log, s in zip(self.logs, self.settings, strict=True)]
            if len(self._cache) >= _CACHE_ENTRIES:
                self._cache.pop(next(iter(self._cache)))
        self._cache[key] = hit
        return hit

    def residual(self, z: Array) -> Array:
        """Return the scaled residuals at ``z``, shape ``(m,)`` (a new array).

        Every log is replayed the first time ``z`` is seen (:meth:`predictions`).
        """
        parts = [w * (pred[ch] - log.channels[ch])
                 for log, pred, chans in zip(self.logs, self.predictions(z), self.channels,
                                             strict=True)
                 for ch, w in chans]
        return np.concatenate(parts)

    def cost(self, z: Array) -> float:
        """Return half the sum of the squared scaled residuals at ``z`` [-]."""
        r = self.residual(z)
        return 0.5 * float(r @ r)

    def jacobian(self, z: Array, cols: Sequence[int]) -> Array:
        """Central differences in ``z`` (one-sided at a bound), columns ``cols``.

        The rig's residual is piecewise smooth (valve seating, dead band, end stops): forward
        differences with a small step pick up those kinks (measured: an exact invariance
        ``cd * area`` showed as a 0.89 column mismatch at step 1e-3, 0.04 with central
        differences at :data:`FD_STEP` = 1e-2), which made standard errors too small.
        """
        r0 = self.residual(z)
        J = np.empty((r0.size, len(cols)))
        h = FD_STEP
        for j, c in enumerate(cols):
            up, dn = z.copy(), z.copy()
            up[c] = min(z[c] + h, self.zhi[c])
            dn[c] = max(z[c] - h, self.zlo[c])
            J[:, j] = (self.residual(up) - self.residual(dn)) / (up[c] - dn[c])
        return J

    def covariance(self, z: Array, J: Array) -> Array:
        """Sandwich covariance of ``z`` with one residual variance per log and channel."""
        r = self.residual(z)
        A = J.T @ J
        B = np.zeros_like(A)
        dof = self.m / max(self.m - J.shape[1], 1)
        for g in self.groups:
            Jg = J[g]
            B += dof * float(np.mean(r[g] ** 2)) * (Jg.T @ Jg)
        Ai: Array = np.linalg.pinv(A)
        return cast("Array", Ai @ B @ Ai)
