"""Parameter sweeps: a grid of closed-loop configurations run in parallel (SPEC section 9).

A configuration is plain data (so it pickles and is rebuilt in any worker)::

    {"controller": {"kind": "mpc", "model": "thesis-g3", "Hp": 5, "Hu": 5, "Q": 1.0, "R": 0.1},
     "plant": {"kind": "rig", "load_kg": 3.5, "Ts": 0.1},
     "reference": {"kind": "sine", "frequency": 0.2},
     "duration": 30.0, "seed": 0, "skip": 0.0}

:func:`grid` builds the cartesian product of a few axes over a base configuration,
:func:`run_sweep` runs the configurations serially, on local processes (default: one per
core) or on a Dask cluster, and returns one row per configuration, in order: the configuration
flattened (``controller.Hp``, ``plant.load_kg``, ...), ``status`` (``"ok"`` / ``"error"``),
the :meth:`~mpc_muscle.sim.Run.metrics`, ``wall_time`` [s] and ``error``. A configuration
that fails is recorded with its error and the sweep goes on. Rows are written as one tidy CSV
(one row per configuration, one column per variable), atomically.

Each configuration carries its seed, and a result depends on the configuration only, never on
the worker that ran it; only the timing columns (:data:`TIMING_COLUMNS`) vary between runs.
"""

from __future__ import annotations

import argparse
import copy
import csv
import io
import itertools
import json
import math
import multiprocessing
import os
import re
import sys
import time
import warnings
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, TextIO

from ._io import atomic_write_text

__all__ = ["ALIASES", "TIMING_COLUMNS", "add_arguments", "build", "default_config", "grid",
           "main", "normalize", "parse_grid", "read_csv", "run_from_args", "run_one", "run_sweep",
           "to_csv_text", "write_csv"]

#: columns that measure time on the machine and so differ between otherwise identical runs
TIMING_COLUMNS = ("wall_time", "step_time_median", "step_time_p99")

#: metric columns, in the order of :meth:`~mpc_muscle.sim.Run.metrics`
METRIC_COLUMNS = ("mean_abs_error", "max_abs_error", "rms_error", "supply_time", "switches",
                  "step_time_median", "step_time_p99", "fallbacks")

SECTIONS = ("controller", "plant", "reference")
TOP_LEVEL = ("duration", "seed", "skip", "label")

#: short axis names accepted by :func:`grid` and ``--grid`` -> (section, key); any other
#: parameter is given with its dotted path, e.g. ``controller.du_max`` or ``plant.noise_std``
ALIASES: dict[str, tuple[str | None, str]] = {
    "controller": ("controller", "kind"),
    "model": ("controller", "model"),
    "Hp": ("controller", "Hp"),
    "Hu": ("controller", "Hu"),
    "Q": ("controller", "Q"),
    "R": ("controller", "R"),
    "solver": ("controller", "solver"),
    "constrained": ("controller", "constrained"),
    "kp": ("controller", "kp"),
    "ki": ("controller", "ki"),
    "Tref": ("controller", "Tref"),
    "horizon": ("controller", "horizon"),
    "method": ("controller", "method"),
    "band": ("controller", "band"),
    "plant": ("plant", "kind"),
    "load": ("plant", "load_kg"),
    "load_kg": ("plant", "load_kg"),
    "Ts": ("plant", "Ts"),
    "valves": ("plant", "valves"),
    "supply_pressure": ("plant", "supply_pressure"),
    "noise_std": ("plant", "noise_std"),
    "reference": ("reference", "kind"),
    "offset": ("reference", "offset"),
    "amplitude": ("reference", "amplitude"),
    "frequency": ("reference", "frequency"),
    "phase": ("reference", "phase"),
    "duration": (None, "duration"),
    "seed": (None, "seed"),
    "skip": (None, "skip"),
    "label": (None, "label"),
}

#: thesis settings filled in for each controller kind (Ts 0.1 s, G3 for proportional MPC,
#: G4 for predictive On/Off; PI gains of section 5.2)
CONTROLLER_DEFAULTS: dict[str, dict[str, Any]] = {
    "mpc": {"model": "thesis-g3", "Hp": 5, "Hu": None, "Q": 1.0, "R": 0.1, "solver": "osqp"},
    "ampc": {"model": "thesis-g3", "Hp": 5, "Hu": None, "Q": 1.0, "R": 0.1, "solver": "osqp"},
    "one-point": {"model": "thesis-g3", "Hp": 5, "Tref": 0.0},
    "pi": {"kp": 0.65, "ki": 12.12},
    "mrac": {"model": "thesis-g3"},
    "predictive-onoff": {"model": "thesis-g4", "horizon": 4, "method": "enumerate"},
    "relay": {"band": 1.0},
}
ONOFF_KINDS = ("predictive-onoff", "relay")
PLANT_DEFAULTS: dict[str, dict[str, Any]] = {
    "rig": {"load_kg": 0.0, "Ts": 0.1},
    "model": {"model": "thesis-g3"},
}
REFERENCE_DEFAULTS: dict[str, dict[str, Any]] = {
    "sine": {"offset": None, "amplitude": 25.0, "frequency": 0.2, "phase": 0.0},
    "rectangle": {}, "step": {}, "staircase": {}, "prbs": {}, "constant": {}, "csv": {},
}
#: thesis sine offsets [mm]: 95 mm without load, 75 mm under load (SPEC section 9)
OFFSET_NO_LOAD, OFFSET_LOADED = 95.0, 75.0


# -- configurations --------------------------------------------------------------------------
def default_config() -> dict[str, Any]:
    """The base configuration: thesis MPC on the virtual rig, thesis sine, 30 s, seed 0."""
    return {"controller": {"kind": "mpc"}, "plant": {"kind": "rig"},
            "reference": {"kind": "sine"}, "duration": 30.0, "seed": 0}


def _axis_path(name: str) -> tuple[str | None, str]:
    if name in ALIASES:
        return ALIASES[name]
    if "." in name:
        section, key = name.split(".", 1)
        if section in SECTIONS and key:
            return section, key
    raise ValueError(f"unknown sweep axis {name!r}: use one of {sorted(ALIASES)} or a dotted "
                     f"path such as 'controller.du_max', 'plant.noise_std', "
                     f"'reference.amplitude'")


def grid(base: Mapping[str, Any] | None = None, **axes: Any) -> list[dict[str, Any]]:
    """Cartesian product of ``axes`` over ``base``: one configuration per grid point.

    Parameters
    ----------
    base : dict, optional
        Configuration every point starts from (default :func:`default_config`).
    **axes : sequence or scalar
        Axis name -> values. Names are the short aliases of :data:`ALIASES` (``Hp``, ``R``,
        ``load`` [kg], ``frequency`` [Hz], ``controller`` (kind), ``seed`` ...) or dotted
        paths (``controller.du_max``). A scalar (or a string) is a one-value axis.

    Returns
    -------
    list of dict
        ``prod(len(values))`` configurations; the last axis varies fastest. A kind axis
        (``controller``, ``plant``, ``reference``) starts its section afresh, so parameters of
        the base's kind do not leak into another kind.

    Examples
    --------
    >>> len(grid(Hp=[4, 5, 6], R=[0.01, 0.1, 1.0], load=[0.0, 3.5]))
    18
    """
    base_cfg = default_config() if base is None else copy.deepcopy(dict(base))
    names = list(axes)
    paths = {name: _axis_path(name) for name in names}
    # kinds are applied first at every point so that they start their section afresh
    apply_order = sorted(range(len(names)), key=lambda i: paths[names[i]][1] != "kind")
    values = []
    for n in names:
        v = axes[n]
        if isinstance(v, (str, bytes)) or not isinstance(v, Iterable):
            v = [v]
        v = list(v)
        if not v:
            raise ValueError(f"sweep axis {n!r} has no values")
        values.append(v)
    out = []
    for point in itertools.product(*values):
        cfg = copy.deepcopy(base_cfg)
        for i in apply_order:
            section, key = paths[names[i]]
            v = copy.deepcopy(point[i])
            if section is None:
                cfg[key] = v
                continue
            sec = dict(cfg.get(section) or {})
            if key == "kind" and sec.get("kind") != v:
                sec = {}
            sec[key] = v
            cfg[section] = sec
        out.append(cfg)
    return out


def normalize(config: Mapping[str, Any]) -> dict[str, Any]:
    """A complete copy of ``config``: kinds and thesis defaults filled in, keys checked.

    The sine offset ``None`` becomes 95 mm without load and 75 mm under load; the rig's valves
    default to ``"onoff"`` for the On/Off controllers, else ``"proportional"``.
    """
    if not isinstance(config, Mapping):
        raise ValueError(f"a configuration must be a dict, got {type(config).__name__}")
    unknown = set(config) - set(SECTIONS) - set(TOP_LEVEL)
    if unknown:
        raise ValueError(f"unknown configuration keys {sorted(unknown)}; allowed: "
                         f"{list(SECTIONS) + list(TOP_LEVEL)}")
    cfg: dict[str, Any] = {}
    for section, table, default_kind in (("controller", CONTROLLER_DEFAULTS, "mpc"),
                                         ("plant", PLANT_DEFAULTS, "rig"),
                                         ("reference", REFERENCE_DEFAULTS, "sine")):
        sec = config.get(section) or {}
        if not isinstance(sec, Mapping):
            raise ValueError(f"{section} must be a dict with a 'kind', got {sec!r}")
        kind = sec.get("kind", default_kind)
        if kind not in table:
            raise ValueError(f"{section} kind must be one of {sorted(table)}, got {kind!r}")
        cfg[section] = {"kind": kind, **table[kind],
                        **{k: copy.deepcopy(v) for k, v in sec.items() if k != "kind"}}
    plant, ctrl, ref = cfg["plant"], cfg["controller"], cfg["reference"]
    if plant["kind"] == "rig":
        plant.setdefault("valves", "onoff" if ctrl["kind"] in ONOFF_KINDS else "proportional")
    if ref["kind"] == "sine" and ref.get("offset") is None:
        loaded = float(plant.get("load_kg", 0.0) or 0.0) > 0.0
        ref["offset"] = OFFSET_LOADED if loaded else OFFSET_NO_LOAD
    cfg["duration"] = config.get("duration", 30.0)
    cfg["seed"] = config.get("seed", 0)
    cfg["skip"] = config.get("skip", 0.0)
    if "label" in config:
        cfg["label"] = config["label"]
    seed = cfg["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return cfg


def _model(name: Any) -> Any:
    from . import catalog

    if not isinstance(name, str):
        raise ValueError(f"model must be a catalogue name (see `mpc-muscle models`), got "
                         f"{name!r}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unstable catalogue models warn on load
        return catalog.load(name)


def _build_plant(p: dict[str, Any], seed: int) -> Any:
    from .rig import ModelPlant, VirtualRig

    kw = {k: v for k, v in p.items() if k != "kind"}
    if p["kind"] == "rig":
        return VirtualRig(**kw, seed=seed)
    return ModelPlant(_model(kw.pop("model")), **kw, seed=seed)


def _build_controller(c: dict[str, Any], Ts: float) -> Any:
    from .controllers import (
        MPC,
        MRAC,
        PI,
        AdaptiveMPC,
        OneCoincidentMPC,
        PredictiveOnOff,
        RelayOnOff,
    )

    kind = c["kind"]
    kw = {k: v for k, v in c.items() if k != "kind"}
    if kind == "pi":
        return PI(**{"Ts": Ts, **kw})
    if kind == "relay":
        band = kw.pop("band", 1.0)
        return RelayOnOff(tuple(band) if isinstance(band, list) else band, **{"Ts": Ts, **kw})
    cls = {"mpc": MPC, "ampc": AdaptiveMPC, "one-point": OneCoincidentMPC, "mrac": MRAC,
           "predictive-onoff": PredictiveOnOff}[kind]
    model = _model(kw.pop("model"))
    return cls(model, **kw)


def _build_reference(r: dict[str, Any]) -> Any:
    from . import references as refs

    kind = r["kind"]
    kw = {k: v for k, v in r.items() if k != "kind"}
    if kind == "csv":
        if "path" not in kw:
            raise ValueError("reference kind 'csv' needs a 'path'")
        return refs.Samples.from_csv(kw.pop("path"), **kw)
    if kind == "staircase" and "levels" in kw:
        kw["levels"] = tuple(kw["levels"])
    cls = {"sine": refs.Sine, "rectangle": refs.Rectangle, "step": refs.Step,
           "staircase": refs.Staircase, "prbs": refs.PRBSReference,
           "constant": refs.Constant}[kind]
    return cls(**kw)


def build(config: Mapping[str, Any]) -> tuple[Any, Any, Any, float, int]:
    """Objects of one configuration: ``(plant, controller, reference, duration [s], seed)``.

    Controller kinds: ``mpc`` (:class:`~mpc_muscle.MPC`), ``ampc``
    (:class:`~mpc_muscle.AdaptiveMPC`), ``one-point`` (:class:`~mpc_muscle.OneCoincidentMPC`),
    ``pi``, ``mrac``, ``predictive-onoff``, ``relay``; other keys are the constructor's
    keywords, ``model`` a catalogue name, and PI / relay take the plant's ``Ts`` unless given.
    Plant kinds: ``rig`` (:class:`~mpc_muscle.VirtualRig` keywords) and ``model``
    (:class:`~mpc_muscle.ModelPlant` of a catalogue ``model``). Reference kinds: ``sine``,
    ``rectangle``, ``step``, ``staircase``, ``prbs``, ``constant`` (the
    :mod:`~mpc_muscle.references` classes' keywords) and ``csv`` (``path``, ``time``,
    ``column``).
    """
    cfg = normalize(config)
    plant = _build_plant(cfg["plant"], cfg["seed"])
    controller = _build_controller(cfg["controller"], float(plant.Ts))
    reference = _build_reference(cfg["reference"])
    return plant, controller, reference, float(cfg["duration"]), int(cfg["seed"])


def _flatten(cfg: Mapping[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {}
    for section in SECTIONS:
        sec = cfg.get(section)
        if isinstance(sec, Mapping):
            for k, v in sec.items():
                row[f"{section}.{k}"] = v
        elif sec is not None:
            row[section] = sec
    for k, v in cfg.items():
        if k not in SECTIONS:
            row[k] = v
    return row


def _one_line(exc: BaseException) -> str:
    msg = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def run_one(config: Mapping[str, Any]) -> dict[str, Any]:
    """Build and simulate one configuration; never raises for a failing configuration.

    Returns
    -------
    dict
        The normalised configuration flattened (``controller.Hp``, ``plant.load_kg``, ...),
        ``status`` (``"ok"`` or ``"error"``), the metrics over ``t >= skip`` (missing on
        error), ``wall_time`` [s] (build + simulation + metrics) and ``error`` (one line,
        ``"Type: message"``; ``None`` when ok).
    """
    from .sim import simulate

    t0 = time.perf_counter()
    try:
        cfg = normalize(config)
    except Exception as exc:  # recorded, the sweep goes on
        raw = config if isinstance(config, Mapping) else {"config": repr(config)}
        return {**_flatten(raw), "status": "error", "wall_time": time.perf_counter() - t0,
                "error": _one_line(exc)}
    row = _flatten(cfg)
    try:
        plant, controller, reference, duration, seed = build(cfg)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run = simulate(plant, controller, reference, duration, seed=seed)
        metrics = run.metrics(skip=float(cfg["skip"]))
    except Exception as exc:  # recorded, the sweep goes on
        return {**row, "status": "error", "wall_time": time.perf_counter() - t0,
                "error": _one_line(exc)}
    return {**row, "status": "ok", **metrics, "wall_time": time.perf_counter() - t0,
            "error": None}


# -- running ----------------------------------------------------------------------------------
class _Progress:
    """A minimal progress bar on stderr (redrawn in place on a terminal, else every 10 %)."""

    def __init__(self, total: int, enabled: bool, stream: TextIO | None = None,
                 label: str = "sweep") -> None:
        self.total, self.enabled, self.label = total, enabled and total > 0, label
        self.stream = stream if stream is not None else sys.stderr
        self.done = self.failed = 0
        self.t0 = time.perf_counter()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_decile = -1
        if self.enabled:
            self._draw()

    def update(self, ok: bool) -> None:
        self.done += 1
        self.failed += 0 if ok else 1
        if self.enabled:
            self._draw()

    def _draw(self) -> None:
        frac = self.done / self.total
        decile = int(frac * 10)
        if not self.tty and decile == self._last_decile and self.done < self.total:
            return
        self._last_decile = decile
        width = 30
        fill = int(round(frac * width))
        el = time.perf_counter() - self.t0
        eta = el / self.done * (self.total - self.done) if self.done else math.nan
        fail = f", {self.failed} failed" if self.failed else ""
        text = (f"{self.label} [{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total}"
                f"{fail}  {el:5.1f} s" + (f", eta {eta:5.1f} s" if self.done < self.total
                                          and self.done else ""))
        self.stream.write(("\r" + text) if self.tty else (text + "\n"))
        if self.tty and self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _infra_error(config: Any, exc: BaseException, where: str) -> dict[str, Any]:
    raw = config if isinstance(config, Mapping) else {}
    return {**_flatten(raw), "status": "error", "wall_time": math.nan,
            "error": f"{where}: {_one_line(exc)}"}


def run_sweep(configs: Sequence[Mapping[str, Any]], *, jobs: int | None = None,
              dask: Any = None, progress: bool = True, out: str | os.PathLike[str] | None = None,
              ) -> list[dict[str, Any]]:
    """Run every configuration; rows come back in the order of ``configs``.

    Parameters
    ----------
    configs : sequence of dict
        Plain-data configurations (see the module docstring and :func:`grid`).
    jobs : int, optional
        Local worker processes (default: the number of cores); 1 runs serially in this
        process. Ignored when ``dask`` is given. Workers are started with the ``spawn``
        method, so no state of this process (e.g. :func:`mpc_muscle.catalog.add_path`) is
        inherited: use ``$MPC_MUSCLE_MODELS`` for extra catalogue folders.
    dask : str or distributed.Client, optional
        Scheduler address (``"tcp://127.0.0.1:8786"``) or a client: run on that Dask cluster
        (needs the ``dist`` extra; the workers need ``mpc_muscle`` installed).
    progress : bool
        Progress bar on stderr.
    out : path, optional
        Write the rows as one tidy CSV (atomically), see :func:`write_csv`.

    Returns
    -------
    list of dict
        One row per configuration (see :func:`run_one`). A configuration that fails, or whose
        worker dies, gives a row with ``status == "error"``; the others still run.
    """
    configs = list(configs)
    n = len(configs)
    bar = _Progress(n, progress)
    rows: list[dict[str, Any] | None] = [None] * n
    if dask is not None:
        _run_dask(configs, dask, rows, bar)
    else:
        nj = _cores() if jobs is None else int(jobs)
        if nj < 1:
            raise ValueError(f"jobs must be >= 1, got {jobs!r}")
        nj = min(nj, n)
        if nj <= 1:
            for i, cfg in enumerate(configs):
                rows[i] = run_one(cfg)
                bar.update(rows[i]["status"] == "ok")  # type: ignore[index]
        else:
            _run_processes(configs, nj, rows, bar)
    done = [r if r is not None else _infra_error(c, RuntimeError("no result"), "sweep")
            for r, c in zip(rows, configs)]
    done = [{"index": i, **r} for i, r in enumerate(done)]
    if out is not None:
        write_csv(out, done)
    return done


def _run_processes(configs: list[Mapping[str, Any]], jobs: int,
                   rows: list[dict[str, Any] | None], bar: _Progress) -> None:
    ctx = multiprocessing.get_context("spawn")
    ex = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx)
    try:
        futs = {ex.submit(run_one, dict(cfg)): i for i, cfg in enumerate(configs)}
        for fut in as_completed(futs):
            i = futs[fut]
            try:
                rows[i] = fut.result()
            except Exception as exc:  # a worker died (BrokenProcessPool) or did not pickle
                rows[i] = _infra_error(configs[i], exc, "worker")
            bar.update(rows[i]["status"] == "ok")  # type: ignore[index]
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def _run_dask(configs: list[Mapping[str, Any]], dask: Any,
              rows: list[dict[str, Any] | None], bar: _Progress) -> None:
    try:
        import distributed
    except ImportError:  # pragma: no cover - depends on the environment
        raise ValueError("--dask needs dask.distributed: pip install 'mpc-muscle[dist]'"
                         ) from None
    own = not isinstance(dask, distributed.Client)
    client = distributed.Client(dask) if own else dask
    try:
        futs = client.map(run_one, [dict(c) for c in configs], pure=False)
        index = {f.key: i for i, f in enumerate(futs)}
        for fut in distributed.as_completed(futs):
            i = index[fut.key]
            try:
                rows[i] = fut.result()
            except Exception as exc:  # a worker died or the task could not run
                rows[i] = _infra_error(configs[i], exc, "dask")
            bar.update(rows[i]["status"] == "ok")  # type: ignore[index]
    finally:
        if own:
            client.close()


# -- tidy CSV ---------------------------------------------------------------------------------
def _columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    head = ["index"]
    cfg_cols: list[str] = []
    other: list[str] = []
    tail = ["status", *METRIC_COLUMNS, "wall_time", "error"]
    for r in rows:
        for k in r:
            if k in head or k in tail or k in cfg_cols or k in other:
                continue
            (cfg_cols if ("." in k or k in TOP_LEVEL) else other).append(k)
    rank = {s: i for i, s in enumerate(SECTIONS)}
    cfg_cols.sort(key=lambda c: rank.get(c.split(".", 1)[0], len(SECTIONS)))  # stable
    present = {k for r in rows for k in r}
    return [c for c in head + cfg_cols + other + tail if c in present]


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v)
    if hasattr(v, "item") and not isinstance(v, str):  # numpy scalars
        return _cell(v.item())
    return str(v)


_INT = re.compile(r"[+-]?\d+")


def _parse(s: str) -> Any:
    if s == "":
        return None
    if s in ("True", "False"):
        return s == "True"
    if _INT.fullmatch(s):
        return int(s)
    try:
        return float(s)
    except ValueError:
        pass
    if s[:1] in "[{":
        try:
            return json.loads(s)
        except ValueError:
            pass
    return s


def to_csv_text(rows: Sequence[Mapping[str, Any]]) -> str:
    """Rows as tidy CSV text: one row per configuration, the union of columns (blank = none).

    Floats are written with ``repr`` (exact round trip), lists as JSON, ``None`` as blank.
    """
    cols = _columns(rows)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in cols])
    return buf.getvalue()


def write_csv(path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write :func:`to_csv_text` to ``path`` atomically; returns the path."""
    return atomic_write_text(path, to_csv_text(rows))


def read_csv(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Rows of a CSV written by :func:`write_csv` (blank cells -> ``None``, numbers parsed)."""
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        head = next(reader)
        return [{k: _parse(v) for k, v in zip(head, line)} for line in reader if line]


# -- command line -------------------------------------------------------------------------
#: the ``mpc-muscle sweep`` default: an MPC design sweep (Hp x R) with and without 3.5 kg
DEFAULT_GRID = ("Hp=4,5,6", "R=0.01,0.1,1", "load=0,3.5")


def _split_top(s: str) -> list[str]:
    parts, depth, cur = [], 0, ""
    for ch in s:
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    parts.append(cur)
    return [p.strip() for p in parts]


def _value(s: str) -> Any:
    low = s.lower()
    if low in ("none", "null"):
        return None
    if low in ("true", "false"):
        return low == "true"
    if _INT.fullmatch(s):
        return int(s)
    try:
        return float(s)
    except ValueError:
        pass
    if s.startswith("["):
        try:
            return json.loads(s)
        except ValueError:
            raise ValueError(f"bad list value {s!r} (write it as JSON, e.g. [1,1,2])") from None
    return s


def parse_grid(specs: Sequence[str]) -> dict[str, list[Any]]:
    """``["Hp=4,5,6", "R=0.01,0.1"]`` -> ``{"Hp": [4, 5, 6], "R": [0.01, 0.1]}``.

    Values are ints, floats, ``true``/``false``, ``none``, JSON lists (``Q=[1,1,2],[1,1,1]``)
    or strings; the names are checked against :data:`ALIASES` / dotted paths.
    """
    axes: dict[str, list[Any]] = {}
    for spec in specs:
        name, sep, vals = spec.partition("=")
        name = name.strip()
        if not sep or not name or not vals.strip():
            raise ValueError(f"bad --grid item {spec!r}: write NAME=V1,V2,... "
                             f"(e.g. Hp=4,5,6)")
        _axis_path(name)
        if name in axes:
            raise ValueError(f"--grid axis {name!r} given twice")
        axes[name] = [_value(v) for v in _split_top(vals)]
    return axes


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``sweep`` options to ``parser`` (the CLI's sub-parser)."""
    parser.add_argument("--grid", nargs="+", metavar="NAME=V1,V2", default=None,
                        help="sweep axes, e.g. Hp=4,5,6 R=0.01,0.1,1 load=0,3.5 (the default); "
                        "names: " + ", ".join(sorted(ALIASES)) + ", or dotted paths "
                        "such as controller.du_max; a one-value axis sets a parameter "
                        "(controller=ampc)")
    parser.add_argument("--duration", type=float, default=30.0,
                        help="simulated time per configuration [s] (default 30)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of every configuration unless 'seed' is an axis (default 0)")
    parser.add_argument("--skip", type=float, default=0.0,
                        help="start of the metrics window [s] (default 0)")
    parser.add_argument("--jobs", type=int, default=None,
                        help="local worker processes (default: number of cores; 1 = serial)")
    parser.add_argument("--dask", metavar="ADDRESS", default=None,
                        help="run on the Dask scheduler at ADDRESS, e.g. tcp://127.0.0.1:8786 "
                        "(needs the 'dist' extra)")
    parser.add_argument("--out", default=None,
                        help="tidy CSV of the results: a .csv path, or a folder (writes "
                        "sweep.csv there)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _out_path(out: str) -> Path:
    p = Path(out)
    return p if p.suffix.lower() == ".csv" else p / "sweep.csv"


def _summary(rows: Sequence[Mapping[str, Any]]) -> str:
    cfg_cols = [c for c in _columns(rows) if "." in c or c in ("duration", "seed", "skip")]
    varying = [c for c in cfg_cols if len({_cell(r.get(c)) for r in rows}) > 1]
    cols = ["index", *varying, "status", "mean_abs_error", "max_abs_error", "rms_error"]
    names = {"mean_abs_error": "mean|e| [mm]", "max_abs_error": "max|e| [mm]",
             "rms_error": "rms [mm]"}
    table = [[names.get(c, c.split(".")[-1]) for c in cols]]
    for r in rows:
        line = []
        for c in cols:
            v = r.get(c)
            line.append(f"{v:.3f}" if isinstance(v, float) and c in names else _cell(v))
        table.append(line)
    widths = [max(len(t[i]) for t in table) for i in range(len(cols))]
    text = ["  ".join(v.rjust(w) for v, w in zip(t, widths)) for t in table]
    text.insert(1, "-" * len(text[0]))
    failed = [r for r in rows if r.get("status") != "ok"]
    for r in failed:
        text.append(f"#{r.get('index')}: {r.get('error')}")
    return "\n".join(text)


def run_from_args(args: argparse.Namespace) -> int:
    """Run ``mpc-muscle sweep`` from parsed :func:`add_arguments` options; returns 0.

    Prints one line per configuration (the varying parameters, status, mean / max / RMS
    error) and the failures; bad options raise ``ValueError`` (one line for the CLI).
    """
    axes = parse_grid(args.grid if args.grid else DEFAULT_GRID)
    base = default_config()
    base.update(duration=float(args.duration), seed=int(args.seed), skip=float(args.skip))
    configs = grid(base, **axes)
    out = _out_path(args.out) if args.out else None
    rows = run_sweep(configs, jobs=args.jobs, dask=args.dask, progress=not args.no_progress,
                     out=out)
    print(_summary(rows))
    n_bad = sum(r["status"] != "ok" for r in rows)
    print(f"{len(rows)} configurations, {n_bad} failed" + (f"; wrote {out}" if out else ""))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry point (``python -m mpc_muscle.sweep``), same options as the CLI."""
    parser = argparse.ArgumentParser(prog="mpc-muscle sweep",
                                     description="Run a grid of closed-loop configurations.")
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run_from_args(args)
    except (ValueError, OSError) as exc:
        sys.stderr.write(f"mpc-muscle sweep: error: {exc}\n")
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
