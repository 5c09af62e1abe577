"""Closed-loop simulation: run records, metrics, CSV + JSON persistence (SPEC section 9).

``simulate(plant, controller, reference, duration)`` runs the sampled loop::

    measurement(0) = plant.reset(seed)
    for k: y(k) = measurement(k).displacement   (or estimator.update(measurement(k)))
           u(k) = controller.step(y(k), [r(k+1) .. r(k+H)])
           measurement(k+1) = plant.step(u(k))

and returns a :class:`Run` with every signal, the controller diagnostics and the time spent in
``step()``.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import math
import os
import platform
import time
import uuid
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray

from . import _io
from ._validate import finite_float, one_of, same_Ts
from .controllers.base import preview_length
from .exceptions import ReachWarning
from .ident.data import run_meta
from .ident.header import format_header
from .metrics import VALVE_DEAD_BAND, supply_time, switches, valve_mode_of
from .recipes import describe, recipe
from .references import Reference, as_reference

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

Array = NDArray[np.float64]

#: voltage beyond which a proportional command counts as Supply / Discharge for the valve
#: metrics when the plant states no dead band (:data:`mpc_muscle.metrics.VALVE_DEAD_BAND`;
#: ``simulate`` uses the virtual rig's own ``dead_band``)
MODE_THRESHOLD_V = VALVE_DEAD_BAND

#: start-up from rest [s] left out of the metrics of a comparison (``Run.startup_skip``)
STARTUP_SKIP = 5.0

COLUMNS = ("t", "reference", "measured", "true", "estimate", "command", "mode", "step_time",
           "status", "fallback", "iterations")


@dataclass
class Run:
    """Record of one closed-loop run; arrays have one entry per sample k.

    Attributes
    ----------
    t : ndarray
        Time [s].
    reference : ndarray
        r(k) [mm].
    measured : ndarray
        Potentiometer displacement [mm].
    true : ndarray
        True displacement [mm] (``plant.state.displacement``; = measured if unknown).
    estimate : ndarray
        Displacement fed back when an estimator is used [mm] (NaN otherwise).
    command : ndarray
        Applied command u(k) [V] (the mode's voltage for On/Off).
    mode : list of str
        Valve mode per sample (from the command for proportional valves).
    step_time : ndarray
        Wall time of ``controller.step`` [s].
    status, fallback, iterations : per-sample diagnostics from ``controller.info``.
    theta : ndarray or None
        Parameter estimates per sample (adaptive controllers), shape ``(N, n_theta)``.
    config : dict
        Configuration (plant, controller, reference, seed, duration) and versions.
    estimate_status : list of str or None
        ``estimator.info.status`` per sample when an estimator ran (``None`` otherwise).
    measurements : list of Measurement or None
        The plant's reading at each sample, with ``simulate(..., keep_measurements=True)``
        (``None`` otherwise).
    pressure : ndarray or None
        Measured muscle pressure [MPa] per sample (the pressure sensor's reading; NaN where the
        plant has none), e.g. for :func:`mpc_muscle.rig.calibrate`.
    """

    t: Array
    reference: Array
    measured: Array
    true: Array
    estimate: Array
    command: Array
    mode: list[str]
    step_time: Array
    status: list[str]
    fallback: NDArray[np.bool_]
    iterations: NDArray[np.int64]
    theta: Array | None = None
    config: dict[str, Any] = field(default_factory=dict)
    estimate_status: list[str] | None = None
    measurements: list[Any] | None = None
    pressure: Array | None = None

    def __repr__(self) -> str:
        """One line (``run_views.run_summary``), not every array; ``==`` stays the dataclass's."""
        from .run_views import run_summary

        return run_summary(self)

    @property
    def startup_skip(self) -> float:
        """Start-up [s] left out of the metrics: ``config["metrics_skip"]``, else 5 s or less.

        ``compare`` records the skip it used; otherwise min(5 s, duration / 2).
        """
        skip = self.config.get("metrics_skip")
        if isinstance(skip, (int, float)) and not isinstance(skip, bool):
            return float(skip)
        duration = float(self.config.get("duration", self.t[-1] + self.Ts if self.t.size else 0))
        return min(STARTUP_SKIP, duration / 2.0)

    @property
    def Ts(self) -> float:
        """Sampling period [s]: ``config["Ts"]``, else ``t[1] - t[0]`` (0 for one sample)."""
        return float(self.config.get("Ts", self.t[1] - self.t[0] if self.t.size > 1 else 0.0))

    @property
    def error(self) -> Array:
        """``r(k) - l_true(k)`` [mm]."""
        return self.reference - self.true

    def metrics(self, skip: float = 0.0) -> dict[str, float]:
        """Tables 5.2 / 5.4 metrics over ``t >= skip`` [s].

        Keys: ``mean_abs_error``, ``max_abs_error``, ``rms_error`` [mm] (of the true
        displacement), ``supply_time`` [s], ``switches``, ``step_time_median``,
        ``step_time_p99`` [s], ``fallbacks``.
        """
        sel = self.t >= finite_float("skip", skip, "s", lo=0.0)
        if not sel.any():
            raise ValueError(f"skip = {skip} s leaves no samples (run lasts {self.t[-1]} s)")
        e = np.abs(self.error[sel])
        modes = [m for m, s in zip(self.mode, sel, strict=True) if s]
        st = self.step_time[sel]
        return {
            "mean_abs_error": float(e.mean()),
            "max_abs_error": float(e.max()),
            "rms_error": float(math.sqrt(float(np.mean(e ** 2)))),
            "supply_time": float(supply_time(modes, self.Ts)),
            "switches": int(switches(modes)),
            "step_time_median": float(np.median(st)),
            "step_time_p99": float(np.percentile(st, 99)),
            "fallbacks": int(np.count_nonzero(self.fallback[sel])),
        }

    def plot(self, ax: Axes | None = None) -> Figure:
        """Figure of the run, titled with its reference and Ts (see ``run_views.run_plot``).

        ``ax`` given: reference and displacement [mm] drawn into it; else a new figure with
        displacement, tracking error [mm] and command [V]. Selects no matplotlib backend.
        """
        from .run_views import run_plot

        return run_plot(self, ax)

    def to_pandas(self) -> Any:
        """Return a ``DataFrame`` indexed by ``t [s]``, unit-suffixed columns, config in attrs.

        Needs the optional pandas (``pip install mpc-muscle[pandas]``; ImportError naming it
        otherwise); see ``run_views.run_to_pandas``.
        """
        from .run_views import run_to_pandas

        return run_to_pandas(self)

    # -- persistence ------------------------------------------------------------------------
    def to_csv_text(self) -> str:
        """Return the run as CSV text: one row per sample k, units in the header.

        The rig settings (load, valves, supply pressure, Ts) come first as comment lines
        ``# load_kg = 3.5`` (:mod:`mpc_muscle.ident.header`), then the columns ``t [s]``,
        ``reference [mm]``, ``measured [mm]``, ``true [mm]``, ``estimate [mm]``,
        ``command [V]``, ``mode``, ``step_time [s]``, ``status``, ``fallback``,
        ``iterations``, then ``theta1 .. theta<n>`` for an adaptive run and ``pressure [MPa]``
        when the run recorded it.
        """
        buf = io.StringIO()
        buf.write(format_header(*run_meta(self.config)))   # '# load_kg = 3.5' (ident.header)
        w = csv.writer(buf, lineterminator="\n")
        head = ["t [s]", "reference [mm]", "measured [mm]", "true [mm]", "estimate [mm]",
                "command [V]", "mode", "step_time [s]", "status", "fallback", "iterations"]
        nth = 0 if self.theta is None else self.theta.shape[1]
        head += [f"theta{i + 1}" for i in range(nth)]
        if self.pressure is not None:
            head.append("pressure [MPa]")
        w.writerow(head)
        for k in range(self.t.size):
            row = [repr(float(self.t[k])), repr(float(self.reference[k])),
                   repr(float(self.measured[k])), repr(float(self.true[k])),
                   repr(float(self.estimate[k])), repr(float(self.command[k])), self.mode[k],
                   repr(float(self.step_time[k])), self.status[k], int(self.fallback[k]),
                   int(self.iterations[k])]
            if nth:
                row += [repr(float(v)) for v in self.theta[k]]  # type: ignore[index]
            if self.pressure is not None:
                row.append(repr(float(self.pressure[k])))
            w.writerow(row)
        return buf.getvalue()

    def save(self, path: str | os.PathLike[str]) -> tuple[Path, Path]:
        """Write ``<path>.csv`` and ``<path>.json`` (metadata + metrics) as one unit.

        The JSON records a run id and the SHA-256 of the CSV it belongs to; its atomic rename
        commits the pair (``_io.save_pair``): a save killed, failing on a full disk (the
        ``OSError`` is raised) or racing another save to the same path leaves the old run or
        the new one whole, never neither. Only a ``.csv`` / ``.json`` suffix of ``path`` is
        dropped (``trial.1`` -> ``trial.1.csv``).
        """
        csv_p, json_p = _pair_paths(path)
        data = self.to_csv_text().encode("utf-8")
        meta: dict[str, Any] = {"run_id": uuid.uuid4().hex, "csv_sha256": "",
                                "config": self.config, "metrics": self.metrics(),
                                "columns": list(COLUMNS)}

        def json_for(digest: str) -> bytes:
            meta["csv_sha256"] = digest
            return json.dumps(meta, indent=1, default=_json_default).encode("utf-8")

        return _io.save_pair(csv_p, json_p, data, json_for)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Run:
        """Read a run written by :meth:`save` (give the stem, the .csv or the .json).

        Raises
        ------
        RunMismatchError
            The CSV is not the one the JSON was written with (files of different runs put
            side by side, or a CSV edited after the save).
        """
        csv_p, json_p = _pair_paths(path)
        with _io.folder_lock(json_p.parent, exclusive=False):
            try:      # a regular file of at most 64 MiB (a FIFO must not hang the load)
                meta = json.loads(_io.read_regular(json_p, 64 << 20).decode("utf-8"))
            except ValueError as exc:
                raise ValueError(f"{json_p}: {exc}") from None
            digest = meta.get("csv_sha256")
            raw = _io.committed_csv(csv_p, digest if isinstance(digest, str) else None)
        if raw is None:
            raise RunMismatchError(f"{csv_p} is not the CSV {json_p} was written with (run "
                                   f"{meta.get('run_id', '?')}): the files come from "
                                   "different runs or the CSV was changed")
        rows = [r for r in csv.reader(io.StringIO(raw.decode("utf-8"), newline=""))
                if r and not r[0].startswith("#")]       # the header of rig settings
        head, body = rows[0], rows[1:]
        cols: list[Sequence[str]] = list(zip(*body, strict=True)) if body else [[] for _ in head]

        def f(i: int) -> Array:
            return np.array([float(x) for x in cols[i]])

        nth = sum(1 for h in head if h.startswith("theta"))
        theta = np.column_stack([f(11 + i) for i in range(nth)]) if nth else None
        pressure = f(head.index("pressure [MPa]")) if "pressure [MPa]" in head else None
        return cls(t=f(0), reference=f(1), measured=f(2), true=f(3), estimate=f(4),
                   command=f(5), mode=list(cols[6]), step_time=f(7), status=list(cols[8]),
                   fallback=np.array([x == "1" for x in cols[9]]),
                   iterations=np.array([int(x) for x in cols[10]], dtype=np.int64),
                   theta=theta, config=meta["config"], pressure=pressure)


class RunMismatchError(ValueError):
    """The CSV and JSON of a saved run do not belong together."""


def _pair_paths(path: str | os.PathLike[str]) -> tuple[Path, Path]:
    """``(<stem>.csv, <stem>.json)``, only a ``.csv`` / ``.json`` suffix of ``path`` dropped."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in (".csv", ".json") else p
    return stem.with_name(stem.name + ".csv"), stem.with_name(stem.name + ".json")


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return repr(o)


def versions() -> dict[str, str]:
    """Versions of Python and the packages a result depends on (a copy; looked up once)."""
    return dict(_versions())


@functools.lru_cache(maxsize=1)
def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("mpc-muscle", "numpy", "scipy", "casadi", "osqp", "daqp", "qpsolvers", "numba",
                "h5py", "matplotlib"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def _check_run(plant: Any, controller: Any, duration: Any, estimator: Any,
               feedback: str | None) -> tuple[float, float, int, str]:
    """Validate :func:`simulate`'s arguments: ``(Ts [s], duration [s], samples, feedback)``."""
    Ts = finite_float("plant.Ts", getattr(plant, "Ts", None), "s", lo=0.0, lo_open=True)
    if getattr(controller, "Ts", None) is not None:
        same_Ts("plant", Ts, "controller", float(controller.Ts))
    dur = finite_float("duration", duration, "s", lo=0.0, lo_open=True)
    n = round(dur / Ts)
    if n < 1:
        raise ValueError(f"duration must be at least one sampling period ({Ts:g} s)")
    if feedback is None:
        feedback = "measured" if estimator is None else "estimate"
    one_of("feedback", feedback, ("estimate", "measured"))
    if feedback == "estimate" and estimator is None:
        raise ValueError("feedback='estimate' needs an estimator")
    return Ts, dur, n, feedback


def _reference_samples(reference: Any, controller: Any, preview: int | None, Ts: float,
                       n: int) -> tuple[Reference, int, Array]:
    """Return ``(reference, preview length H, r(0 .. n + H) [mm])`` for ``n`` samples."""
    ref: Reference = as_reference(reference, Ts)
    H = int(preview or preview_length(controller))
    r_all = ref(np.arange(n + H + 1) * Ts)
    if not np.all(np.isfinite(r_all)):
        raise ValueError("reference must be finite [mm]")
    return ref, H, r_all


def _warn_out_of_reach(controller: Any, r: Array) -> None:
    """:class:`ReachWarning` when ``r`` [mm] leaves the steady reach of the controller's model.

    The reach is ``y_op + G(1) (u - u_op)`` over the controller's input bounds
    (:meth:`~mpc_muscle.dynamics.arx.ARX.reach`): a printed catalogue model read about the
    wrong operating point (e.g. ``y_op = 0`` for G3, reach +-83 mm) cannot predict a 95 mm
    reference, and the controller chatters or stalls (docs/findings.md).
    """
    model = getattr(controller, "model", None)
    arx: Any = getattr(model, "arx", model)
    u_min, u_max = getattr(controller, "u_min", None), getattr(controller, "u_max", None)
    reach = getattr(arx, "reach", None)
    if reach is None or not isinstance(u_min, float) or not isinstance(u_max, float):
        return
    lo, hi = reach(u_min, u_max)
    r_lo, r_hi = float(np.min(r)), float(np.max(r))
    if r_lo < lo or r_hi > hi:
        entry = getattr(model, "catalog_entry", None) or getattr(arx, "catalog_entry", None)
        name = getattr(entry, "name", None) or getattr(model, "name", "model")
        warnings.warn(f"reference {r_lo:.4g} .. {r_hi:.4g} mm leaves the reach {lo:.4g} .. "
                      f"{hi:.4g} mm of the controller's model {name} (y_op = {arx.y_op:g} mm, "
                      f"DC gain {arx.dc_gain:.4g} mm/V, u in [{u_min:g}, {u_max:g}]); check its "
                      f"operating point (mm.catalog.load(name, y_op=...))", ReachWarning,
                      stacklevel=3)


def _info_fields(info: Any) -> tuple[str, bool, int, Array | None]:
    """Return ``(status, fallback, iterations, theta)`` of a ``StepInfo`` (or of None)."""
    if info is None:
        return "", False, 0, None
    th = info.extra.get("theta") if info.extra else None
    return (info.status, info.fallback, info.iterations,
            None if th is None else np.asarray(th, dtype=float))


def _stack_thetas(thetas: list[Any]) -> Array | None:
    """Return the per-step estimates, shape ``(N, n_theta)`` (NaN rows where none), or None."""
    if not any(th is not None for th in thetas):
        return None
    m = max(th.size for th in thetas if th is not None)
    return np.array([th if th is not None and th.size == m else np.full(m, np.nan)
                     for th in thetas])


def dead_band_of(plant: Any) -> float:
    """Return the dead band [V] beyond which a command counts as Supply / Discharge.

    The plant's own (a virtual rig's valves state it), else
    :data:`mpc_muscle.metrics.VALVE_DEAD_BAND`; used by the valve metrics of a run.
    """
    db = getattr(getattr(plant, "valves", None), "dead_band", None)
    return float(db) if isinstance(db, (int, float)) else VALVE_DEAD_BAND


def true_reader(plant: Any) -> Callable[[float], float]:
    """``f(measured [mm]) -> true displacement [mm]`` of ``plant`` after its last step.

    A plant's cheap ``true_displacement``, else its ``state.displacement``, else the
    measured value itself.
    """
    if hasattr(type(plant), "true_displacement"):
        return lambda y: float(plant.true_displacement)
    if hasattr(plant, "state"):
        return lambda y: float(plant.state.displacement)
    return lambda y: y


def simulate(plant: Any, controller: Any, reference: Any, duration: float, *,
             seed: int | None = None, estimator: Any = None, feedback: str | None = None,
             preview: int | None = None, config: dict[str, Any] | None = None,
             keep_measurements: bool = False) -> Run:
    """Run ``controller`` against ``plant`` for ``duration`` seconds.

    Parameters
    ----------
    plant : VirtualRig, ModelPlant or any object with ``Ts``, ``reset(seed)`` and
        ``step(command) -> Measurement`` (``state.displacement`` gives the true value).
    controller : Controller
        ``step(y, r) -> u`` and ``reset()``; its ``Ts`` (if any) must equal the plant's.
    reference : Reference, float, callable or array
        r(t) [mm], or samples r(k) [mm] (held after the end); the controller receives the
        preview ``r(k+1) .. r(k+H)``.
    duration : float
        Simulated time [s]; ``round(duration / Ts)`` samples.
    seed : int, optional
        Passed to ``plant.reset`` (sensor noise).
    estimator : object, optional
        ``reset()``, ``update(measurement) -> l [mm]`` (and ``info.status``): reset with the
        plant and updated every sample; its output is ``run.estimate``.
    feedback : {"estimate", "measured"}, optional
        What the controller sees: the estimator's output (sensorless control; the default with
        an estimator) or the measured displacement (the default without one; with an estimator,
        e.g. a calibration run, the estimate is still recorded).
    preview : int, optional
        Preview length H (default: the controller's ``Hp`` or ``horizon``, else 1).
    config : dict, optional
        Extra entries for the run metadata.
    keep_measurements : bool
        Keep the plant's readings in ``run.measurements`` (e.g. to calibrate estimators or
        replay them offline, :func:`mpc_muscle.estimation.estimate_series`).
    """
    Ts, dur, n, feedback = _check_run(plant, controller, duration, estimator, feedback)
    on_estimate = feedback == "estimate"
    ref, H, r_all = _reference_samples(reference, controller, preview, Ts, n)
    _warn_out_of_reach(controller, r_all[1:n + 1])
    made = recipe("simulate", plant=plant, controller=controller, reference=ref, duration=dur,
                  seed=seed, estimator=estimator, feedback=feedback, preview=H,
                  extra_config=sorted(config or {}))
    controller.reset()
    meas = plant.reset(seed) if seed is not None else plant.reset()
    if estimator is not None:
        estimator.reset()
    measured, true, cmd, st, pres = (np.empty(n) for _ in range(5))
    est, fb, its = np.full(n, np.nan), np.zeros(n, dtype=bool), np.zeros(n, dtype=np.int64)
    modes: list[str] = []
    dead_band, true_of = dead_band_of(plant), true_reader(plant)
    status: list[str] = []
    est_status: list[str] = []
    thetas: list[Any] = []
    kept: list[Any] | None = [] if keep_measurements else None
    perf = time.perf_counter
    for k in range(n):
        y = meas.displacement
        measured[k], pres[k] = y, getattr(meas, "pressure", math.nan)
        if kept is not None:
            kept.append(meas)
        true[k] = true_of(y)
        if estimator is not None:
            est[k] = y_hat = estimator.update(meas)
            est_status.append(str(getattr(getattr(estimator, "info", None), "status", "")))
            y = y_hat if on_estimate else y
        t0 = perf()
        u = controller.step(y, r_all[k + 1: k + 1 + H])
        st[k] = perf() - t0
        stat, fb[k], its[k], th = _info_fields(getattr(controller, "info", None))
        status.append(stat)
        thetas.append(th)
        cmd[k] = float(getattr(u, "voltage", u))
        modes.append(valve_mode_of(u, dead_band).name)
        meas = plant.step(u)
    theta = _stack_thetas(thetas)
    cfg = {"Ts": Ts, "duration": dur, "seed": seed, "preview": H,
           "plant": describe(plant), "controller": describe(controller),
           "reference": ref.config(), "estimator": None if estimator is None
           else type(estimator).__name__, "feedback": feedback, "versions": versions(),
           "recipe": made, **(config or {})}
    return Run(t=cast(Array, np.arange(n) * Ts), reference=r_all[:n], measured=measured,
               true=true, estimate=est, command=cmd, mode=modes, step_time=st, status=status,
               fallback=fb, iterations=its, theta=theta, config=cfg,
               estimate_status=None if estimator is None else est_status,
               measurements=kept, pressure=pres)
