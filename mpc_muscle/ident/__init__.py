"""System identification: input design, ARX least squares, order selection, data import."""

from .arx_fit import ARXFit, OrderSelection, compare, fit_arx, predict, regressors, select_order
from .data import IdentData, load_csv
from .metrics import fit_percent
from .prbs import prbs, staircase, step_input

__all__ = ["ARXFit", "IdentData", "OrderSelection", "compare", "fit_arx", "fit_percent",
           "load_csv", "predict", "prbs", "regressors", "select_order", "staircase",
           "step_input"]
