"""System identification: input design, ARX least squares, order selection, data import."""

from .arx_fit import ARXFit, OrderSelection, compare, fit_arx, predict, regressors, select_order
from .boucwen_fit import (
    BoucWenFit,
    OscillatorFit,
    fit_boucwen_oscillator,
    fit_hysteresis_arx,
)
from .data import IdentData, load_csv
from .metrics import fit_percent
from .prbs import prbs, staircase, step_input

__all__ = ["ARXFit", "BoucWenFit", "OscillatorFit", "fit_boucwen_oscillator",
           "fit_hysteresis_arx", "IdentData", "OrderSelection", "compare", "fit_arx", "fit_percent",
           "load_csv", "predict", "prbs", "regressors", "select_order", "staircase",
           "step_input"]
