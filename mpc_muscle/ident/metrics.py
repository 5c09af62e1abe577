"""Fit measures of identified models (MATLAB ``compare`` definition).

:func:`fit_percent`, ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` [%], is defined once in
:mod:`mpc_muscle.metrics` and re-exported here for the identification layer.
"""

from __future__ import annotations

from ..metrics import fit_percent

__all__ = ["fit_percent"]
