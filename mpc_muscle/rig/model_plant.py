"""A catalogue model (ARX or hysteresis-ARX) used as a simulation plant."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import finite_float, input_bounds, one_of
from ..dynamics.arx import ARX
from ..dynamics.hybrid import HysteresisARX
from ..exceptions import ModelError
from ..valve_mode import ValveMode
from .measurement import Measurement

KEEP_MODELS = ("hold", "zero-input")


@dataclass(frozen=True)
class ModelPlantState:
    """True values of a model plant: ``displacement`` [mm], ``x`` the model state."""

    t: float
    displacement: float
    x: NDArray[np.float64]


def _command_voltage(command: Any) -> float:
    v = getattr(command, "voltage", command)  # a ValveMode carries its voltage
    return float(v)


class ModelPlant:
    """Discrete model behind the plant interface ``reset(seed)``, ``step(command) -> Measurement``.

    Parameters
    ----------
    model : ARX or HysteresisARX
        Plant model; its input is the command (voltage [V], a ``ValveMode`` or a pressure for the
        chapter-4 models), its output the displacement [mm].
    y0 : float
        Initial displacement [mm] (at rest).
    noise_std : float
        Standard deviation of additive measurement noise [mm] (0: exact).
    u_min, u_max : float
        Saturation of the applied command [input unit].
    seed : int
        Seed of the noise generator.
    allow_unstable : bool
        A model with a pole on or outside the unit circle (e.g. the printed G2, G2r) is refused
        unless this is True.
    keep : {"hold", "zero-input"}
        What the command ``ValveMode.KEEP`` (both valves closed) does: ``"hold"`` holds the
        displacement, ``l(k+1) = l(k)`` (water is incompressible; the hysteretic variable is
        unchanged since dl = 0; older outputs shift and the input history records 0 V);
        ``"zero-input"`` applies the literal u = 0 V. Voltage commands are unaffected.
    """

    def __init__(self, model: ARX | HysteresisARX, *, y0: float | None = None,
                 noise_std: float = 0.0,
                 u_min: float = -10.0, u_max: float = 10.0, seed: int = 0,
                 allow_unstable: bool = False, keep: str = "hold") -> None:
        if not isinstance(model, (ARX, HysteresisARX)):
            raise ValueError(f"model must be an ARX or HysteresisARX, got {type(model).__name__}")
        if not model.is_stable and not allow_unstable:
            arx = model.arx if isinstance(model, HysteresisARX) else model
            raise ModelError(f"model: {getattr(model, 'name', 'model')} is unstable (poles "
                             f"{np.round(arx.poles, 4)}) and refused as a plant; pass "
                             "allow_unstable=True to simulate it anyway")
        self.model = model
        self.Ts = model.Ts
        arx = model.arx if isinstance(model, HysteresisARX) else model
        self.y0 = arx.y_op if y0 is None else finite_float("y0", y0, "mm")
        self.noise_std = finite_float("noise_std", noise_std, "mm", lo=0.0)
        self.u_min, self.u_max = input_bounds(u_min, u_max)
        one_of("keep", keep, KEEP_MODELS)
        self.keep = keep
        self.seed = seed
        self.reset(seed)

    def reset(self, seed: int | None = None) -> Measurement:
        """Back to rest at ``y0``; returns the first measurement."""
        if seed is not None:
            self.seed = seed
        self._rng = np.random.default_rng(self.seed)
        m = self.model
        arx = m.arx if isinstance(m, HysteresisARX) else m
        x = np.concatenate([np.full(arx.na, self.y0 - arx.y_op), np.zeros(arx.n_past_u)])
        if isinstance(m, HysteresisARX):
            x = np.concatenate([x, [0.0]])
        self._x = x
        self._k = 0
        return self._measure()

    @property
    def true_displacement(self) -> float:
        """True (noise-free) output at the latest sample [mm], ``state.displacement``."""
        return self._true_y()

    @property
    def state(self) -> ModelPlantState:
        """True values (no noise)."""
        return ModelPlantState(self._k * self.Ts, self._true_y(), self._x.copy())

    def _true_y(self) -> float:
        return float(self._x[0]) + self.model.y_op

    def _measure(self) -> Measurement:
        y = self._true_y()
        if self.noise_std > 0:
            y += float(self._rng.normal(0.0, self.noise_std))
        return Measurement(t=self._k * self.Ts, displacement=y)

    def measure(self) -> Measurement:
        """Return the current measurement without advancing time (a fresh noise sample)."""
        return self._measure()

    def step(self, command: Any) -> Measurement:
        """Apply ``command`` from k to k+1 and return the measurement at k+1.

        ``command`` is a voltage [V] or a ``ValveMode`` (its ``.voltage``; ``KEEP`` as set by
        ``keep``). Non-finite commands raise ``ValueError``; finite ones are saturated to
        ``[u_min, u_max]``.
        """
        u = _command_voltage(command)
        if not np.isfinite(u):
            raise ValueError(f"command must be finite [V], got {command!r}")
        u = min(max(u, self.u_min), self.u_max)
        x_next = self.model.step_numpy(self._x, u - self.model.u_op)
        if command is ValveMode.KEEP and self.keep == "hold":
            x_next[0] = self._x[0]  # both valves closed: l(k+1) = l(k)
            if isinstance(self.model, HysteresisARX):
                x_next[-1] = self._x[-1]  # dl = 0: w unchanged
        self._x = x_next
        self._k += 1
        return self._measure()
