"""Controllers sharing ``step(y, r) -> u`` and ``reset()``."""

from ..metrics import supply_time, switches
from .adaptive import AdaptiveMPC
from .base import Controller, StepInfo, reference_preview
from .mpc import MPC
from .mrac import MRAC
from .one_point import OneCoincidentMPC
from .onoff import PredictiveOnOff, RelayOnOff
from .pi import PI

__all__ = [
           "MPC",
           "MRAC",
           "PI",
           "AdaptiveMPC",
           "Controller",
           "OneCoincidentMPC",
           "PredictiveOnOff",
           "RelayOnOff",
           "StepInfo",
           "reference_preview",
           "supply_time",
           "switches",
]
