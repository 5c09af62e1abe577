"""Simulated plants: catalogue models as plants, the virtual rig, sensors."""

from .load import LoadMode, load_mode
from .measurement import Measurement
from .model_plant import ModelPlant
from .parameters import RigParameters
from .plant import RigState, VirtualRig

__all__ = ["LoadMode", "Measurement", "ModelPlant", "RigParameters", "RigState", "VirtualRig",
           "load_mode"]
