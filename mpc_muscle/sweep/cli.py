"""``mpc-muscle sweep``: options, the run and its summary table."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .._validate import long_duration
from ..configs import suggestions as controller_suggestions
from ..exceptions import MpcMuscleWarning
from ..metrics import metric, metric_keys
from .checks import Checker
from .config import ALIASES, default_config
from .executors import DEFAULT_TIMEOUT, resumed_rows, run_sweep
from .grid import MAX_RUNS, Grid, parse_grid
from .tidy import PARTIAL_SUFFIX, cell, columns

__all__ = ["DEFAULT_GRID", "add_arguments", "main", "run_from_args"]

#: the ``mpc-muscle sweep`` default: an MPC design sweep (Hp x R) with and without 3.5 kg
DEFAULT_GRID = ("Hp=4,5,6", "R=0.01,0.1,1", "load=0,3.5")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``sweep`` options to ``parser`` (the CLI's sub-parser)."""
    parser.add_argument("--grid", nargs="+", metavar="NAME=V1,V2", default=None,
                        help="sweep axes, e.g. Hp=4,5 load=0,3.5: every combination of the values "
                        "runs (a Cartesian product), each axis applied to every configuration "
                        "(so an axis such as Hp needs a controller that has it: sweep "
                        "controllers with different settings separately); the controller is "
                        "MPC unless an axis says otherwise; without --grid: Hp=4,5,6 "
                        "R=0.01,0.1,1 load=0,3.5; with it, only the axes given vary; "
                        "names: " + ", ".join(sorted(ALIASES)) + ", or dotted paths "
                        "such as controller.du_max; a one-value axis sets a parameter "
                        "(controller=ampc); controller takes the configuration names of "
                        "compare and simulate (PI, MPC, AMPC, MPC-1pt, OnOff-pred ...) or a "
                        "kind (pi, mpc ...); every configuration is checked (types and "
                        "ranges, nothing built) before any runs, and a bad value is a usage "
                        "error (exit 2); each is built and run in a worker, under --timeout")
    parser.add_argument("--duration", type=float, default=30.0,
                        help="simulated time per configuration [s] (default 30)")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of every configuration unless 'seed' is an axis (default 1, "
                        "as compare and simulate)")
    parser.add_argument("--skip", type=float, default=None,
                        help="start-up left out of the metrics [s] unless 'skip' is an axis "
                        "(default min(5, duration / 2), as compare and simulate)")
    parser.add_argument("--jobs", type=int, default=None,
                        help="local worker processes (default: number of cores; 1 = serial)")
    parser.add_argument("--dask", metavar="ADDRESS", default=None,
                        help="run on the Dask scheduler at ADDRESS, e.g. tcp://127.0.0.1:8786 "
                        "(needs the 'dist' extra)")
    parser.add_argument("--out", default=None,
                        help="tidy CSV of the results: a .csv path, or a folder (writes "
                        "sweep.csv there); without it no file is written, only the table "
                        "printed")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT,
                        help="wall-time limit of one configuration [s] (default "
                        f"{DEFAULT_TIMEOUT:g}); a configuration past it is stopped and "
                        "recorded as an error")
    parser.add_argument("--max-runs", type=int, default=MAX_RUNS, metavar="N",
                        help=f"refuse a grid of more than N configurations (default "
                        f"{MAX_RUNS:,}; 0: no limit)")
    parser.add_argument("--resume", metavar="PATH", default=None,
                        help="finish an interrupted sweep: keep the rows of its partial file "
                        "PATH (OUT.partial.jsonl), run the configurations missing from it and "
                        "write the CSV (default --out: OUT); give the interrupted sweep's "
                        "--grid and options")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _out_path(out: str) -> Path:
    p = Path(out)
    return p if p.suffix.lower() == ".csv" else p / "sweep.csv"


#: columns every row of the printed table shows, whatever varies
_SHOWN = {"controller.name": "controller", "plant.load_kg": "load [kg]"}
#: ... and the tracking errors (:data:`mpc_muscle.metrics.METRICS`)
_METRICS = {k: metric(k).header for k in metric_keys("error")}


def _shown(r: Mapping[str, Any], c: str) -> str:
    v = r.get(c)
    if c == "controller.name" and v is None:
        v = r.get("controller.kind")             # a row of a configuration never normalised
    if v is None and c in _SHOWN:
        return "-"                               # e.g. the load of a model plant
    if isinstance(v, float) and c in _METRICS:
        return f"{v:.3f}"
    return f"{v:g}" if isinstance(v, float) and c in _SHOWN else cell(v)


def _header(rows: Sequence[Mapping[str, Any]]) -> str:
    """Return the line above the table: duration, metrics window and seed (when common)."""
    parts = []
    for key, text in (("duration", "{:g} s per configuration"),
                      ("skip", "metrics from t = {:g} s"), ("seed", "seed {}")):
        vals = {cell(r.get(key)) for r in rows}
        one = rows[0].get(key) if rows else None
        if len(vals) == 1 and isinstance(one, (int, float)):
            parts.append(text.format(one))
        elif len(vals) > 1:
            parts.append(f"{key}: see the column")
    return "sweep: " + ", ".join(parts) if parts else "sweep"


def _summary(rows: Sequence[Mapping[str, Any]]) -> str:
    cfg_cols = [c for c in columns(rows) if "." in c or c in ("duration", "seed", "skip")]
    varying = [c for c in cfg_cols if c not in _SHOWN and c != "controller.kind"
               and len({cell(r.get(c)) for r in rows}) > 1]
    cols = ["index", *_SHOWN, *varying, "status", *_METRICS]
    table = [[{**_SHOWN, **_METRICS}.get(c, c.split(".")[-1]) for c in cols]]
    table += [[_shown(r, c) for c in cols] for r in rows]
    widths = [max(len(t[i]) for t in table) for i in range(len(cols))]
    text = ["  ".join(v.rjust(w) for v, w in zip(t, widths, strict=True)) for t in table]
    text.insert(1, "-" * len(text[0]))
    text.insert(0, _header(rows))
    failed = [r for r in rows if r.get("status") != "ok"]
    for r in failed:
        text.append(f"#{r.get('index')}: {r.get('error')}")
    return "\n".join(text)


def _checked(configs: Grid) -> None:
    """Check every configuration (:class:`~.checks.Checker`, building nothing) before any runs.

    ``ValueError`` (a usage error) naming each distinct problem, the grid point of its first
    configuration and how many more have it; nothing has run then. Warns once per distinct
    duration above an hour of simulated time (milliseconds?).
    """
    bad: dict[str, list[int]] = {}
    checker = Checker()
    long: dict[str, None] = {}
    for i, c in enumerate(configs):
        try:
            cfg = checker(c)
        except ValueError as exc:
            msg = " ".join(str(exc).split()) or type(exc).__name__
            name = (c.get("controller") or {}).get("kind")
            near = controller_suggestions(name) if msg.startswith("unknown controller") else []
            if near:  # the suggestion instead of the list of every name
                msg = f"unknown controller {name!r}; did you mean {' or '.join(near[:2])}?"
            bad.setdefault(msg, []).append(i)
            continue
        text = long_duration(float(cfg["duration"]), float(cfg["plant"].get("Ts") or 0.1))
        if text:
            long.setdefault(text)
    if bad:
        parts = [f"{configs.point(idx[0]) or f'#{idx[0]}'}"
                 f"{f' (and {len(idx) - 1} more)' if len(idx) > 1 else ''}: {msg}"
                 for msg, idx in bad.items()]
        raise ValueError(f"bad sweep value, nothing was run: {'; '.join(parts)}")
    for text in long:
        warnings.warn(text, MpcMuscleWarning, stacklevel=2)


def _grid_of(args: argparse.Namespace) -> Grid:
    """Return the sweep's grid from the options: ``--grid`` axes over the defaults and options.

    Without ``--skip`` (or a ``skip`` axis) the metrics window is each point's default,
    ``min(5, duration / 2)`` (``skip = None``, :func:`~.config.normalize`).
    """
    axes = parse_grid(args.grid if args.grid else DEFAULT_GRID)
    base = default_config()
    base.update(duration=float(args.duration), seed=1 if args.seed is None else int(args.seed),
                skip=None if args.skip is None else float(args.skip))
    return Grid(base, **axes)


def run_from_args(args: argparse.Namespace) -> int:
    """Run ``mpc-muscle sweep`` from parsed :func:`add_arguments` options.

    Returns 0 when every configuration ran, 1 when any failed (the CSV is written either way).
    Every configuration is checked first, cheaply (nothing is built: :mod:`~.checks`): a bad
    value raises ``ValueError`` (one line for the CLI, exit 2) before any runs, and so does a
    grid of more than ``--max-runs`` points. Seed and metrics window default to those of
    ``compare`` and ``simulate``: seed 1, ``skip = min(5, duration / 2)`` [s] of each
    configuration. ``--resume PATH`` keeps the rows of an interrupted sweep's partial file
    (the same options) and runs the rest.

    Prints a line with the duration, metrics window and seed, one line per configuration (the
    controller, load, varying parameters, status, mean / max / RMS error) and the failures.
    """
    configs = _grid_of(args)
    max_runs = getattr(args, "max_runs", MAX_RUNS) or None
    if max_runs is not None and len(configs) > max_runs:
        raise ValueError(f"the grid has {len(configs):,} configurations, more than the limit "
                         f"of {max_runs:,}: give --max-runs {len(configs)} (or 0: no limit) "
                         f"to run it")
    _checked(configs)
    resume = getattr(args, "resume", None)
    out = _out_path(args.out) if args.out else None
    n_prior = 0
    if resume:
        n_prior = len(resumed_rows(resume, configs))   # checked before anything runs
        if out is None and str(resume).endswith(PARTIAL_SUFFIX):
            out = Path(str(resume)[: -len(PARTIAL_SUFFIX)])
    rows = run_sweep(configs, jobs=args.jobs, dask=args.dask, progress=not args.no_progress,
                     out=out, timeout=getattr(args, "timeout", DEFAULT_TIMEOUT),
                     resume=resume, max_runs=max_runs)
    print(_summary(rows))
    n_bad = sum(r["status"] != "ok" for r in rows)
    resumed = f" ({len(rows) - n_prior} run, {n_prior} resumed)" if resume else ""
    print(f"{len(rows)} configurations, {n_bad} failed{resumed}; "
          + (f"wrote {out}" if out else "no CSV written (--out FILE.csv or DIR writes one)"))
    return 1 if n_bad else 0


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
