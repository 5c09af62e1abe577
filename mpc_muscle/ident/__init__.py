"""System identification.

Input design, ARX least squares, order selection, data import (rig logs as :class:`Log`: run
CSVs, plain CSV, MATLAB / dSPACE MAT files), and the Bouc-Wen output-error fits
(hysteresis-ARX hybrid, benchmark oscillator).
"""

from .arx_fit import ARXFit, OrderSelection, compare, fit_arx, predict, regressors, select_order
from .data import IdentData, load_csv
from .hysteresis_fit import BoucWenFit, fit_hysteresis_arx
from .logs import Log, read_log
from .mat import load_mat
from .metrics import fit_percent
from .oscillator_fit import OscillatorFit, fit_boucwen_oscillator
from .prbs import prbs, staircase, step_input

__all__ = [
           "ARXFit",
           "BoucWenFit",
           "IdentData",
           "Log",
           "OrderSelection",
           "OscillatorFit",
           "compare",
           "fit_arx",
           "fit_boucwen_oscillator",
           "fit_hysteresis_arx",
           "fit_percent",
           "load_csv",
           "load_mat",
           "prbs",
           "predict",
           "read_log",
           "regressors",
           "select_order",
           "staircase",
           "step_input",
]
