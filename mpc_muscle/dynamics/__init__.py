"""Discrete dynamics: ARX, Bouc-Wen, the hysteresis-ARX hybrid, the Bouc-Wen oscillator."""

from .arx import ARX
from .boucwen import BoucWen, bibo_class
from .discrete import DiscreteModel
from .hybrid import HysteresisARX
from .oscillator import BoucWenOscillator
from .oscillator_parameters import OscillatorParameters

__all__ = ["ARX", "BoucWen", "BoucWenOscillator", "DiscreteModel", "HysteresisARX",
           "OscillatorParameters", "bibo_class"]
