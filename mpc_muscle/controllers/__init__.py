"""Controllers sharing ``step(y, r) -> u`` and ``reset()``."""

from .adaptive import AdaptiveMPC
from .base import Controller, StepInfo, reference_preview
from .mpc import MPC
from .mrac import MRAC
from .one_point import OneCoincidentMPC
from .pi import PI

__all__ = ["AdaptiveMPC", "MPC", "MRAC", "PI", "Controller", "OneCoincidentMPC", "StepInfo",
           "reference_preview"]
