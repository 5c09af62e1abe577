"""Parameter sweeps: grid, failure recording, serial / process / Dask determinism, tidy CSV."""

from __future__ import annotations

import argparse
import math
import time

import pytest

from mpc_muscle import sweep
from mpc_muscle.sweep import TIMING_COLUMNS, grid, read_csv, run_one, run_sweep, write_csv

# short runs: 3 s simulated at Ts = 0.1 s (30 samples) keep the whole file fast
BASE = {**sweep.default_config(), "duration": 3.0}


def _small_sweep() -> list[dict]:
    """8 MPC configurations on the virtual rig with sensor noise and distinct seeds."""
    cfgs = grid(BASE, Hp=[4, 5], R=[0.1, 1.0], load=[0.0, 3.5])
    for i, c in enumerate(cfgs):
        c["seed"] = 100 + i
    return cfgs


def _deterministic(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def small_sweep_configs() -> list[dict]:
    return _small_sweep()


@pytest.fixture(scope="module")
def serial_rows(small_sweep_configs: list[dict]) -> list[dict]:
    return run_sweep(small_sweep_configs, jobs=1, progress=False)


def test_grid_is_the_cartesian_product_in_axis_order():
    cfgs = grid(Hp=[4, 5, 6], R=[0.01, 0.1, 1.0], load=[0.0, 3.5], frequency=[0.1, 0.2])
    assert len(cfgs) == 3 * 3 * 2 * 2
    points = [(c["controller"]["Hp"], c["controller"]["R"], c["plant"]["load_kg"],
               c["reference"]["frequency"]) for c in cfgs]
    assert len(set(points)) == len(points)
    assert points[0] == (4, 0.01, 0.0, 0.1)
    assert points[1] == (4, 0.01, 0.0, 0.2)  # last axis fastest
    assert points[-1] == (6, 1.0, 3.5, 0.2)
    assert all(c["controller"]["kind"] == "mpc" and c["plant"]["kind"] == "rig" for c in cfgs)
    # each configuration is its own copy
    cfgs[0]["controller"]["Hp"] = 99
    assert cfgs[1]["controller"]["Hp"] == 4


def test_grid_kind_axis_starts_its_section_afresh_and_scalars_are_one_value_axes():
    base = {**BASE, "controller": {"kind": "mpc", "Hp": 7}}
    cfgs = grid(base, controller=["pi", "mpc"], seed=3, **{"controller.Hu": 2})
    assert [c["controller"] for c in cfgs] == [{"kind": "pi", "Hu": 2},
                                             {"kind": "mpc", "Hp": 7, "Hu": 2}]
    assert all(c["seed"] == 3 for c in cfgs)


@pytest.mark.parametrize(("axes", "match"), [
    ({"Hpp": [4]}, "unknown sweep axis 'Hpp'"),
    ({"nosection.x": [1]}, "unknown sweep axis"),
    ({"Hp": []}, "no values"),
])
def test_grid_rejects_bad_axes(axes, match):
    with pytest.raises(ValueError, match=match):
        grid(**axes)


def test_normalize_fills_thesis_defaults():
    cfg = sweep.normalize({"plant": {"kind": "rig", "load_kg": 3.5}})
    # the thesis configuration "MPC" of mpc_muscle.configs, the same one compare runs
    assert cfg["controller"] == {"kind": "mpc", "name": "MPC", "model": "thesis-g3", "Hp": 5,
                                 "Hu": None, "Q": 1.0, "R": 0.1}
    assert cfg["plant"]["Ts"] == 0.1
    pi = sweep.normalize({"controller": {"kind": "PI"}})     # names and kinds alike
    assert pi["controller"]["name"] == "PI"
    assert pi["plant"]["Ts"] == 0.01
    assert sweep.normalize({"controller": {"kind": "pi"}}) == pi
    assert cfg["reference"]["offset"] == 75.0  # SPEC 9: 75 mm under 3.5 kg
    assert sweep.normalize({})["reference"]["offset"] == 95.0
    assert sweep.normalize({"controller": {"kind": "relay"}})["plant"]["valves"] == "onoff"


def test_a_failing_configuration_is_recorded_and_the_sweep_goes_on():
    cfgs = grid(BASE, Hp=[4, 5])
    cfgs.insert(1, {**BASE, "controller": {"kind": "mpc", "Hp": 3, "Hu": 5}})  # Hu > Hp
    cfgs.append({**BASE, "controller": {"kind": "no-such-controller"}})
    cfgs.append({**BASE, "controller": {"kind": "mpc", "model": "no-such-model"}})
    rows = run_sweep(cfgs, jobs=2, progress=False)
    assert [r["index"] for r in rows] == [0, 1, 2, 3, 4]
    assert [r["status"] for r in rows] == ["ok", "error", "ok", "error", "error"]
    assert rows[1]["error"].startswith("ValueError: Hu must be")
    assert rows[1]["controller.Hu"] == 5
    assert "mean_abs_error" not in rows[1]
    assert "unknown controller" in rows[3]["error"]
    assert "MPC-1pt" in rows[3]["error"]
    assert "no-such-model" in rows[4]["error"]
    for r in (rows[0], rows[2]):
        assert r["error"] is None
        assert math.isfinite(r["mean_abs_error"])
        assert r["wall_time"] > 0


def test_run_one_never_raises_for_bad_input():
    row = run_one({"duraton": 3.0})
    assert row["status"] == "error"
    assert "unknown configuration keys" in row["error"]
    row = run_one({**BASE, "duration": -1.0})
    assert row["status"] == "error"
    assert "duration" in row["error"]


def test_results_depend_on_the_seed_only(small_sweep_configs, serial_rows):
    assert all(r["status"] == "ok" for r in serial_rows), [r["error"] for r in serial_rows]
    again = run_one(small_sweep_configs[0])
    assert _deterministic([{"index": 0, **again}]) == _deterministic(serial_rows[:1])
    other = run_one({**small_sweep_configs[0], "seed": 7})
    assert other["mean_abs_error"] != serial_rows[0]["mean_abs_error"]  # sensor noise differs


def test_two_processes_give_the_serial_results(small_sweep_configs, serial_rows):
    rows = run_sweep(small_sweep_configs, jobs=2, progress=False)
    assert _deterministic(rows) == _deterministic(serial_rows)


def test_dask_local_cluster_gives_the_local_process_results(small_sweep_configs, serial_rows):
    distributed = pytest.importorskip("distributed")
    local = run_sweep(small_sweep_configs, jobs=2, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=":0") as cluster:
        # by address, as `mpc-muscle sweep --dask ADDRESS` does
        rows = run_sweep(small_sweep_configs, dask=cluster.scheduler_address, progress=False)
        with distributed.Client(cluster) as client:
            rows_client = run_sweep(small_sweep_configs, dask=client, progress=False)
            workers = client.run(lambda: __import__("os").getpid())
    assert len(workers) == 2
    assert _deterministic(rows) == _deterministic(local) == _deterministic(serial_rows)
    assert _deterministic(rows_client) == _deterministic(local)


def test_tidy_csv_round_trip(tmp_path):
    cfgs = grid(BASE, Hp=[4], Q=[[1.0, 1.0, 1.0, 2.0]])
    cfgs.append({**BASE, "controller": {"kind": "mpc", "Hp": 3, "Hu": 5}})
    out = tmp_path / "sub" / "sweep.csv"
    rows = run_sweep(cfgs, jobs=1, progress=False, out=out)
    back = read_csv(out)
    cols = list(back[0])
    assert cols[0] == "index"
    assert cols[-1] == "error"
    assert "status" in cols
    assert len(back) == 2
    # a column missing from a row comes back blank (None); everything else exactly
    for r, b in zip(rows, back, strict=True):
        assert b == {c: r.get(c) for c in cols}
    assert back[0]["controller.Q"] == [1.0, 1.0, 1.0, 2.0]
    assert back[1]["mean_abs_error"] is None
    assert back[1]["status"] == "error"
    assert not [p for p in out.parent.iterdir() if p.name != "sweep.csv"]  # no temp file left
    write_csv(out, rows[:1])
    assert len(read_csv(out)) == 1


def test_progress_bar_reports_on_stderr(capsys):
    run_sweep(grid(BASE, Hp=[4, 5]), jobs=1, progress=True)
    err = capsys.readouterr().err
    assert "2/2" in err
    assert "sweep:" in err
    run_sweep(grid(BASE, Hp=[4]), jobs=1, progress=False)
    assert capsys.readouterr().err == ""


def test_cli_options_run_a_sweep(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    sweep.add_arguments(parser)
    args = parser.parse_args(["--grid", "Hp=4,5", "load=0,3.5", "controller.Hu=1",
                              "--duration", "2", "--jobs", "1", "--no-progress",
                              "--out", str(tmp_path)])
    assert sweep.run_from_args(args) == 0
    out = capsys.readouterr().out
    assert "4 configurations, 0 failed" in out
    back = read_csv(tmp_path / "sweep.csv")
    assert [(r["controller.Hp"], r["plant.load_kg"]) for r in back] == [
        (4, 0), (4, 3.5), (5, 0), (5, 3.5)]
    assert all(r["controller.Hu"] == 1 and r["duration"] == 2.0 for r in back)


@pytest.mark.parametrize(("spec", "match"), [
    (["Hp"], "bad --grid item"),
    (["Hp="], "bad --grid item"),
    (["bogus=1"], "unknown sweep axis"),
    (["Hp=4", "Hp=5"], "given twice"),
])
def test_parse_grid_errors(spec, match):
    with pytest.raises(ValueError, match=match):
        sweep.parse_grid(spec)


def test_parse_grid_values():
    axes = sweep.parse_grid(["Hp=4,5", "R=0.01,1", "solver=osqp,active-set",
                             "Q=[1,1,2],[1,1,1]", "constrained=true,false"])
    assert axes == {"Hp": [4, 5], "R": [0.01, 1], "solver": ["osqp", "active-set"],
                    "Q": [[1, 1, 2], [1, 1, 1]], "constrained": [True, False]}


def test_main_gives_one_line_error_for_bad_grid(capsys):
    assert sweep.main(["--grid", "nope=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "unknown sweep axis 'nope'" in err[0]


# -- safe sweeps (issue "safe loop", item 8) ----------------------------------------------------
#: a configuration that runs far past any timeout: 10^6 MPC steps (minutes of CPU). The
#: hang of item 8 was a reference reading a FIFO nobody writes; log files that are not regular
#: files are refused at once since issue 23 item 12, so a FIFO no longer hangs a worker
ENDLESS = {**BASE, "duration": 1e5}


# two workers: ~12 s (a worker killed at the timeout, its pool rebuilt): slow; one stays
@pytest.mark.parametrize("jobs", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_a_hanging_configuration_times_out_and_the_csv_is_written(tmp_path, jobs):
    # item 8: one configuration that did not finish hung the sweep and no CSV was written
    cfgs = [dict(BASE), ENDLESS, dict(BASE)]
    out = tmp_path / "sweep.csv"
    t0 = time.perf_counter()
    # 10 s: a 3 s configuration's worker (start, imports, build) stays well within it on a
    # loaded machine; 3 s timed the first one out under 7 concurrent test runs
    rows = run_sweep(cfgs, jobs=jobs, progress=False, timeout=10.0, out=out)
    assert time.perf_counter() - t0 < 60
    assert [r["status"] for r in rows] == ["ok", "error", "ok"], [r.get("error") for r in rows]
    assert rows[1]["error"].startswith("timeout")
    assert [r["status"] for r in read_csv(out)] == ["ok", "error", "ok"]


def test_a_killed_worker_takes_nothing_with_it(tmp_path):
    # item 8: one killed worker failed every remaining configuration (0 of 12 ok,
    # BrokenProcessPool); now its running configuration is retried on a fresh worker
    import multiprocessing as mp
    import os
    import signal
    import threading

    cfgs = [dict(BASE, seed=i, duration=60.0) for i in range(12)]
    out = tmp_path / "sweep.csv"
    partial = tmp_path / "sweep.csv.partial.jsonl"
    killed = []

    def killer():
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < 120:
            if partial.exists() and len(partial.read_text().splitlines()) >= 2:
                kids = [p for p in mp.active_children() if p.name == "mpc-muscle-sweep-worker"]
                if kids:
                    os.kill(kids[0].pid, signal.SIGKILL)   # mid-batch, most likely mid-run
                    killed.append(kids[0].pid)
                    return
            time.sleep(0.01)

    th = threading.Thread(target=killer, daemon=True)
    th.start()
    rows = run_sweep(cfgs, jobs=2, progress=False, timeout=120.0, batch=4, out=out)
    th.join(timeout=1.0)
    assert killed
    assert [r["status"] for r in rows] == ["ok"] * 12, [(r["index"], r.get("error"))
                                                         for r in rows]
    assert not partial.exists()                             # complete: only the CSV stays
    ref = run_sweep(cfgs[:3], jobs=1, progress=False)       # and the same results
    for a, b in zip(rows[:3], ref, strict=True):
        assert a["mean_abs_error"] == b["mean_abs_error"]


def test_cli_exit_status_is_1_when_a_configuration_fails(tmp_path, capsys):
    from mpc_muscle import cli

    good, bad = tmp_path / "good.csv", tmp_path / "bad.csv"
    good.write_text("t,r\n0,90\n10,90\n")
    bad.write_text("not, a\nreference\n")      # present (so it passes the checks), unreadable
    code = cli.main(["sweep", "--grid", "reference=csv", f"reference.path={good},{bad}",
                     "--duration", "1", "--jobs", "1", "--no-progress", "--out", str(tmp_path)])
    assert code == 1
    assert "1 failed" in capsys.readouterr().out
    assert cli.main(["sweep", "--grid", "Hp=4", "--duration", "1", "--jobs", "1",
                     "--no-progress"]) == 0


# -- the CLI's defaults, checks and table (a new user's report) ----------------------------------
def _captured(monkeypatch):
    """Replace the sweep's runner: record the configurations, return one ok row each."""
    import mpc_muscle.sweep.cli as sc

    seen = []

    def fake(configs, **kw):        # what would run: the configurations normalised
        seen.extend(sweep.normalize(c) for c in configs)
        return [{"index": i, "status": "ok", "duration": c.get("duration")}
                for i, c in enumerate(configs)]
    monkeypatch.setattr(sc, "run_sweep", fake)
    return seen


def test_sweep_defaults_are_those_of_compare_and_simulate(monkeypatch, capsys):
    from mpc_muscle import cli
    seen = _captured(monkeypatch)
    assert cli.main(["sweep", "--grid", "duration=2,30", "--jobs", "1", "-q"]) == 0
    assert [(c["seed"], c["skip"]) for c in seen] == [(1, 1.0), (1, 5.0)]  # min(5, d / 2)
    seen.clear()
    assert cli.main(["sweep", "--grid", "Hp=4", "--skip", "0", "--seed", "3", "-q"]) == 0
    assert [(c["seed"], c["skip"]) for c in seen] == [(3, 0.0)]
    seen.clear()
    assert cli.main(["sweep", "--grid", "Hp=4", "skip=2,3", "-q"]) == 0   # an axis wins
    assert [c["skip"] for c in seen] == [2, 3]


def test_sweep_numbers_are_simulates_and_the_table_names_controller_load_skip(capsys):
    import json

    from mpc_muscle import cli
    assert cli.main(["simulate", "--controller", "MPC", "--duration", "4", "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    assert cli.main(["sweep", "--grid", "R=0.1,1", "load=0", "--duration", "4", "--jobs", "1",
                     "-q"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "sweep: 4 s per configuration, metrics from t = 2 s, seed 1"
    head = lines[1].split()
    assert head[:5] == ["index", "controller", "load", "[kg]", "R"]
    first = lines[3].split()
    assert first[1:4] == ["MPC", "0", "0.1"]
    assert float(first[5]) == pytest.approx(sim["mean_abs_error"], abs=5e-4)
    assert lines[3].split()[5] != lines[4].split()[5]      # R = 0.1 and 1 told apart
    assert lines[-1] == ("2 configurations, 0 failed; no CSV written (--out FILE.csv or DIR "
                         "writes one)")


def test_a_bad_grid_value_is_a_usage_error_before_anything_runs(monkeypatch, capsys):
    from mpc_muscle import cli
    seen = _captured(monkeypatch)
    for grid_ in (["Hp=4,x"], ["controller=PI,predictive_onoff"], ["Ts=0.01"],
                  ["reference=csv", "reference.path=/no/such.csv"], ["duration=-1"]):
        assert cli.main(["sweep", "--grid", *grid_, "--jobs", "1", "-q"]) == 2, grid_
        err = capsys.readouterr().err
        assert err.count("\n") == 1, err
        assert "nothing was run" in err, err
    assert seen == []
    assert cli.main(["sweep", "--grid", "Hp=4,x", "R=0.1,1", "-q"]) == 2
    err = capsys.readouterr().err
    assert "Hp=x, R=0.1 (and 1 more): Hp must be an integer >= 1, got 'x'" in err
    assert cli.main(["sweep", "--grid", "controller=OnOff pred", "-q"]) == 2
    assert "did you mean OnOff-pred" in capsys.readouterr().err


def test_sweep_help_says_no_out_writes_no_file(capsys):
    from mpc_muscle import cli
    with pytest.raises(SystemExit):
        cli.main(["sweep", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "without it no file is written" in out
    assert "default 1, as compare and simulate" in out
    assert "min(5, duration / 2)" in out
