"""Simulated plants: catalogue models as plants, the virtual rig, sensors, calibration."""

from .calibration import Calibration, calibrate, default_parameters
from .load import LoadMode, load_mode
from .measurement import Measurement
from .model_plant import ModelPlant
from .parameters import RigParameters
from .plant import RigState, VirtualRig
from .simulation_error import LogSettings, simulate_log

__all__ = ["Calibration", "LogSettings", "Measurement", "ModelPlant", "RigParameters",
           "RigState", "VirtualRig", "calibrate", "default_parameters",
           "simulate_log"]
__all__ += ["LoadMode", "load_mode"]
