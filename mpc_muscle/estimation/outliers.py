"""Innovation test: one bad sample must not poison an estimator.

A recursive estimator (RLS, a disturbance observer, the MRAC adaptation, the hysteretic state
of a Bouc-Wen predictor) takes every sample at face value. A single in-range spike (a loose
potentiometer wire, an EMI burst: +30-45 mm for one sample) is then written into its state and
takes seconds to wash out, or never does (a sign-flipped input gain). :class:`InnovationGate`
flags a sample whose innovation (measurement minus the estimator's own one-step prediction)
is far outside what recent innovations were:

    outlier  <=>  |e| > max(floor, k * 1.2533 * s),   s = EWMA of |e| over accepted samples

(1.2533 = sqrt(pi / 2) turns a mean absolute deviation into a standard deviation for Gaussian
innovations). A change that persists is not an outlier: after ``persist`` rejections in a row
the next sample is accepted and the scale restarts from it (a load step, a new operating
point). During the first ``warmup`` samples every finite innovation is accepted (and learnt
from): right after a (re)start the estimator's errors are large and real.
"""

from __future__ import annotations

import math

from .._validate import finite_float, positive_int

__all__ = ["InnovationGate"]

#: mean absolute deviation -> standard deviation for Gaussian innovations (the generated C uses it)
MAD_TO_STD = math.sqrt(math.pi / 2.0)


class InnovationGate:
    """Outlier test of a scalar innovation (module docs).

    Parameters
    ----------
    k : float
        Threshold in standard deviations of recent innovations (``> 0``; default 6).
    floor : float
        Smallest threshold [unit of the innovation, e.g. mm] (``> 0``): innovations below it
        are always accepted (sensor noise, model mismatch).
    persist : int
        Rejections in a row after which a change is accepted as real (default 3).
    alpha : float
        Weight of the newest ``|e|`` in the scale estimate, in (0, 1] (default 0.05).
    warmup : int
        Accepted samples before the scale is used (default 20).

    Attributes
    ----------
    rejected : int
        Innovations rejected so far.
    restarted : bool
        The last accepted innovation ended a run of ``persist`` rejections (a real change):
        an estimator that replaced the rejected samples by predictions should re-synchronise
        with the measurements now.
    """

    __slots__ = (
        "_n",
        "_run",
        "_scale",
        "alpha",
        "floor",
        "k",
        "persist",
        "rejected",
        "restarted",
        "warmup",
    )

    def __init__(self, k: float = 6.0, floor: float = 1.0, persist: int = 3,
                 alpha: float = 0.05, warmup: int = 20) -> None:
        self.k = finite_float("k", k, "-", lo=0.0, lo_open=True)
        self.floor = finite_float("floor", floor, "unit of the innovation", lo=0.0,
                                  lo_open=True)
        self.persist = positive_int("persist", persist)
        self.alpha = finite_float("alpha", alpha, "-", lo=0.0, hi=1.0, lo_open=True)
        self.warmup = positive_int("warmup", warmup, minimum=0)
        self.reset()

    def reset(self) -> None:
        """Forget the scale and the counters."""
        self._scale = 0.0
        self._n = 0
        self._run = 0
        self.rejected = 0
        self.restarted = False

    @property
    def threshold(self) -> float:
        """Current threshold on ``|e|`` (infinite during the warm-up)."""
        if self._n < self.warmup:
            return math.inf
        return max(self.floor, self.k * MAD_TO_STD * self._scale)

    def accept(self, e: float) -> bool:
        """Return True when the innovation ``e`` is plausible (and then learn from it)."""
        a = abs(e)
        self.restarted = False
        if not math.isfinite(a):
            self.rejected += 1
            return False
        if self._n >= self.warmup and a > self.threshold:
            self._run += 1
            if self._run <= self.persist:
                self.rejected += 1
                return False
            self._scale, self._n = a, max(self._n, self.warmup)   # a real change: restart
            self.restarted = True
        self._run = 0
        self._scale = a if self._n == 0 else (1.0 - self.alpha) * self._scale + self.alpha * a
        self._n += 1
        return True
