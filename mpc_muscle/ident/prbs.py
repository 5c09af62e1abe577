"""Input design for identification: maximum-length PRBS, steps and staircases (SPEC section 4)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_array, finite_float, positive_int


def prbs(n_samples: int, bit_period: int = 1, levels: tuple[float, float] = (-10.0, 10.0),
         seed: int = 0) -> NDArray[np.float64]:
    """Maximum-length pseudo-random binary sequence (``scipy.signal.max_len_seq``).

    Parameters
    ----------
    n_samples : int
        Length of the returned signal [samples].
    bit_period : int
        Samples each bit is held (the thesis: pick it from the step response, Eq. 4.16).
    levels : (float, float)
        Low and high level [input unit, e.g. V or MPa].
    seed : int
        Selects the (non-zero) initial register state, so different seeds give shifted
        sequences of the same m-sequence.

    Returns
    -------
    u : ndarray, shape ``(n_samples,)``

    Notes
    -----
    The register length is the smallest giving a period ``2^nbits - 1 >= n_samples /
    bit_period`` (at least 3 bits), so the sequence does not repeat within the record.
    """
    n = positive_int("n_samples", n_samples)
    bp = positive_int("bit_period", bit_period)
    try:
        lo, hi = (float(v) for v in levels)
    except (TypeError, ValueError):
        raise ValueError(f"levels must be two numbers (low, high), got {levels!r}") from None
    lo = finite_float("levels[0]", lo)
    hi = finite_float("levels[1]", hi)
    if not lo < hi:
        raise ValueError(f"levels must satisfy low < high, got {levels!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    n_bits_needed = math.ceil(n / bp)
    nbits = max(3, math.ceil(math.log2(n_bits_needed + 1)))
    rng = np.random.default_rng(int(seed))
    state = rng.integers(0, 2, nbits)
    if not state.any():
        state[0] = 1
    import scipy.signal as sig  # loaded where used (~0.5 s)

    seq, _ = sig.max_len_seq(nbits, state=state, length=n_bits_needed)
    u = np.where(np.repeat(seq, bp)[:n] > 0, hi, lo).astype(float)
    return u


def step_input(n_samples: int, k_step: int, level: float, base: float = 0.0
               ) -> NDArray[np.float64]:
    """Step from ``base`` to ``level`` at sample ``k_step`` (pre-identification step test)."""
    n = positive_int("n_samples", n_samples)
    k = positive_int("k_step", k_step, minimum=0, maximum=n)
    u = np.full(n, finite_float("base", base))
    u[k:] = finite_float("level", level)
    return u


def staircase(levels: ArrayLike, hold: int) -> NDArray[np.float64]:
    """Piecewise-constant signal: each of ``levels`` held for ``hold`` samples (Fig. 4.8)."""
    lv = finite_array("levels", levels, min_len=1)
    return np.repeat(lv, positive_int("hold", hold))
