"""A saved run is one unit: an interrupted, concurrent or disk-full save never loses it.

Issue 23 item 5: on fc3f2d4, SIGKILLs at random moments of ``Run.save`` left 36-49 of 50 pairs
that ``Run.load`` refused (the previous complete run gone too), two processes saving to one
stem lost both runs in 4 of 20 rounds, and a disk full after the CSV destroyed the old run.
Every test here uses real child processes (fork) and real signals / resource limits.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import resource
import signal
import time

import numpy as np
import pytest

from mpc_muscle.ident import read_log
from mpc_muscle.sim import Run, RunMismatchError

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork (POSIX)")

CTX = mp.get_context("fork") if hasattr(os, "fork") else None


def _run(n: int, tag: str, seed: int, notes: str = "") -> Run:
    """A hand-made run of ``n`` samples at Ts = 0.01 s, told apart by ``tag``."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    r = 40.0 + 10.0 * np.sin(t)
    true = r + rng.normal(0.0, 1.0, n)
    cmd = np.clip(rng.normal(0.0, 4.0, n), -10.0, 10.0)
    modes = ["SUPPLY" if u > 0.3 else "DISCHARGE" if u < -0.3 else "KEEP" for u in cmd]
    config = {"Ts": 0.01, "duration": n * 0.01, "tag": tag}
    if notes:
        config["notes"] = notes
    return Run(t=t, reference=r, measured=true + rng.normal(0.0, 0.1, n), true=true,
               estimate=np.full(n, np.nan), command=cmd, mode=modes,
               step_time=rng.uniform(1e-5, 1e-4, n), status=["ok"] * n,
               fallback=np.zeros(n, dtype=bool), iterations=np.zeros(n, dtype=np.int64),
               config=config)


def _which(back: Run, *runs: Run) -> str:
    """Tag of the run ``back`` equals in every column and in its config, else "mixed"."""
    for run in runs:
        if (back.config.get("tag") == run.config["tag"] and back.t.size == run.t.size
                and np.array_equal(back.reference, run.reference)
                and np.array_equal(back.true, run.true) and back.mode == run.mode):
            return run.config["tag"]
    return "mixed"


def _state(path) -> str:
    """Tag of the run ``path`` loads as, "refused" or "missing"."""
    try:
        return _which(Run.load(path), *_RUNS)
    except RunMismatchError:
        return "refused"
    except FileNotFoundError:
        return "missing"


_RUNS: tuple[Run, ...] = ()


@pytest.fixture(scope="module")
def runs():
    global _RUNS
    _RUNS = (_run(6000, "a", 1), _run(9000, "b", 2), _run(6000, "c", 5))
    return _RUNS


def _writer(path, a, b):   # pragma: no cover - runs in a child killed at a random moment
    while True:
        b.save(path)
        a.save(path)


# 50 random kills, ~50 s: the default suite keeps the claim in the deterministic crash points
# (test_a_crash_between_commit_and_rename_loads_the_new_run) and test_safety's 30 kills
@pytest.mark.slow
def test_sigkill_at_random_moments_never_loses_the_saved_run(tmp_path, runs):
    # fc3f2d4: 36-49 of 50 kills left a pair Run.load refuses (the previous run lost too)
    a, b, _ = runs
    path = tmp_path / "trial"
    a.save(path)
    t0 = time.perf_counter()
    b.save(path)
    a.save(path)
    cycle = time.perf_counter() - t0            # one b + a save: kills land anywhere in it
    rng = np.random.default_rng(23)
    states = []
    for _ in range(50):
        p = CTX.Process(target=_writer, args=(path, a, b))
        p.start()
        time.sleep(float(rng.uniform(0.0, 2.0 * cycle)))
        os.kill(p.pid, signal.SIGKILL)
        p.join()
        states.append(_state(path))
    lost = [s for s in states if s not in ("a", "b")]
    assert lost == [], f"{len(lost)} of 50 kills lost the saved run: {lost}"
    assert {"a", "b"} <= set(states)            # the kills did land inside saves
    # whatever a kill left, the readers see the run the JSON committed
    back = Run.load(path)
    log = read_log(path)
    np.testing.assert_array_equal(log.channels["displacement"], back.measured)
    np.testing.assert_array_equal(read_log(str(path) + ".csv").t, back.t)
    # ... and the next save leaves exactly the pair, no temp or superseded file
    a.save(path)
    assert sorted(f.name for f in tmp_path.iterdir()) == ["trial.csv", "trial.json"]
    assert _state(path) == "a"


def _save_after(path, run, go):   # pragma: no cover - runs in a child
    go.wait()
    run.save(path)


def test_two_writers_to_one_stem_leave_one_whole_run(tmp_path, runs):
    # fc3f2d4: in 4 of 20 rounds both runs were lost while both writers returned success
    a, _, c = runs                                  # the same size: the saves overlap
    states = []
    for i in range(40):
        path = tmp_path / f"shared{i}"
        go = CTX.Event()
        ps = [CTX.Process(target=_save_after, args=(path, run, go)) for run in (a, c)]
        for p in ps:
            p.start()
        go.set()
        for p in ps:
            p.join(60)
        assert [p.exitcode for p in ps] == [0, 0]   # both writers succeeded ...
        states.append(_state(path))                 # ... so one of them must have won whole
    lost = [s for s in states if s not in ("a", "c")]
    assert lost == [], f"{len(lost)} of 40 rounds lost both runs: {states}"


def _save_limited(path, run, limit, q):   # pragma: no cover - runs in a child
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    try:
        run.save(path)
    except OSError as exc:
        q.put(f"OSError: {exc}")
    else:
        q.put("saved")


@pytest.mark.parametrize("where", ["in the CSV", "after the CSV"])
def test_a_disk_full_save_raises_and_keeps_the_saved_run(tmp_path, runs, where):
    # fc3f2d4: a disk full after the CSV (ulimit -f) raised but destroyed the old run
    a, _, _ = runs
    path = tmp_path / "trial"
    csv_p, _json_p = a.save(path)
    if where == "in the CSV":        # the new CSV does not fit
        new = _run(20000, "big", 3)
        limit = csv_p.stat().st_size + 1000
    else:                            # the CSV fits, the JSON (a long note) does not
        new = _run(500, "noted", 4, notes="x" * 400_000)
        limit = 200_000
    q = CTX.Queue()
    p = CTX.Process(target=_save_limited, args=(path, new, limit, q))
    p.start()
    p.join(60)
    assert p.exitcode == 0
    assert q.get(timeout=5).startswith("OSError")     # the save says it failed ...
    assert _state(path) == "a"                        # ... and the saved run is intact
    assert sorted(f.name for f in tmp_path.iterdir()) == ["trial.csv", "trial.json"]


def test_old_saved_runs_still_load(tmp_path, runs):
    # runs saved before the change: the CSV and the JSON side by side, with or without the
    # CSV's digest (older still)
    a, _, _ = runs
    csv_p, json_p = a.save(tmp_path / "old")
    assert _which(Run.load(tmp_path / "old"), a) == "a"
    meta = json.loads(json_p.read_text())
    del meta["csv_sha256"]
    json_p.write_text(json.dumps(meta))
    assert _which(Run.load(csv_p), a) == "a"
    assert read_log(csv_p).t.size == a.t.size


@pytest.mark.parametrize("first", [False, True], ids=["over-a-run", "first-save"])
def test_a_crash_between_commit_and_rename_loads_the_new_run(tmp_path, runs, monkeypatch,
                                                             first):
    # the JSON's rename is the commit point: a crash right after it (the CSV not yet moved
    # to its public name) loads as the new run, for Run.load and read_log alike
    from mpc_muscle import _io

    a, b, _ = runs
    path = tmp_path / "trial"
    if not first:
        a.save(path)
    real = os.replace
    committed = []

    def crash_after_commit(src, dst):
        if str(dst).endswith("trial.json"):
            committed.append(dst)
        elif committed and str(dst).endswith("trial.csv"):
            raise KeyboardInterrupt("killed after the commit")
        real(src, dst)

    monkeypatch.setattr(_io.os, "replace", crash_after_commit)
    with pytest.raises(KeyboardInterrupt):
        b.save(path)
    monkeypatch.setattr(_io.os, "replace", real)
    assert committed
    assert _state(path) == "b"
    for src in (path, str(path) + ".csv", str(path) + ".json"):
        np.testing.assert_array_equal(read_log(src).channels["displacement"], b.measured)
    a.save(path)
    assert _state(path) == "a"
    assert sorted(f.name for f in tmp_path.iterdir()) == ["trial.csv", "trial.json"]


def test_loading_a_run_whose_json_is_a_fifo_is_refused_not_hung(tmp_path):
    import os

    import mpc_muscle as mm

    stem = tmp_path / "x"
    os.mkfifo(stem.with_suffix(".json"))
    (stem.with_suffix(".csv")).write_text("t [s]\n0\n", encoding="utf-8")
    with pytest.raises(ValueError, match="not a regular file"):
        mm.sim.Run.load(stem)


def test_a_later_save_removes_the_temp_of_a_killed_writer_of_another_run(tmp_path, runs):
    """A writer killed while it wrote the staged CSV of run b leaves ``..trial.csv.<b's digest>.
    <pid>.<x>.tmp``; a later save of run a (another digest) must remove it too. It stayed: the
    cleanup looked only at temps of the target being written (test_safety's 30 random kills
    left one under load)."""
    import hashlib
    import subprocess
    import sys

    a = runs[0]
    path = tmp_path / "trial"
    a.save(path)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    pid = int(dead.stdout)
    other = hashlib.sha256(b"another run's CSV").hexdigest()
    left = tmp_path / f"..trial.csv.{other}.{pid}.umfa_vo3.tmp"
    left.write_bytes(b"partial")
    mine = tmp_path / f"..trial.csv.{other}.{os.getpid()}.alive.tmp"   # a live writer's: kept
    mine.write_bytes(b"partial")
    a.save(path)
    assert not left.exists()
    assert mine.exists()
    assert Run.load(path).t.size == a.t.size
