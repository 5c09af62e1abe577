"""Fit measures of identified models (MATLAB ``compare`` definition)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def fit_percent(y: ArrayLike, yhat: ArrayLike) -> float:
    """``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` [%] (NRMSE fit, MATLAB ``compare``).

    100 % is a perfect fit, 0 % is no better than the mean, and it can be negative.
    """
    a = np.asarray(y, dtype=float)
    b = np.asarray(yhat, dtype=float)
    if a.shape != b.shape or a.ndim != 1 or a.size < 2:
        raise ValueError(f"y and yhat must be 1-D arrays of the same length >= 2, got "
                         f"{a.shape} and {b.shape}")
    den = float(np.linalg.norm(a - a.mean()))
    if den == 0.0:
        raise ValueError("y is constant: fit % is undefined")
    return 100.0 * (1.0 - float(np.linalg.norm(a - b)) / den)
