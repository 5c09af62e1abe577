"""Online estimation: recursive least squares (section 5.5) and displacement estimators
without a displacement sensor (chapter 6: flowmeters, method II and modified II; flex sensor,
method I)."""

from __future__ import annotations

from .flex import FlexCalibration, FlexDisplacementEstimator
from .flow import (
    THESIS_COEFFICIENTS,
    ClosedLoopRun,
    DisplacementEstimator,
    EstimateInfo,
    FlowDisplacementEstimator,
    ModifiedFlowEstimator,
    NetVolume,
    estimate_series,
    fit_volume_polynomial,
    length_from_volume,
    run_closed_loop,
    volume_from_length,
)
from .outliers import InnovationGate
from .rls import RLS, RLSInfo

__all__ = ["RLS", "THESIS_COEFFICIENTS", "ClosedLoopRun", "DisplacementEstimator",
           "EstimateInfo", "FlexCalibration", "FlexDisplacementEstimator", "InnovationGate",
           "FlowDisplacementEstimator", "ModifiedFlowEstimator", "NetVolume", "RLSInfo",
           "estimate_series", "fit_volume_polynomial", "length_from_volume", "run_closed_loop",
           "volume_from_length"]
