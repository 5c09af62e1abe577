"""Confidence intervals and residual checks of a rig calibration.

Intervals: a profile likelihood whose threshold is scaled by the residuals' autocorrelation.

* The simulation error of a rig is nonlinear in its parameters (the dead band and valve seating
  put kinks in it, log-scaled areas make it asymmetric), so a standard error read off the
  Jacobian is a local slope. The interval of parameter ``j`` is instead where the cost itself
  stays below a threshold along the profile: ``z_j`` moved from the optimum with the others
  following the linear profile trace (``cov[:, j] / cov[j, j]`` of ``(J^T J)^-1``), then
  re-fitted by one Gauss-Newton step of the fixed Jacobian (the lower of the two costs counts).
  An optimum the solver left early shows as a cost below the optimum's: the interval then
  reaches over the better values instead of sitting around the point the solver stopped at.
* Residuals of a rig that the model does not quite describe are not white: the same model
  error lasts for seconds; and logs can share their errors sample by sample (the same
  sensor-noise sequence, as records of the virtual rig with one seed have). The threshold is
  ``0.5 * chi2_1(level) * V_jj / (J^T J)^-1_jj``, with ``V`` the sandwich covariance whose
  middle term sums the score ``J_t^T r_t`` of all logs at each sample index over lags with
  Bartlett weights (the variance a moving-block bootstrap of the residuals converges to,
  Kuensch 1989, computed in closed form: no resampling noise and no replays), the block length
  by Andrews' (1991) AR(1) rule from the residuals' lag-1 autocorrelation. For white residuals
  ``V`` is the former standard error's covariance; in the quadratic approximation the interval
  is ``z_j +- z_(level) sqrt(V_jj)``.

A block bootstrap that refits every resample would be as honest about autocorrelation, but not
about the kinks without many more replays (one refit costs ~50-600 replays); the profile needs
~10 replays per interval end.

Logs whose residuals correlate at equal samples (:func:`shared_noise`) are a warning: they tell
less than independent logs (measured on two records of the default rig with one seed: the
estimates spread 1.2-1.4x what a per-log sum reported, 80-90 % coverage of 95 % intervals).

Residual checks (:class:`ResidualCheck`), per log and channel: the RMS residual against the
sensors' noise floor (``sqrt(noise^2 + resolution^2 / 12)`` of the prior's sensor fields) and a
Ljung-Box test of whiteness (the rig's sensor noise is white; its model error is not). A check
that fails is a :class:`~mpc_muscle.exceptions.CalibrationWarning`: the model does not describe
the log (a parameter that changed is not calibrated, a local optimum) or the noise figures are
wrong, and the intervals then describe the best fit of this model, not the true values.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .simulation_error import SimulationError

__all__ = ["INFLATION", "LJUNG_BOX_P", "NOISE_FIELDS", "NOISE_RATIO", "SHARED_CORRELATION",
           "ResidualCheck", "bandwidth", "long_run_covariance", "polish", "profile_intervals",
           "residual_checks", "shared_noise"]

Array = NDArray[np.float64]

#: A Ljung-Box p-value below this is autocorrelation beyond white sensor noise ...
LJUNG_BOX_P = 1e-3
#: ... when it also inflates the residuals' long-run variance by more than this factor.
INFLATION = 1.5
#: An RMS residual above ``NOISE_RATIO`` x the noise floor (or below 1 / NOISE_RATIO) is a
#: fit far from it.
NOISE_RATIO = 1.5
#: Sensor fields (noise, resolution) of each fitted channel [mm] / [MPa].
NOISE_FIELDS = {"displacement": ("pot_noise", "pot_resolution"),
                 "pressure": ("pressure_noise", "pressure_resolution")}
#: Residuals of two logs correlated beyond this at equal samples (and beyond 5 / sqrt(N), five
#: standard deviations of independent ones) share their noise.
SHARED_CORRELATION = 0.5
_REFINE = 4  # interpolation steps of each interval end


def _lag1(r: Array) -> float:
    r = r - r.mean()
    d = float(r @ r)
    return float(r[1:] @ r[:-1]) / d if d > 0 else 0.0


def bandwidth(rho: float, n: int) -> int:
    """Return the Bartlett lag window (block length) for lag-1 autocorrelation ``rho``.

    Andrews (1991), AR(1) plug-in: ``1.1447 (alpha n)^(1/3)``, ``alpha = 4 rho^2 /
    ((1 - rho)^2 (1 + rho)^2)``, ``|rho|`` capped at 0.98, at most ``n - 1`` for ``n``
    samples.
    """
    rho = min(abs(rho), 0.98)
    alpha = 4 * rho ** 2 / ((1 - rho) ** 2 * (1 + rho) ** 2)
    return int(min(n - 1, math.ceil(1.1447 * (alpha * n) ** (1 / 3))))


def long_run_covariance(prob: SimulationError, z: Array, J: Array) -> Array:
    """Sandwich covariance of the active ``z`` with autocorrelated residuals, ``(n, n)``.

    The score ``s_t = sum_logs sum_channels J_t^T r_t`` is summed over the logs at the same
    sample index ``t`` (each log from its first sample; shorter ones end early), then over lags
    ``l <= L`` with Bartlett weights ``1 - l / (L + 1)`` (:func:`bandwidth` from the most
    correlated channel), times ``m / (m - n)``; each variance at least the white-noise one
    (:meth:`SimulationError.covariance`, with the residual covariance of logs that share their
    noise: two copies of a log give one log's figure).

    Why summed across the logs: logs whose errors are dependent sample by sample (the same
    sensor-noise sequence in each, as a rig recorded with one seed gives, or one model error
    under the same input) carry less information than independent logs, and a per-log sum
    counts their cross-covariance as zero. Measured on two records of the default rig (0 and
    3.5 kg, one seed): estimates spread 1.2-1.4x the per-log standard errors over 200 noise
    seeds (95 % coverage 80-90 %); summed at equal samples 0.9-1.1x. For independent logs
    the cross terms have mean zero and the figure is the per-log one (measured: the same
    coverage, 94.5 % vs 94.4 %); for one log it is the per-log figure exactly.
    """
    r = prob.residual(z)
    A = J.T @ J
    dof = prob.m / max(prob.m - J.shape[1], 1)
    s = np.zeros((max(len(log) for log in prob.logs), J.shape[1]))
    rho = 0.0
    g = 0
    for log, chans in zip(prob.logs, prob.channels, strict=True):
        for _ in chans:
            sl = prob.groups[g]
            s[:len(log)] += J[sl] * r[sl, None]
            rho = max(rho, abs(_lag1(r[sl])))
            g += 1
    B = s.T @ s
    L = bandwidth(rho, len(s))
    for lag in range(1, L + 1):
        G = s[lag:].T @ s[:-lag]
        B += (1 - lag / (L + 1)) * (G + G.T)
    Ai = np.linalg.pinv(A)
    V = np.asarray(dof * (Ai @ B @ Ai))
    # never below the white-noise variance: the sensor noise alone leaves that much; a smaller
    # long-run figure (scores of alternating sign) is the estimate's own sampling noise
    W = np.asarray(dof * (Ai @ _white_middle(prob, r, J) @ Ai))
    np.fill_diagonal(V, np.maximum(np.diag(V), np.diag(W)))
    return V


def _white_middle(prob: SimulationError, r: Array, J: Array) -> Array:
    """Middle term of the white-noise sandwich, noise shared across logs counted.

    ``sum_(a, b) c_ab J_a^T J_b`` over the logs' groups of one channel, ``c_ab`` the mean
    residual product over their common first samples (``a == b``: the residual variance, the
    terms of :meth:`SimulationError.covariance`; a single log gives exactly its figure).
    """
    by_channel: dict[str, list[slice]] = {}
    g = 0
    for chans in prob.channels:
        for ch, _ in chans:
            by_channel.setdefault(ch, []).append(prob.groups[g])
            g += 1
    B = np.zeros((J.shape[1], J.shape[1]))
    for slices in by_channel.values():
        for i, sa in enumerate(slices):
            for sb in slices[i:]:
                n = min(sa.stop - sa.start, sb.stop - sb.start)
                ra, rb = r[sa][:n], r[sb][:n]
                Ja, Jb = J[sa][:n], J[sb][:n]
                if sa == sb:
                    B += float(np.mean(ra * ra)) * (Ja.T @ Ja)
                else:
                    G = float(np.mean(ra * rb)) * (Ja.T @ Jb)
                    B += G + G.T
    return B


def profile_intervals(prob: SimulationError, z: Array, active: list[int], J: Array,
                      V: Array, level: float = 0.95) -> tuple[Array, Array]:
    """Return the lower and upper ends in ``z`` of each active parameter, each shape ``(n,)``.

    ``J`` is the Jacobian of the active columns at ``z`` and ``V`` their covariance
    (:func:`long_run_covariance`); see the module docstring. An end the cost does not reach
    before a bound is the bound.
    """
    from scipy.stats import chi2  # loaded where used

    q = float(chi2.ppf(level, 1))
    Ai = np.linalg.pinv(J.T @ J)
    c0 = prob.cost(z)
    zlo, zhi = prob.zlo[active], prob.zhi[active]
    lo, hi = np.empty(len(active)), np.empty(len(active))
    for j in range(len(active)):
        d = Ai[:, j] / Ai[j, j]
        thr = 0.5 * q * V[j, j] / Ai[j, j]
        others = [k for k in range(len(active)) if k != j]
        trace = _Trace(prob, z, active, d, others, J, c0)
        for side, out in ((-1.0, lo), (1.0, hi)):
            room = _room(z[active], side * d, zlo, zhi)
            t0 = min(math.sqrt(q * max(V[j, j], 0.0)), room)
            t = side * _crossing(functools.partial(trace.rise, sign=side), thr, t0, room)
            out[j] = float(np.clip(z[active[j]] + t, zlo[j], zhi[j]))
    return lo, hi


class _Trace:
    """The cost along the profile trace of one parameter, less the optimum's."""

    def __init__(self, prob: SimulationError, z: Array, active: list[int], d: Array,
                 others: list[int], J: Array, c0: float) -> None:
        self.prob, self.z, self.active, self.d, self.others, self.c0 = (
            prob, z, np.array(active), d, others, c0)
        self.P = np.linalg.pinv(J[:, others]) if others else None
        self.lo, self.hi = prob.zlo[active], prob.zhi[active]

    def rise(self, t: float, sign: float = 1.0) -> float:
        """Cost at ``z + sign t d`` (or a Gauss-Newton step of the others on) less the optimum's."""
        za = np.clip(self.z[self.active] + sign * t * self.d, self.lo, self.hi)
        zz = self.z.copy()
        zz[self.active] = za
        r = self.prob.residual(zz)
        best = 0.5 * float(r @ r)
        if self.P is not None:
            o = self.others
            zc = zz.copy()
            zc[self.active[o]] = np.clip(za[o] - self.P @ r, self.lo[o], self.hi[o])
            best = min(best, self.prob.cost(zc))
        return best - self.c0


def polish(prob: SimulationError, z: Array, active: list[int], J: Array,
           steps: int = 3) -> Array:
    """Return ``z`` after Gauss-Newton steps of the fixed Jacobian ``J`` that lower the cost.

    The rig's cost is rough below ~1 % steps (substeps, valve seating): the trust-region solver
    stops where its radius collapsed, which in a flat direction can be several standard errors
    from the minimum; a step of the 1 % secant Jacobian smooths over that roughness. A step
    that does not lower the cost ends the polish (at most ``steps`` replays).
    """
    P = np.linalg.pinv(J)
    lo, hi = prob.zlo[active], prob.zhi[active]
    best, c = z, prob.cost(z)
    for _ in range(steps):
        cand = best.copy()
        cand[active] = np.clip(best[active] - P @ prob.residual(best), lo, hi)
        cc = prob.cost(cand)
        if not cc < c:
            break
        best, c = cand, cc
    return best


def _room(z: Array, d: Array, zlo: Array, zhi: Array) -> float:
    """Largest ``t >= 0`` with ``z + t d`` inside the bounds (in the directions that move)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, (zhi - z) / d, np.where(d < 0, (zlo - z) / d, np.inf))
    return float(max(np.min(t), 0.0))


def _crossing(f: Callable[[float], float], thr: float, t0: float, room: float) -> float:
    """Return ``t`` in ``(0, room]`` where ``f(t)`` (0 at 0, ~ quadratic) first exceeds ``thr``.

    Expands from ``t0`` until ``f > thr`` (``room`` if never), then interpolates inside the
    bracket as ``f ~ t^2`` (:data:`_REFINE` steps, kept inside the bracket).
    """
    if not (thr > 0 and room > 0):
        return 0.0
    a, fa = 0.0, 0.0
    b = t0 if t0 > 0 else min(room, 1e-3)
    fb = float(f(b))
    while fb <= thr:
        if b >= room:
            return room
        a, fa = b, fb
        b = min(room, 1.6 * b)
        fb = float(f(b))
    for _ in range(_REFINE):
        # f ~ k t^2 through the bracket's ends, inside (a, b) by a margin
        k = (fb - max(fa, 0.0)) / max(b * b - a * a, 1e-300)
        t = math.sqrt(max(thr - max(fa, 0.0), 0.0) / k + a * a) if k > 0 else 0.5 * (a + b)
        t = min(max(t, a + 0.1 * (b - a)), b - 0.1 * (b - a))
        ft = float(f(t))
        if ft <= thr:
            a, fa = t, ft
        else:
            b, fb = t, ft
    return 0.5 * (a + b)


@dataclass(frozen=True)
class ResidualCheck:
    """The residuals of one log and channel against the sensor-noise model.

    Attributes
    ----------
    source, channel : str
        The log and channel.
    rms : float
        RMS residual (prediction - measurement), the channel's unit.
    noise : float
        The noise floor ``sqrt(noise^2 + resolution^2 / 12)`` of the prior's sensor fields
        (0: unknown, not checked).
    lag1 : float
        Lag-1 autocorrelation of the residuals [-].
    ljung_box : float
        Ljung-Box statistic over ``lags`` lags [-].
    lags : int
        Lags tested, ``min(20, N // 5)``.
    p_value : float
        Its p-value against white residuals (chi-square with ``lags`` degrees of freedom).
    inflation : float
        Long-run over plain variance of the residuals, ``1 + 2 sum_l (1 - l / (L + 1))
        rho_l`` over the :func:`bandwidth` ``L`` (1: white) [-].
    """

    source: str
    channel: str
    rms: float
    noise: float
    lag1: float
    ljung_box: float
    lags: int
    p_value: float
    inflation: float = 1.0

    @property
    def problems(self) -> list[str]:
        """Why the residuals do not look like the sensor noise (empty: they do)."""
        out = []
        if self.p_value < LJUNG_BOX_P and self.inflation > INFLATION:
            out.append(f"autocorrelated residuals (Ljung-Box p = {self.p_value:.2g} over "
                       f"{self.lags} lags, lag-1 {self.lag1:.2f}, long-run variance "
                       f"{self.inflation:.1f} x; the sensor noise is white)")
        if self.noise > 0 and self.rms > NOISE_RATIO * self.noise:
            out.append(f"RMS residual {self.rms:.3g} = {self.rms / self.noise:.1f} x the noise "
                       f"floor {self.noise:.3g}")
        elif self.noise > 0 and self.rms < self.noise / NOISE_RATIO:
            out.append(f"RMS residual {self.rms:.3g} = {self.rms / self.noise:.2f} x the noise "
                       f"floor {self.noise:.3g} (below it: filtered log or wrong noise figures)")
        return out

    def to_dict(self) -> dict[str, object]:
        """JSON-ready fields and the problems found."""
        return {"source": self.source, "channel": self.channel, "rms": self.rms,
                "noise": self.noise, "lag1": self.lag1, "ljung_box": self.ljung_box,
                "lags": self.lags, "p_value": self.p_value, "inflation": self.inflation,
                "problems": self.problems}


def residual_checks(prob: SimulationError,
                    predictions: list[dict[str, Array]]) -> list[ResidualCheck]:
    """Return a :class:`ResidualCheck` per log and fitted channel of ``predictions``.

    ``predictions``: :meth:`SimulationError.predictions` at the calibrated parameters.
    """
    from scipy.stats import chi2  # loaded where used

    out = []
    for log, pred, chans in zip(prob.logs, predictions, prob.channels, strict=True):
        for ch, _ in chans:
            e = pred[ch] - log.channels[ch]
            n = e.size
            lags = max(1, min(20, n // 5))
            c = e - e.mean()
            d = float(c @ c)
            L = bandwidth(_lag1(e), n)
            acf = np.array([float(c[k:] @ c[:-k]) / d if d > 0 else 0.0
                            for k in range(1, max(lags, L) + 1)])
            infl = 1 + 2 * float(np.sum((1 - np.arange(1, L + 1) / (L + 1)) * acf[:L]))
            acf = acf[:lags]
            q = float(n * (n + 2) * np.sum(acf ** 2 / (n - np.arange(1, lags + 1))))
            noise, res = (float(getattr(prob.prior, f)) for f in NOISE_FIELDS[ch])
            out.append(ResidualCheck(
                source=log.source, channel=ch, rms=float(np.sqrt(np.mean(e ** 2))),
                noise=math.sqrt(noise ** 2 + res ** 2 / 12), lag1=float(acf[0]),
                ljung_box=q, lags=lags, p_value=float(chi2.sf(q, lags)), inflation=infl))
    return out


def shared_noise(prob: SimulationError, predictions: list[dict[str, Array]]) -> list[str]:
    """Return a text per pair of logs whose residuals are correlated at equal samples.

    The residuals (prediction - measurement) of each channel two logs have are compared over
    their common first samples; a correlation above :data:`SHARED_CORRELATION` and above
    ``5 / sqrt(N)`` means the logs share their errors sample by sample: the same sensor-noise
    sequence (a rig recorded with one seed: ``mm.record`` / ``mpc-muscle record --seed``), the
    same log twice, or one model error under the same command. Independent logs' correlation
    is ~``1 / sqrt(N)``. :func:`long_run_covariance` counts the shared part; the text says why
    the intervals are wider than for independent logs.
    """
    resid = [{ch: pred[ch] - log.channels[ch] for ch, _ in chans}
             for log, pred, chans in zip(prob.logs, predictions, prob.channels, strict=True)]
    out = []
    for a in range(len(resid)):
        for b in range(a + 1, len(resid)):
            corr = {}
            for ch in resid[a].keys() & resid[b].keys():
                n = min(resid[a][ch].size, resid[b][ch].size)
                x, y = resid[a][ch][:n] - resid[a][ch][:n].mean(), resid[b][ch][:n] - \
                    resid[b][ch][:n].mean()
                d = math.sqrt(float(x @ x) * float(y @ y))
                c = float(x @ y) / d if d > 0 else 0.0
                if abs(c) > max(SHARED_CORRELATION, 5 / math.sqrt(n)):
                    corr[ch] = c
            if corr:
                which = ", ".join(f"{ch} {c:.2f}" for ch, c in sorted(corr.items()))
                out.append(f"logs {prob.logs[a].source!r} and {prob.logs[b].source!r} have the "
                           f"same sensor noise sample by sample (residuals correlated {which} "
                           f"at equal samples; independent logs: ~{1 / math.sqrt(n):.2f}): "
                           "one noise sequence recorded twice (record each log with its own "
                           "--seed / mm.record seed), the same log twice, or one model error "
                           "under the same command; they tell less than independent logs and "
                           "the intervals count that")
    return out
