"""mpc_muscle: modelling, identification and (adaptive) predictive control of McKibben muscles.

The muscles are tap-water driven.

Units everywhere: time [s], displacement l [mm] (contraction, positive = shorter), length [mm],
valve command u [V] in [-10, 10], pressure [MPa], volume [mL], flow [L/min], force [N], load [kg].
"""

from __future__ import annotations

import importlib
import importlib.util

#: typing.TYPE_CHECKING without importing typing (mypy reads the name as true)
TYPE_CHECKING = False
if TYPE_CHECKING:  # the names below load on first use (__getattr__, PEP 562)
    from typing import Any

    from . import (
        campaign,
        catalog,
        codegen,
        configs,
        estimation,
        experiments,
        ident,
        muscle,
        plotting,
        realtime,
        references,
        sweep,
        thesis,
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

    __version__: str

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


#: where each public name lives (module relative to the package); a sub-package or module
#: of the package not listed (``mm.rig``, ``mm.sim`` ...) is imported by its own name
_WHERE = {
    **dict.fromkeys(("MPC", "MRAC", "PI", "AdaptiveMPC", "Controller", "OneCoincidentMPC",
                     "PredictiveOnOff", "RelayOnOff", "StepInfo"), "controllers"),
    **dict.fromkeys(("ARX", "BoucWen", "BoucWenOscillator", "DiscreteModel", "HysteresisARX"),
                    "dynamics"),
    **dict.fromkeys(("RLS", "FlexDisplacementEstimator", "FlowDisplacementEstimator",
                     "InnovationGate", "ModifiedFlowEstimator", "RLSInfo"), "estimation"),
    **dict.fromkeys(("CatalogError", "HysteresisClassWarning", "IdentificationError",
                     "ModelError", "MpcMuscleError", "SolverError", "UnstableModelWarning"),
                    "exceptions"),
    **dict.fromkeys(("fit_arx", "prbs"), "ident"),
    **dict.fromkeys(("IODevice", "RealtimeLoop", "RealtimeRun", "RigIO", "RigServer",
                     "run_realtime"), "realtime"),
    **dict.fromkeys(("record", "rerun"), "recording"),
    **dict.fromkeys(("Measurement", "ModelPlant", "RigParameters", "VirtualRig"), "rig"),
    **dict.fromkeys(("Run", "simulate"), "sim"),
    "ValveMode": "valve_mode",
}


def __getattr__(name: str) -> Any:
    """Import a public name, a sub-package or a module of the package on first use.

    So ``import mpc_muscle`` loads none of them (no numpy, CasADi, SciPy, matplotlib ...);
    ``mm.MPC`` imports :mod:`~mpc_muscle.controllers`, ``mm.plotting`` the plotting module,
    ``mm.__version__`` reads the installed distribution's version.
    """
    if name in _WHERE:
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value        # the next access is a plain attribute
        return value
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            v = version("mpc-muscle")
        except PackageNotFoundError:  # pragma: no cover - running from a source tree
            v = "0.0.0+unknown"
        globals()["__version__"] = v
        return v
    if not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__, "__version__"} - {"TYPE_CHECKING"})
