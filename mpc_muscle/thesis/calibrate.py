"""Calibrate the twin against the thesis scorecard's physical rows.

:func:`calibrate_twin` fits free :class:`~mpc_muscle.rig.RigParameters` (in log space, within
physical bounds) to weighted targets, each a scorecard row measured by the row's own
``measure`` (:mod:`.calibration_targets`: targets, weights, the residual rule): the step,
the identified models G1 / G3 / G4 with the thesis's protocol, the contraction rate, the
hysteresis loop, contraction faster than extension, and the closed-loop errors of the fixed
PI and the relay, which need no model. The controller rows that need an identified model
(MPC, AMPC, predictive On/Off) are not targets: they follow from the calibrated rig, a
prediction.

The search is Nelder-Mead (adaptive, bounded; the rows are piecewise smooth in the
parameters: settling times are quantised to a sample, closed-loop errors jump when a valve
crossing moves by one sample, so a derivative-free search). At the optimum, the tension report
(:class:`Tension`, :func:`tension_report`) takes the Jacobian ``J[i, k] = d r_i / d ln x_k``
of the weighted residuals by central differences; the gradient of target ``i``'s share of the
cost is ``g_i = r_i J_i``; two targets **pull against each other** when the cosine of their
gradients is below ``-0.5`` (what one wants, the other pays for); a target left outside its
band (``|e| > 1``: a numeric row outside x1.5, a finding whose claim fails) is listed with the
parameter it is most sensitive to and what holds that parameter back (a bound, or the target
hurt most by moving it).

``python -m mpc_muscle.thesis.calibrate [--evaluations N] [--out rig.toml]`` runs it from the
shipped rig and prints :meth:`TwinCalibration.report`.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import positive_float, positive_int
from ..exceptions import MpcMuscleError
from ..rig import RigParameters
from .calibration_targets import (
    BW_TRAVEL,
    CAP,
    CONTRACTION,
    DEFAULT_FREE,
    DEFAULT_TARGETS,
    Free,
    Target,
    apply,
    as_free,
    as_targets,
    current,
    solve_k_contract,
    target_value,
)
from .context import SEED, Context
from .tension import Tension, jacobian_tension

__all__ = ["DEFAULT_EVALUATIONS", "TwinCalibration", "calibrate_twin", "main",
           "tension_report"]

Array = NDArray[np.float64]

#: default budget of target evaluations (~0.7 s each with the quick protocol)
DEFAULT_EVALUATIONS = 300
#: initial simplex: each parameter x exp(SIMPLEX_STEP) (x1.5)
SIMPLEX_STEP = 0.4
#: an evaluation that raises one of these is a failed candidate (residuals at the cap)
_FAILURES = (ValueError, RuntimeError, ArithmeticError, MpcMuscleError)


class _Objective:
    """Weighted residuals of the targets at log-factors ``z`` of the free parameters."""

    def __init__(self, prior: RigParameters, free: tuple[Free, ...], targets: tuple[Target, ...],
                 quick: bool, seeds: tuple[int, ...]) -> None:
        self.prior, self.free, self.targets = prior, free, targets
        self.quick, self.seeds = quick, seeds
        self.x0 = np.array([current(prior, f.name) for f in free])
        self.lo = np.log([f.lo for f in free] / self.x0)
        self.hi = np.log([f.hi for f in free] / self.x0)
        self.w = np.array([t.weight for t in targets])
        self.solve = next((t for t in targets if t.row == CONTRACTION), None)
        if any(f.name == "k_contract" for f in free):
            self.solve = None
        self.cache: dict[tuple[float, ...], tuple[RigParameters | None, Array, Array]] = {}
        self.evaluations = 0
        self.failures = 0
        self.best: tuple[float, tuple[float, ...]] = (math.inf, ())
        self.progress: Callable[[int, float], None] | None = None

    def rig(self, z: Array) -> RigParameters:
        x = self.x0 * np.exp(np.clip(z, self.lo, self.hi))
        P = apply(self.prior, {f.name: float(v) for f, v in zip(self.free, x, strict=True)})
        if self.solve is not None:
            P = solve_k_contract(P, self.solve.goal, quick=self.quick, seed=self.seeds[0])
        return P

    def evaluate(self, z: Array) -> tuple[RigParameters | None, Array, Array]:
        """``(rig, project values, weighted residuals)`` at ``z`` (cached; rig None: failed)."""
        key = tuple(np.round(np.asarray(z, float), 12))
        if key in self.cache:
            return self.cache[key]
        self.evaluations += 1
        P: RigParameters | None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # candidates far off warn (reach, fits)
                P = self.rig(np.asarray(z, float))
                v = np.zeros(len(self.targets))
                for s in self.seeds:   # several seeds: the mean of each row over them
                    ctx = Context(P, quick=self.quick, seed=s)
                    v += np.array([target_value(ctx, t.row) for t in self.targets])
                v /= len(self.seeds)
            e = np.array([t.error(float(x)) for t, x in zip(self.targets, v, strict=True)])
        except _FAILURES:
            self.failures += 1
            P, v, e = None, np.full(len(self.targets), np.nan), np.full(len(self.targets), CAP)
        out = (P, v, self.w * e)
        self.cache[key] = out
        c = float(out[2] @ out[2])
        if c < self.best[0]:
            self.best = (c, key)
        if self.progress is not None:
            self.progress(self.evaluations, c)
        return out

    def cost(self, z: Array) -> float:
        r = self.evaluate(z)[2]
        return float(r @ r)


def _jacobian(obj: _Objective, z: Array, step: float) -> tuple[Array, int]:
    """Central differences of the weighted residuals in ``ln x`` (one-sided at a bound)."""
    n0 = obj.evaluations
    J = np.zeros((len(obj.targets), z.size))
    for k in range(z.size):
        zp, zm = z.copy(), z.copy()
        zp[k] = min(z[k] + step, obj.hi[k])
        zm[k] = max(z[k] - step, obj.lo[k])
        (Pp, _, rp), (Pm, _, rm) = obj.evaluate(zp), obj.evaluate(zm)
        if Pp is not None and Pm is not None and zp[k] > zm[k]:
            J[:, k] = (rp - rm) / (zp[k] - zm[k])
    return J, obj.evaluations - n0


def _tension(obj: _Objective, z: Array, step: float) -> Tension:
    J, n = _jacobian(obj, z, step)
    r = obj.evaluate(z)[2]
    e = r / obj.w
    names = tuple(t.name for t in obj.targets)
    at_lo = tuple(bool(v <= lo + 1e-9) for v, lo in zip(z, obj.lo, strict=True))
    at_hi = tuple(bool(v >= hi - 1e-9) for v, hi in zip(z, obj.hi, strict=True))
    return jacobian_tension(names, tuple(f.name for f in obj.free), r, e, J, step=step,
                            evaluations=n, at_lower=at_lo, at_upper=at_hi)


def _check(prior: RigParameters | None, parameters: Sequence[str | Free],
           targets: Sequence[Target] | Mapping[str, float], quick: bool,
           seed: int | Sequence[int]
           ) -> tuple[RigParameters, tuple[Free, ...], tuple[Target, ...], tuple[int, ...]]:
    if prior is not None and not isinstance(prior, RigParameters):
        raise ValueError(f"prior must be RigParameters or None, got {type(prior).__name__}")
    if not isinstance(quick, bool):
        raise ValueError(f"quick must be a bool, got {quick!r}")
    seeds = (seed,) if isinstance(seed, int) and not isinstance(seed, bool) else \
        tuple(seed) if isinstance(seed, Sequence) and not isinstance(seed, str) else ()
    if not seeds or any(isinstance(s, bool) or not isinstance(s, int) for s in seeds) or len(
            set(seeds)) != len(seeds):
        raise ValueError(f"seed must be an int or a non-empty sequence of distinct ints, got "
                         f"{seed!r}")
    P0 = RigParameters.load() if prior is None else prior
    return P0, as_free(parameters, P0), as_targets(targets), seeds


def tension_report(params: RigParameters | None = None,
                   targets: Sequence[Target] | Mapping[str, float] = DEFAULT_TARGETS,
                   parameters: Sequence[str | Free] = DEFAULT_FREE, *, quick: bool = True,
                   seed: int | Sequence[int] = SEED, step: float = 0.2) -> Tension:
    """Which targets pull against each other on rig ``params`` (module docstring).

    Parameters
    ----------
    params : RigParameters, optional
        The rig (None: the shipped one); ``k_contract`` is re-solved as in the calibration.
    targets, parameters
        As :func:`calibrate_twin`.
    quick : bool
        Quick protocol of the rows.
    seed : int or sequence of int
        The rows' seed(s), as :func:`calibrate_twin`.
    step : float
        Finite-difference step in ``ln x`` (0.2: +-22 %), ``> 0``.
    """
    P0, free, tg, seeds = _check(params, parameters, targets, quick, seed)
    h = positive_float("step", step, "-")
    obj = _Objective(P0, free, tg, quick, seeds)
    return _tension(obj, np.zeros(len(free)), h)


@dataclass(frozen=True)
class TwinCalibration:
    """Result of :func:`calibrate_twin`.

    Attributes
    ----------
    parameters : RigParameters
        The calibrated rig (``k_contract`` re-solved unless it was free).
    prior : RigParameters
        The start.
    free : tuple of Free
    targets : tuple of Target
    values, prior_values : dict
        Free parameters (and ``k_contract``) after / before [units of the rig file].
    after, before : dict
        Target name -> project value on the calibrated rig / at the start (with ``k_contract``
        re-solved: the point the search starts from).
    residuals, residuals_before : dict
        Target name -> weighted residual ``w e`` after / before.
    cost, prior_cost : float
        Sum of squared weighted residuals after / before.
    evaluations, failures : int
        Target evaluations of the search (failed candidates among them).
    tension : Tension or None
        At the optimum (None if not asked for).
    quick : bool
    seeds : tuple of int
        The rows' seeds (values: the mean over them).
    """

    parameters: RigParameters
    prior: RigParameters
    free: tuple[Free, ...]
    targets: tuple[Target, ...]
    values: dict[str, float]
    prior_values: dict[str, float]
    after: dict[str, float]
    before: dict[str, float]
    residuals: dict[str, float]
    residuals_before: dict[str, float]
    cost: float
    prior_cost: float
    evaluations: int
    failures: int
    tension: Tension | None = None
    quick: bool = True
    seeds: tuple[int, ...] = (SEED,)
    meta: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> str:
        """One line: targets, cost before -> after, evaluations, protocol."""
        return (f"weighted fit of {len(self.targets)} scorecard targets, cost "
                f"{self.prior_cost:.3g} -> {self.cost:.3g} in {self.evaluations} evaluations, "
                f"{'quick' if self.quick else 'full'} protocol, seed"
                f"{'s' if len(self.seeds) > 1 else ''} {', '.join(map(str, self.seeds))}")

    def notes(self) -> dict[str, str]:
        """Rig-file notes of the fitted fields: calibrated, the fit, the prior value."""
        text = _shipped_notes()
        head = f"calibrated (mpc_muscle.thesis.calibrate_twin: {self.summary()})"
        out: dict[str, str] = {}
        for f in self.free:
            before = self.prior_values[f.name]
            if f.name == BW_TRAVEL:
                P = self.parameters
                out["bw_beta"] = (f"{head} with bw_gamma, their ratio kept: the friction state "
                                  f"saturates at A/(beta+gamma) = {self.values[f.name]:.3g} mm "
                                  f"of travel after a reversal (prior {before:.3g} mm); class I "
                                  f"(Table 4.1)")
                out["bw_gamma"] = (f"see bw_beta; beta - gamma = {P.bw_beta - P.bw_gamma:.3g} "
                                   f">= 0, beta + gamma > 0 (class I)")
            else:
                out[f.name] = (f"{head}, prior {before:.4g}: "
                               f"{_description(text.get(f.name, ''))}").rstrip(": ")
        if "k_contract" in self.values and "k_contract" not in {f.name for f in self.free}:
            out["k_contract"] = (f"tuned (brentq within mpc_muscle.thesis.calibrate_twin, the "
                                 f"other parameters calibrated): "
                                 f"{_description(text.get('k_contract', ''))}").rstrip(": ")
        return out

    def save(self, path: str | Path) -> Path:
        """Write the calibrated rig as a rig TOML (:meth:`RigParameters.save`, :meth:`notes`)."""
        return self.parameters.save(path, notes=self.notes())

    def report(self) -> str:
        """Text tables: parameters before / after, targets before / after, the tension."""
        from .calibrate_report import text_report

        return text_report(self)


def _shipped_notes() -> dict[str, str]:
    """Return the notes of the shipped rig file by field name."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib

    from ..catalog import package_models_dir
    from ..rig.parameters import RIG_FILE

    folder = package_models_dir()
    if folder is None or not (folder / RIG_FILE).is_file():
        return {}
    doc = tomllib.loads((folder / RIG_FILE).read_text(encoding="utf-8"))
    return {k: str(v.get("note", "")) for t in doc.values() if isinstance(t, dict)
            for k, v in t.items() if isinstance(v, dict)}


def _description(note: str) -> str:
    """Return a shipped note without its provenance ("calibrated (...):", "tuned (...):")."""
    m = re.match(r"^(calibrated|tuned|assumed)\s*(\((?:[^()]|\([^()]*\))*\))?\s*[:;]?\s*", note)
    return note[m.end():] if m else note


def calibrate_twin(parameters: Sequence[str | Free] = DEFAULT_FREE,
                   prior: RigParameters | None = None,
                   targets: Sequence[Target] | Mapping[str, float] = DEFAULT_TARGETS,
                   max_evaluations: int = DEFAULT_EVALUATIONS, quick: bool = True,
                   seed: int | Sequence[int] = SEED, *, tension: bool = True,
                   jacobian_step: float = 0.2,
                   progress: Callable[[int, float], None] | None = None) -> TwinCalibration:
    """Fit the twin to the scorecard's physical rows (module docstring).

    Parameters
    ----------
    parameters : sequence of str or Free
        Free parameters (default :data:`~.calibration_targets.DEFAULT_FREE`): rig fields or
        ``"bw_travel"``; a name takes its default bounds (a factor 4 about the prior if it
        has none). ``k_contract`` is re-solved in every evaluation to meet the contraction
        target exactly unless it is free here (then the row is an ordinary target).
    prior : RigParameters, optional
        Start, and the values of every parameter not free (None: the shipped rig).
    targets : sequence of Target, or mapping row id -> value
        Default :data:`~.calibration_targets.DEFAULT_TARGETS`; a mapping sets target values
        (e.g. a hidden rig's), weights as in the defaults.
    max_evaluations : int
        Budget of target evaluations of the search, at least ``len(parameters) + 1`` (the
        initial simplex); the tension report's ``2 len(parameters)`` come on top.
    quick : bool
        The rows' quick protocol (20 s closed loops, 3 hysteresis cycles).
    seed : int or sequence of int
        Seed of the rows' rig noise and PRBS (the scorecard's: 1). With several, each row's
        value is its mean over the seeds: the closed-loop errors change by a few % with any
        change of the rig (a valve crossing one sample earlier; ln PI error: standard deviation
        0.04 over parameter changes of 1e-6, 0.06 over seeds), so one seed's values are noisy
        functions of the parameters, which a search exploits.
    tension : bool
        Compute the tension report at the optimum.
    jacobian_step : float
        Its finite-difference step in ``ln x``, ``> 0`` (0.2: +-22 %, well above that
        noise).
    progress : callable, optional
        ``progress(evaluation, cost)`` after each evaluation.

    Returns
    -------
    TwinCalibration
    """
    from scipy.optimize import minimize

    P0, free, tg, seeds = _check(prior, parameters, targets, quick, seed)
    n = len(free)
    budget = positive_int("max_evaluations", max_evaluations)
    if budget < n + 1:
        raise ValueError(f"max_evaluations must be an integer >= {n + 1} (the initial simplex "
                         f"of {n} free parameters), got {budget}")
    h = positive_float("jacobian_step", jacobian_step, "-")
    obj = _Objective(P0, free, tg, quick, seeds)
    obj.progress = progress
    z0 = np.zeros(n)
    P_start, v0, r0 = obj.evaluate(z0)
    # the first simplex moves each parameter x1.5, away from a bound it starts at
    steps = np.where(obj.hi >= SIMPLEX_STEP, SIMPLEX_STEP, -SIMPLEX_STEP)
    simplex = np.vstack([z0, z0 + np.diag(steps)])
    minimize(obj.cost, z0, method="Nelder-Mead", bounds=list(zip(obj.lo, obj.hi, strict=True)),
             options={"maxfev": budget - 1, "adaptive": True, "xatol": 0.01, "fatol": 1e-3,
                      "initial_simplex": simplex})
    evaluations, failures = obj.evaluations, obj.failures
    z = np.array(obj.best[1])
    P, v, r = obj.evaluate(z)
    if P is None or P_start is None:  # pragma: no cover - the best point cannot have failed
        raise RuntimeError("calibrate_twin: the start rig fails the targets' measurements")
    ten = _tension(obj, z, h) if tension else None
    names = [t.name for t in tg]

    def vals(Q: RigParameters) -> dict[str, float]:
        out = {f.name: current(Q, f.name) for f in free}
        if obj.solve is not None:
            out["k_contract"] = float(Q.k_contract)
        return out

    prior_vals = vals(P0)
    return TwinCalibration(
        parameters=P, prior=P0, free=free, targets=tg, values=vals(P), prior_values=prior_vals,
        after=dict(zip(names, map(float, v), strict=True)),
        before=dict(zip(names, map(float, v0), strict=True)),
        residuals=dict(zip(names, map(float, r), strict=True)),
        residuals_before=dict(zip(names, map(float, r0), strict=True)), cost=float(r @ r),
        prior_cost=float(r0 @ r0), evaluations=evaluations, failures=failures, tension=ten,
        quick=quick, seeds=seeds,
        meta={"k_contract solved": obj.solve is not None,
              "start k_contract": float(P_start.k_contract)})


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mpc_muscle.thesis.calibrate``: calibrate from the shipped rig, print."""
    ap = argparse.ArgumentParser(prog="python -m mpc_muscle.thesis.calibrate",
                                 description="Calibrate the twin against the thesis "
                                             "scorecard's physical rows.")
    ap.add_argument("--evaluations", type=int, default=DEFAULT_EVALUATIONS,
                    help=f"search budget (default {DEFAULT_EVALUATIONS}, ~0.7 s each)")
    ap.add_argument("--out", type=Path, help="write the calibrated rig TOML here")
    ap.add_argument("--full", action="store_true", help="the rows' full protocol (slower)")
    ap.add_argument("--seed", type=int, nargs="+", default=[SEED],
                    help="seed(s) of the rows; several: each row's mean over them")
    ap.add_argument("--no-tension", action="store_true", help="skip the tension report")
    args = ap.parse_args(argv)

    def progress(k: int, c: float) -> None:
        if k % 25 == 0:
            print(f"  evaluation {k}: cost {c:.4g}", file=sys.stderr, flush=True)

    try:
        cal = calibrate_twin(max_evaluations=args.evaluations, quick=not args.full,
                             seed=tuple(args.seed), tension=not args.no_tension, progress=progress)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.out is not None:   # first: the fit is kept even if printing fails
        print(f"wrote {cal.save(args.out)}\n")
    print(cal.report())
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

