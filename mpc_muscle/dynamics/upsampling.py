"""Data-rate inputs on a finer integration grid: band-limited (FFT), cubic spline or hold.

:class:`~.oscillator.BoucWenOscillator` integrates a force record sampled at the data rate with
``upsample`` RK4 steps per sample; :func:`half_step_samples` gives each data interval's force at
the starts, middles and ends of those steps, :func:`upsample_input` the interpolation itself.
"""

from __future__ import annotations

from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_array, one_of, positive_int

__all__ = ["INTERP_METHODS", "half_step_samples", "upsample_input"]

#: Input interpolation methods of :func:`upsample_input`.
INTERP_METHODS: tuple[str, ...] = ("fft", "spline", "zoh")


def upsample_input(u: ArrayLike, factor: int, interp: str = "fft", *,
                   periodic: bool = False) -> NDArray[np.float64]:
    """Interpolate a data-rate input onto a grid ``factor`` times finer.

    Parameters
    ----------
    u : array_like, shape ``(N,)``
        Samples ``u(k Ts)``, ``k = 0 .. N-1``, in any unit (N for the oscillator).
    factor : int
        Upsampling factor ``>= 1``; the fine grid is ``t_j = j Ts / factor``.
    interp : {"fft", "spline", "zoh"}
        ``"fft"``: band-limited (``scipy.signal.resample``); for a non-periodic record the signal
        is first extended by its mirror image so that the implied periodic signal has no jump
        (the sweep ends at -16.9 N, not 0). ``"spline"``: ``scipy.interpolate.CubicSpline``
        (not-a-knot, or periodic). ``"zoh"``: zero-order hold, ``u(t) = u(k Ts)`` on
        ``[k Ts, (k+1) Ts)``.
    periodic : bool
        Treat ``u`` as one period of a periodic signal (``u(N Ts) = u(0)``).

    Returns
    -------
    u_fine : ndarray
        Shape ``(factor * N,)`` when ``periodic`` (one period, ``t`` in ``[0, N Ts)``), else
        ``(factor * (N - 1) + 1,)`` (``t`` in ``[0, (N-1) Ts]``).
    """
    x = finite_array("u", u, "N", min_len=2)
    r = positive_int("factor", factor)
    one_of("interp", interp, INTERP_METHODS)
    N = x.size
    n_out = r * N if periodic else r * (N - 1) + 1
    if interp == "zoh":
        return np.repeat(x, r)[:n_out]
    if interp == "spline":
        from scipy.interpolate import CubicSpline  # loaded where used

        t = np.arange(N + 1) if periodic else np.arange(N)
        vals = np.append(x, x[0]) if periodic else x
        cs = CubicSpline(t, vals, bc_type="periodic" if periodic else "not-a-knot")
        return cast("NDArray[np.float64]", cs(np.arange(n_out) / r))
    import scipy.signal as sig  # loaded where used (~0.5 s)

    if periodic:
        return cast("NDArray[np.float64]", sig.resample(x, r * N))
    # Mirror extension: [x, reversed x] is continuous when wrapped, so no Gibbs ringing.
    ext = np.concatenate([x, x[::-1]])
    return cast("NDArray[np.float64]", sig.resample(ext, 2 * r * N)[:n_out])



def half_step_samples(u: NDArray[np.float64], upsample: int, interp: str, *,
                      periodic: bool = False, periods: int = 1) -> NDArray[np.float64]:
    """Return the input at the starts, middles and ends of the RK4 sub-steps.

    The samples of every data interval, one row per data interval.

    Parameters
    ----------
    u : ndarray, shape ``(N,)``
        Samples ``u(k Ts)`` (checked by the caller), in any unit (N for the oscillator).
    upsample : int
        RK4 steps per data interval ``r`` (checked by the caller); sub-step ``h = Ts / r``.
    interp : {"fft", "spline", "zoh"}
        Interpolation between samples, see :func:`upsample_input`.
    periodic : bool
        ``u`` is one period; the rows then cover ``periods`` repetitions of it.
    periods : int
        Repetitions of the period (``periodic`` only), ``>= 1``.

    Returns
    -------
    U : ndarray, shape ``(n_int, 2 r + 1)``
        Row ``k`` holds ``u(t_k + j h / 2)``, ``j = 0 .. 2 r``; ``n_int = periods N`` when
        ``periodic``, else ``N - 1``. A read-only view for ``"fft"`` and ``"spline"``.
    """
    m = 2 * upsample  # fine samples per data interval: starts and middles of the sub-steps
    if periodic:
        if interp == "zoh":
            return np.repeat(np.tile(u, periods)[:, None], m + 1, axis=1)
        fine = np.tile(upsample_input(u, m, interp, periodic=True), periods)
        fine = np.append(fine, fine[0])
    else:
        if interp == "zoh":
            return np.repeat(u[:-1, None], m + 1, axis=1)
        fine = upsample_input(u, m, interp)
    # Row k holds u(t_k + j h/2), j = 0 .. m; the shared end points are duplicated.
    return np.lib.stride_tricks.sliding_window_view(fine, m + 1)[::m]
