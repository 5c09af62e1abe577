"""Sweeps that are large or slow to build (issue 23, item 11).

Provenance: an independent fault hunt found every configuration built in the parent before
anything ran (15 ms each: ~4 h of silence for 10^6 configurations), and ``--grid Hp=3000``
running past 120 s at 2.4 GB although ``--timeout 5``: the build (an MPC with Hp = 3000) was
outside the timeout. Now the parent checks types and ranges only, each configuration is built
in its worker under the timeout, the grid is made point by point, and a grid above
``MAX_RUNS`` is refused unless asked.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence

import pytest

from mpc_muscle import cli, sweep
from mpc_muscle.sweep import MAX_RUNS, Grid, grid, read_csv, read_partial, run_sweep

BASE = {**sweep.default_config(), "duration": 1.0}


def _cli(args: list[str], timeout: float) -> tuple[int | None, str, float]:
    """Run ``mpc-muscle ARGS`` in its own process group; (exit code or None, stderr, seconds)."""
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "mpc_muscle.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _, err = proc.communicate(timeout=timeout)
        return proc.returncode, err, time.monotonic() - t0
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)       # the process group we started
        _, err = proc.communicate()
        return None, err, time.monotonic() - t0


def test_a_slow_build_is_stopped_by_the_timeout(tmp_path):
    # `--grid Hp=3000 --timeout 5` ran past 120 s: the parent built the MPC before any worker
    code, err, took = _cli(["sweep", "--grid", "Hp=3000", "--timeout", "5", "--duration", "1",
                            "-q", "--out", str(tmp_path)], timeout=90)
    assert code == 1, (code, took, err[-2000:])
    assert took < 60
    (row,) = read_csv(tmp_path / "sweep.csv")
    assert row["status"] == "error", row
    assert row["error"].startswith("timeout"), row
    assert row["controller.Hp"] == 3000


def test_a_grid_above_the_limit_is_refused_at_once_naming_size_and_limit():
    # a 10^6-point grid: the parent made 10^6 configurations and built each before refusing
    # or running anything
    hp = ",".join(str(i) for i in range(1, 1001))
    code, err, took = _cli(["sweep", "--grid", f"Hp={hp}", f"seed={hp}", "-q"], timeout=60)
    assert code == 2, (code, took, err[-500:])
    assert took < 30
    assert err.strip() == ("mpc-muscle: error: the grid has 1,000,000 configurations, more "
                           f"than the limit of {MAX_RUNS:,}: give --max-runs 1000000 (or 0: no "
                           "limit) to run it")
    with pytest.raises(ValueError, match=r"1,000,000 points, more than 10,000 \(MAX_RUNS\)"):
        grid(Hp=range(1, 1001), seed=range(1000))
    with pytest.raises(ValueError, match=r"has 10,001 configurations, more than the limit of "
                       r"10,000 \(max_runs"):
        run_sweep(Grid(BASE, seed=range(10_001)), jobs=1, progress=False)


def test_the_checks_before_a_sweep_build_nothing(monkeypatch):
    # every configuration was built in the parent (15 ms each) before anything ran
    import mpc_muscle.configs as configs
    import mpc_muscle.sweep.cli as sc

    def no_build(self, *a, **k):
        raise AssertionError("a configuration was built in the parent")
    monkeypatch.setattr(configs.ControllerConfig, "build", no_build)
    seen = []
    monkeypatch.setattr(sc, "run_sweep", lambda configs, **kw: seen.append(len(configs)) or [])
    hp = ",".join(str(i) for i in range(1, 101))
    r = ",".join(f"{0.01 * i:g}" for i in range(1, 51))
    t0 = time.perf_counter()
    assert cli.main(["sweep", "--grid", f"Hp={hp}", f"R={r}", "load=0,3.5", "-q"]) == 0
    assert seen == [10_000]
    assert time.perf_counter() - t0 < 30          # building them took 10^4 x ~7 ms = 70 s
    # and a bad value is still a usage error before anything runs, naming its grid point
    assert cli.main(["sweep", "--grid", "Hp=4,x", "load=0,3500", "-q"]) == 2
    assert seen == [10_000]


def test_grid_points_are_made_on_demand():
    g = Grid(BASE, Hp=range(1, 1001), seed=range(1000))
    assert len(g) == 1_000_000
    assert g[123_456] == {**BASE, "controller": {"kind": "mpc", "Hp": 124}, "seed": 456}
    assert g.point(-1) == "Hp=1000, seed=999"
    small = Grid(BASE, Hp=[4, 5], R=[0.1, 1.0], load=[0.0, 3.5])
    assert list(small) == grid(BASE, Hp=[4, 5], R=[0.1, 1.0], load=[0.0, 3.5])
    assert [small[i] for i in range(len(small))] == list(small)
    with pytest.raises(IndexError):
        small[8]


class _Lazy(Sequence):
    """A million configurations; reading #3 stands for Ctrl-C in the middle of the sweep."""

    def __init__(self) -> None:
        self.read: list[int] = []

    def __len__(self) -> int:
        return 1_000_000

    def __getitem__(self, i):
        if isinstance(i, slice):
            raise TypeError("sliced")
        self.read.append(i)
        if i == 3:
            raise KeyboardInterrupt
        return dict(BASE, seed=i)


def test_run_sweep_reads_the_configurations_as_it_runs_them(tmp_path):
    # the sweep made a list of every configuration before running the first
    lazy = _Lazy()
    out = tmp_path / "s.csv"
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt) as info:
        run_sweep(lazy, jobs=1, progress=False, out=out, max_runs=None)
    assert time.perf_counter() - t0 < 30
    assert lazy.read == [0, 1, 2, 3]
    # what was done is kept in the partial file, and the message says how to finish; no CSV
    # of three rows that would read as the whole sweep
    partial = out.parent / (out.name + ".partial.jsonl")
    assert [r["index"] for r in read_partial(partial)] == [0, 1, 2]
    assert not out.exists()
    msg = str(info.value)
    assert "3 of 1000000 configurations done" in msg
    assert "--resume" in msg
    assert str(partial) in msg
