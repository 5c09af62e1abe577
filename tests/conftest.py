"""Shared fixtures: tolerances in one place and the location of the reference data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: high-accuracy references (``.npz``) and the note of how each was made (README.md there)
REFERENCE_DIR = Path(__file__).resolve().parent / "reference"

# -- Tolerances, one place (osqp-python's conftest) ----------------------------------------------
# Each says what it compares and why it is that size; tests import them by name.

# exact arithmetic identities
#: algebraically exact identities evaluated in floating point (window RLS = batch least squares
#: on the window, lean rebuild = full condensing), relative (SPEC section 5)
EXACT_RTOL = 1e-9
#: CasADi vs numpy path of the same RK4 step (same operations, different order), relative
RTOL_CASADI_NUMPY = 1e-12

# QP solvers and MPC moves [V]
#: exact QP methods (active-set, explicit, DAQP) vs quadprog (Goldfarb-Idnani, exact to
#: rounding) on the MPC's QPs
TOL_EXACT = 1e-9
#: the OSQP backend alone at its default tight tolerances (eps 1e-8) vs quadprog
TOL_OSQP = 1e-6
#: condensed MPC (any backend) vs the sparse (states as variables) reference formulation
TOL_SPARSE = 1e-6
#: certified answers (OSQP under the duality-gap bound CERTIFY_TOL = 1e-6 V, else DAQP) vs
#: quadprog, which itself differs from DAQP by up to 2e-7 V on degenerate vertices
TOL_CERTIFIED = 1e-5

# On/Off search
#: optimal costs of two exact searches (enumeration, branch and bound), relative
RTOL_ONOFF_METHODS = 1e-12
#: reported optimal cost vs the cost recomputed by brute force, relative (the issue's figure)
RTOL_ONOFF_COST = 1e-9


def shared_data_dir() -> Path | None:
    """``../shared/data`` beside the checkout (or ``$MPC_MUSCLE_DATA``), if present."""
    env = os.environ.get("MPC_MUSCLE_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(REPO.parent / "shared" / "data")
    for c in candidates:
        if c.is_dir():
            return c
    return None


@pytest.fixture(scope="session")
def boucwen_benchmark_dir() -> Path:
    """Folder of the Noel-Schoukens Bouc-Wen benchmark CSV files."""
    d = shared_data_dir()
    if d is None or not (d / "boucwen-benchmark").is_dir():
        pytest.skip("reference data ../shared/data/boucwen-benchmark not found "
                    "(set MPC_MUSCLE_DATA)")
    return d / "boucwen-benchmark"
