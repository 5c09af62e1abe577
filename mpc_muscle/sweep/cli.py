"""``mpc-muscle sweep``: options, the run and its summary table."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .config import ALIASES, default_config, grid, parse_grid
from .executors import DEFAULT_TIMEOUT, run_sweep
from .tidy import cell, columns

__all__ = ["DEFAULT_GRID", "add_arguments", "main", "run_from_args"]

#: the ``mpc-muscle sweep`` default: an MPC design sweep (Hp x R) with and without 3.5 kg
DEFAULT_GRID = ("Hp=4,5,6", "R=0.01,0.1,1", "load=0,3.5")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``sweep`` options to ``parser`` (the CLI's sub-parser)."""
    parser.add_argument("--grid", nargs="+", metavar="NAME=V1,V2", default=None,
                        help="sweep axes, e.g. Hp=4,5,6 R=0.01,0.1,1 load=0,3.5 (the default); "
                        "names: " + ", ".join(sorted(ALIASES)) + ", or dotted paths "
                        "such as controller.du_max; a one-value axis sets a parameter "
                        "(controller=ampc); controller takes the configuration names of "
                        "compare and simulate (PI, MPC, AMPC, MPC-1pt, OnOff-pred ...) or a "
                        "kind (pi, mpc ...)")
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
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT,
                        help="wall-time limit of one configuration [s] (default "
                        f"{DEFAULT_TIMEOUT:g}); a configuration past it is stopped and "
                        "recorded as an error")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _out_path(out: str) -> Path:
    p = Path(out)
    return p if p.suffix.lower() == ".csv" else p / "sweep.csv"


def _summary(rows: Sequence[Mapping[str, Any]]) -> str:
    cfg_cols = [c for c in columns(rows) if "." in c or c in ("duration", "seed", "skip")]
    varying = [c for c in cfg_cols if len({cell(r.get(c)) for r in rows}) > 1]
    cols = ["index", *varying, "status", "mean_abs_error", "max_abs_error", "rms_error"]
    names = {"mean_abs_error": "mean|e| [mm]", "max_abs_error": "max|e| [mm]",
             "rms_error": "rms [mm]"}
    table = [[names.get(c, c.split(".")[-1]) for c in cols]]
    for r in rows:
        line = []
        for c in cols:
            v = r.get(c)
            line.append(f"{v:.3f}" if isinstance(v, float) and c in names else cell(v))
        table.append(line)
    widths = [max(len(t[i]) for t in table) for i in range(len(cols))]
    text = ["  ".join(v.rjust(w) for v, w in zip(t, widths)) for t in table]
    text.insert(1, "-" * len(text[0]))
    failed = [r for r in rows if r.get("status") != "ok"]
    for r in failed:
        text.append(f"#{r.get('index')}: {r.get('error')}")
    return "\n".join(text)


def run_from_args(args: argparse.Namespace) -> int:
    """Run ``mpc-muscle sweep`` from parsed :func:`add_arguments` options.

    Returns 0 when every configuration ran, 1 when any failed (the CSV is written either way).

    Prints one line per configuration (the varying parameters, status, mean / max / RMS
    error) and the failures; bad options raise ``ValueError`` (one line for the CLI).
    """
    axes = parse_grid(args.grid if args.grid else DEFAULT_GRID)
    base = default_config()
    base.update(duration=float(args.duration), seed=int(args.seed), skip=float(args.skip))
    configs = grid(base, **axes)
    out = _out_path(args.out) if args.out else None
    rows = run_sweep(configs, jobs=args.jobs, dask=args.dask, progress=not args.no_progress,
                     out=out, timeout=getattr(args, "timeout", DEFAULT_TIMEOUT))
    print(_summary(rows))
    n_bad = sum(r["status"] != "ok" for r in rows)
    print(f"{len(rows)} configurations, {n_bad} failed" + (f"; wrote {out}" if out else ""))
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
