"""Simulated plants: catalogue models as plants, the virtual rig, sensors."""

from .measurement import Measurement
from .model_plant import ModelPlant

__all__ = ["Measurement", "ModelPlant"]
