"""Online estimation: recursive least squares and displacement estimators.

Recursive least squares (section 5.5) and displacement estimators without a displacement sensor
(chapter 6: flowmeters, method II and modified II; flex sensor, method I).
"""

from __future__ import annotations

from .base import DisplacementEstimator, EstimateInfo, estimate_series
from .flex import FlexCalibration, FlexDisplacementEstimator
from .flow import FlowDisplacementEstimator, length_from_volume, volume_from_length
from .modified_flow import THESIS_COEFFICIENTS, ModifiedFlowEstimator, fit_volume_polynomial
from .net_volume import NetVolume
from .outliers import InnovationGate
from .rls import RLS, RLSInfo

__all__ = [
           "RLS",
           "THESIS_COEFFICIENTS",
           "DisplacementEstimator",
           "EstimateInfo",
           "FlexCalibration",
           "FlexDisplacementEstimator",
           "FlowDisplacementEstimator",
           "InnovationGate",
           "ModifiedFlowEstimator",
           "NetVolume",
           "RLSInfo",
           "estimate_series",
           "fit_volume_polynomial",
           "length_from_volume",
           "volume_from_length",
]
