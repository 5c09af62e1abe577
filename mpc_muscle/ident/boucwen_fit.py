"""Bouc-Wen identification with CasADi + IPOPT (the names of the former combined module).

The fits live in :mod:`~.hysteresis_fit` (:func:`fit_hysteresis_arx`, the hysteresis-ARX hybrid
of Eq. 4.25 / 5.56 by single shooting) and :mod:`~.oscillator_fit`
(:func:`fit_boucwen_oscillator`, the Noel-Schoukens oscillator by multiple shooting);
:func:`fit_percent` is :func:`mpc_muscle.ident.metrics.fit_percent`.
"""

from __future__ import annotations

from .hysteresis_fit import HYBRID_PARAM_NAMES as HYBRID_PARAM_NAMES
from .hysteresis_fit import BoucWenFit, fit_hysteresis_arx
from .metrics import fit_percent
from .oscillator_fit import OscillatorFit, fit_boucwen_oscillator

__all__ = [
    "BoucWenFit",
    "OscillatorFit",
    "fit_boucwen_oscillator",
    "fit_hysteresis_arx",
    "fit_percent",
]
