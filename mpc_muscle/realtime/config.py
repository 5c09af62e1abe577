"""The real-time loop's settings: :class:`LoopConfig` and its :class:`FaultPolicy`, validated once.

Both are frozen dataclasses whose ``__post_init__`` checks every field (a ``ValueError`` naming
the parameter, its unit and range). :meth:`LoopConfig.resolve` fills the defaults a loop takes
from its device and controller (``Ts``, ``y_range``, ``preview``, the command bounds) and is what
:class:`~.loop.RealtimeLoop` calls with its keywords. :class:`LoopController` is what the loop
needs of a controller (every :class:`~mpc_muscle.controllers.base.Controller` is one, and so is a
wrapper with the same two methods).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from .._validate import finite_float, one_of, positive_float, positive_int
from ..controllers.base import preview_length
from .devices import DEFAULT_Y_RANGE
from .monitors import MeasurementCheck, SaturationMonitor, default_stuck_samples

__all__ = ["ON_FAULT", "SATURATION_MARGIN", "SATURATION_TIMEOUT", "FaultPolicy", "LoopConfig",
           "LoopController"]

ON_FAULT = ("hold-last", "retry", "stop")
#: default saturation monitor: timeout [s] and error growth [mm]
SATURATION_TIMEOUT = 3.0
SATURATION_MARGIN = 10.0


@runtime_checkable
class LoopController(Protocol):
    """What the loop drives: ``step(y, r) -> u`` and ``reset()`` (SPEC section 11).

    Optional attributes the loop reads when present: ``Ts`` [s], ``u_min`` / ``u_max`` [V],
    ``info`` (``status``, ``fallback``), ``Hp`` / ``horizon`` / ``preview``, ``model``.
    """

    def step(self, y: float, r: Any) -> Any:
        """Return the command [V] or ``ValveMode`` applied from k to k+1."""
        ...

    def reset(self) -> None:
        """Forget all history."""
        ...


@dataclass(frozen=True)
class FaultPolicy:
    """What the loop does on a fault; every policy commands the safe state in the fault's period.

    Attributes
    ----------
    on_fault : {"hold-last", "retry", "stop"}
        ``"hold-last"``: safe state while the fault lasts and during recovery (the controller is
        not called); ``"retry"``: re-read / reset and call the controller once more within the
        period; ``"stop"``: end the run.
    recover_after : int
        Consecutive good measurements that clear a fault (``>= 1``).
    reset_on_recover : bool
        Reset the controller when it resumes after a fault.
    """

    on_fault: str = "hold-last"
    recover_after: int = 3
    reset_on_recover: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "on_fault", one_of("on_fault", self.on_fault, ON_FAULT))
        object.__setattr__(self, "recover_after",
                           positive_int("recover_after", self.recover_after))
        object.__setattr__(self, "reset_on_recover", bool(self.reset_on_recover))

    @property
    def retries(self) -> bool:
        """True under ``"retry"``: a failed read or step is tried once more in its period."""
        return self.on_fault == "retry"

    @property
    def stops(self) -> bool:
        """True under ``"stop"``: the first fault ends the run."""
        return self.on_fault == "stop"


def _same_period(Ts: float, controller: Any) -> None:
    cts = getattr(controller, "Ts", None)
    if cts is not None and not math.isclose(float(cts), Ts, rel_tol=1e-9):
        raise ValueError(f"Ts: the loop runs at {Ts:g} s but controller.Ts = {float(cts):g} s")


def _y_range(yr: Any) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in yr)
    except (TypeError, ValueError):
        raise ValueError(f"y_range must be (low, high) [mm], got {yr!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"y_range must be finite with low < high [mm], got {yr!r}")
    return lo, hi


@dataclass(frozen=True)
class LoopConfig:
    """Settings of one :class:`~.loop.RealtimeLoop` (SPEC section 10), validated on construction.

    Attributes
    ----------
    Ts : float
        Period [s], > 0.
    policy : FaultPolicy
        Fault policy and recovery.
    budget : float
        Write deadline as a fraction of the period, in (0, 1].
    y_range : (float, float)
        Plausible displacement [mm], finite, low < high.
    max_rate : float or None
        Largest plausible speed [mm/s] (> 0; the rig peaks near 160 mm/s); a faster change is a
        ``"jump"`` fault. None disables it.
    stuck_samples : int, "auto" or None
        Bit-identical readings while the valves are driven that make a ``"stuck"`` sensor
        (``>= 2``; ``"auto"``: 0.5 s worth, at least 8, replaced by that number on construction;
        None disables the test). See :class:`~.monitors.MeasurementCheck`.
    stuck_command : float
        Command magnitude that counts as driving the valves [V], >= 0.
    stuck_motion : float
        Motion the controller's model must predict for a stuck verdict [mm], >= 0.
    saturation_timeout : float or None
        Saturated time after which a growing error is a ``"saturated"`` fault [s] (> 0; None
        disables it).
    saturation_margin : float
        Growth of ``|r - y|`` over that time that makes the fault [mm], >= 0.
    preview : int
        Reference preview length H [samples], >= 1.
    u_min, u_max : float
        Command bounds [V], finite, u_min < u_max (the controller's).
    fsync : bool
        Also ``os.fsync`` every log line.
    watchdog : bool
        Arm the clock's watchdog for each period.
    """

    Ts: float
    policy: FaultPolicy = field(default_factory=FaultPolicy)
    budget: float = 1.0
    y_range: tuple[float, float] = DEFAULT_Y_RANGE
    max_rate: float | None = 500.0
    stuck_samples: int | str | None = "auto"
    stuck_command: float = 1.0
    stuck_motion: float = 1.0
    saturation_timeout: float | None = SATURATION_TIMEOUT
    saturation_margin: float = SATURATION_MARGIN
    preview: int = 1
    u_min: float = -10.0
    u_max: float = 10.0
    fsync: bool = False
    watchdog: bool = True

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        Ts = positive_float("Ts", self.Ts, "s")
        put("Ts", Ts)
        if not isinstance(self.policy, FaultPolicy):
            raise ValueError(f"policy must be a FaultPolicy, got {self.policy!r}")
        put("budget", finite_float("budget", self.budget, "-", lo=0.0, hi=1.0, lo_open=True))
        put("y_range", _y_range(self.y_range))
        put("max_rate", None if self.max_rate is None else
            positive_float("max_rate", self.max_rate, "mm/s"))
        n = self.stuck_samples
        put("stuck_samples", default_stuck_samples(Ts) if n == "auto" else
            None if n is None else positive_int("stuck_samples", n, minimum=2))
        put("stuck_command", finite_float("stuck_command", self.stuck_command, "V", lo=0.0))
        put("stuck_motion", finite_float("stuck_motion", self.stuck_motion, "mm", lo=0.0))
        put("saturation_timeout", None if self.saturation_timeout is None else
            positive_float("saturation_timeout", self.saturation_timeout, "s"))
        put("saturation_margin",
            finite_float("saturation_margin", self.saturation_margin, "mm", lo=0.0))
        put("preview", positive_int("preview", self.preview))
        lo = finite_float("u_min", self.u_min, "V")
        hi = finite_float("u_max", self.u_max, "V")
        if not lo < hi:
            raise ValueError(f"u_min must be < u_max [V], got u_min = {lo:g}, u_max = {hi:g}")
        put("u_min", lo)
        put("u_max", hi)
        put("fsync", bool(self.fsync))
        put("watchdog", bool(self.watchdog))

    @classmethod
    def resolve(cls, io: Any, controller: Any, *, Ts: float | None = None,
                on_fault: str = "hold-last", recover_after: int = 3,
                reset_on_recover: bool = True, y_range: tuple[float, float] | None = None,
                preview: int | None = None, **settings: Any) -> LoopConfig:
        """Return the configuration of a loop driving ``io`` with ``controller`` (defaults filled).

        ``Ts`` defaults to ``io.Ts``, else ``controller.Ts`` (which, when present, must equal
        it); ``y_range`` to ``io.y_range`` (else :data:`~.devices.DEFAULT_Y_RANGE`);
        ``preview`` to the controller's ``Hp`` / ``horizon`` (else 1); the command bounds are
        the controller's ``u_min`` / ``u_max`` (else +-10 V). ``on_fault``, ``recover_after``
        and ``reset_on_recover`` make the :class:`FaultPolicy`; the other keywords are fields
        of :class:`LoopConfig`.
        """
        for source in (io, controller):    # default Ts: io.Ts, else controller.Ts
            Ts = getattr(source, "Ts", None) if Ts is None else Ts
        Ts = positive_float("Ts", Ts, "s")
        _same_period(Ts, controller)
        policy = FaultPolicy(on_fault, recover_after, reset_on_recover)
        return cls(Ts, policy,
                   y_range=y_range if y_range is not None else
                   getattr(io, "y_range", DEFAULT_Y_RANGE),
                   preview=int(preview or preview_length(controller)),
                   u_min=float(getattr(controller, "u_min", -10.0)),
                   u_max=float(getattr(controller, "u_max", 10.0)), **settings)

    def check_controller(self, controller: Any) -> None:
        """Raise ``ValueError`` unless ``controller.Ts`` (if it has one) equals :attr:`Ts`."""
        _same_period(self.Ts, controller)

    @property
    def stuck_periods(self) -> int | None:
        """The resolved ``stuck_samples`` (``"auto"`` replaced by its number of periods)."""
        n = self.stuck_samples
        return n if isinstance(n, int) else None

    def record(self) -> dict[str, Any]:
        """Return the settings a run's record and its log's ``"start"`` line keep (JSON types)."""
        p = self.policy
        return {"on_fault": p.on_fault, "recover_after": p.recover_after,
                "reset_on_recover": p.reset_on_recover, "budget": self.budget,
                "y_range": list(self.y_range), "max_rate": self.max_rate,
                "stuck_samples": self.stuck_samples,
                "saturation_timeout": self.saturation_timeout, "preview": self.preview}

    def measurement_check(self, end_stops: tuple[float, float] | None,
                          motion_model: Any) -> MeasurementCheck:
        """Return a fresh :class:`~.monitors.MeasurementCheck` with these settings."""
        return MeasurementCheck(self.Ts, self.y_range, self.max_rate, self.stuck_periods,
                                self.stuck_command, self.stuck_motion, end_stops, motion_model)

    def saturation_monitor(self) -> SaturationMonitor | None:
        """Return a fresh :class:`~.monitors.SaturationMonitor` (None when it is disabled)."""
        if self.saturation_timeout is None:
            return None
        return SaturationMonitor(self.Ts, self.saturation_timeout, self.saturation_margin,
                                 self.u_min, self.u_max)
