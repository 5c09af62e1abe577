"""Parameter sweeps: a grid of closed-loop configurations run in parallel (SPEC section 9).

* :mod:`~.config` -- configurations as plain data: :func:`normalize`, :func:`build`, the
  axis :data:`ALIASES` and thesis defaults; :mod:`~.grid` -- :class:`Grid` (points made on
  demand), :func:`grid`, :func:`parse_grid`, the size limit :data:`MAX_RUNS`;
  :mod:`~.checks` -- the cheap checks before a sweep runs.
* :mod:`~.executors` -- :func:`run_one`, :func:`run_sweep`: serial, persistent local worker
  processes or a Dask cluster; per-configuration timeout, retry of a dead worker's work,
  rows kept as they finish.
* :mod:`~.tidy` -- the tidy CSV (:func:`write_csv`, :func:`read_csv`).
* :mod:`~.cli` -- ``mpc-muscle sweep``.

Each configuration carries its seed, and a result depends on the configuration only, never on
the worker that ran it; only the timing columns (:data:`TIMING_COLUMNS`) vary between runs.
"""

from .checks import check
from .cli import DEFAULT_GRID, add_arguments, main, run_from_args
from .config import (
    ALIASES,
    CONTROLLER_DEFAULTS,
    METRIC_COLUMNS,
    TIMING_COLUMNS,
    build,
    default_config,
    flatten,
    normalize,
)
from .executors import DEFAULT_TIMEOUT, SweepInterrupted, resumed_rows, run_one, run_sweep
from .grid import MAX_RUNS, Grid, grid, parse_grid
from .tidy import read_csv, read_partial, to_csv_text, write_csv

__all__ = ["ALIASES", "CONTROLLER_DEFAULTS", "DEFAULT_GRID", "DEFAULT_TIMEOUT", "MAX_RUNS",
           "METRIC_COLUMNS", "TIMING_COLUMNS", "Grid", "SweepInterrupted", "add_arguments", "build",
           "check",
           "default_config", "flatten", "grid", "main", "normalize", "parse_grid", "read_csv",
           "read_partial", "resumed_rows", "run_from_args", "run_one", "run_sweep",
           "to_csv_text", "write_csv"]
