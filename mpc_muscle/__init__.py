"""mpc_muscle: modelling, identification and (adaptive) predictive control of McKibben muscles.

The muscles are tap-water driven.

Units everywhere: time [s], displacement l [mm] (contraction, positive = shorter), length [mm],
valve command u [V] in [-10, 10], pressure [MPa], volume [mL], flow [L/min], force [N], load [kg].
"""

from importlib.metadata import PackageNotFoundError, version

from . import (
    campaign,
    catalog,
    configs,
    estimation,
    experiments,
    ident,
    muscle,
    realtime,
    references,
    sweep,
)
from .controllers import (
    MPC,
    MRAC,
    PI,
    AdaptiveMPC,
    Controller,
    OneCoincidentMPC,
    PredictiveOnOff,
    RelayOnOff,
    StepInfo,
)
from .dynamics import ARX, BoucWen, BoucWenOscillator, DiscreteModel, HysteresisARX
from .estimation import (
    RLS,
    FlexDisplacementEstimator,
    FlowDisplacementEstimator,
    InnovationGate,
    ModifiedFlowEstimator,
    RLSInfo,
)
from .exceptions import (
    CatalogError,
    HysteresisClassWarning,
    IdentificationError,
    ModelError,
    MpcMuscleError,
    SolverError,
    UnstableModelWarning,
)
from .ident import fit_arx, prbs
from .realtime import IODevice, RealtimeLoop, RealtimeRun, RigIO, RigServer, run_realtime
from .recording import record, rerun
from .rig import Measurement, ModelPlant, RigParameters, VirtualRig
from .sim import Run, simulate
from .valve_mode import ValveMode

try:
    __version__ = version("mpc-muscle")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = [
    "ARX",
    "MPC",
    "MRAC",
    "PI",
    "RLS",
    "AdaptiveMPC",
    "BoucWen",
    "BoucWenOscillator",
    "CatalogError",
    "Controller",
    "DiscreteModel",
    "FlexDisplacementEstimator",
    "FlowDisplacementEstimator",
    "HysteresisARX",
    "HysteresisClassWarning",
    "IODevice",
    "IdentificationError",
    "InnovationGate",
    "Measurement",
    "ModelError",
    "ModelPlant",
    "ModifiedFlowEstimator",
    "MpcMuscleError",
    "OneCoincidentMPC",
    "PredictiveOnOff",
    "RLSInfo",
    "RealtimeLoop",
    "RealtimeRun",
    "RelayOnOff",
    "RigIO",
    "RigParameters",
    "RigServer",
    "Run",
    "SolverError",
    "StepInfo",
    "UnstableModelWarning",
    "ValveMode",
    "VirtualRig",
    "campaign",
    "catalog",
    "codegen",
    "configs",
    "estimation",
    "experiments",
    "fit_arx",
    "ident",
    "muscle",
    "plotting",
    "prbs",
    "realtime",
    "record",
    "references",
    "rerun",
    "run_realtime",
    "simulate",
    "sweep",
    "thesis",
]


def __getattr__(name: str) -> object:
    """Import ``mm.plotting``, ``mm.codegen`` and ``mm.thesis`` on first use.

    So ``import mpc_muscle`` loads neither matplotlib, the code generator nor the scorecard.
    """
    if name in ("plotting", "codegen", "thesis"):
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
