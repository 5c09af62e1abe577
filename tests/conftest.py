"""Shared fixtures: tolerances in one place and the location of the reference data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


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
