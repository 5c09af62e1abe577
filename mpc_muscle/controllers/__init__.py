"""Controllers sharing ``step(y, r) -> u`` and ``reset()``."""

from .base import Controller, StepInfo, reference_preview

__all__ = ["Controller", "StepInfo", "reference_preview"]
