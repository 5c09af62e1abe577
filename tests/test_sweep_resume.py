"""A sweep whose parent dies: its workers die with it, and the sweep resumes (issue 23, item 7).

Provenance: an independent fault hunt killed the parent of `mpc-muscle sweep` (SIGKILL)
mid-sweep. The finished rows were in ``sweep.csv.partial.jsonl`` but no CSV was written and
nothing could resume; a worker stuck on a hanging configuration (a reference read from a FIFO
nobody writes) lived on forever, since only the dead parent enforced the timeout.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from mpc_muscle import sweep
from mpc_muscle.sweep import TIMING_COLUMNS, read_csv, read_partial, run_sweep

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="reads /proc to find the worker processes")

BASE = {**sweep.default_config(), "duration": 3.0}


def _configs(ref: Path) -> list[dict]:
    """10 short configurations; #4 reads its reference from the CSV ``ref``.

    While another process holds the exclusive lock of ``ref``'s folder (a run being saved
    there, ``_io.folder_lock``), #4's read waits for it, so it blocks its worker. (It read a
    FIFO nobody wrote until FIFOs were refused at once, issue 23 item 12.)
    """
    cfgs = [dict(BASE, seed=i) for i in range(10)]
    cfgs[4] = {**BASE, "seed": 4, "reference": {"kind": "csv", "path": str(ref)}}
    return cfgs


def _children(pid: int) -> list[int]:
    """Pids of the live children of ``pid`` (from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting for its reaper counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2:].split()[0] != "Z"


def _deterministic(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


PARENT = textwrap.dedent("""
    import json, sys
    from mpc_muscle.sweep import run_sweep

    if __name__ == "__main__":
        cfgs = json.loads(open(sys.argv[1]).read())
        # the parent's timeout is long: only the parent could stop the hanging worker
        run_sweep(cfgs, jobs=2, batch=1, progress=False, timeout=600.0, out=sys.argv[2])
""")


# ~40 s: the default suite keeps both halves, test_lifeline (a child dies with its killed
# parent) and the resume tests below
@pytest.mark.slow
def test_workers_die_with_a_killed_parent_and_the_sweep_resumes(tmp_path):
    import fcntl
    import json

    ref = tmp_path / "ref" / "r.csv"
    ref.parent.mkdir()
    ref.write_text("t,r\n0,90\n10,90\n")
    lock = os.open(ref.parent, os.O_RDONLY)
    fcntl.flock(lock, fcntl.LOCK_EX)         # a writer holds the folder: #4's read waits
    cfgs = _configs(ref)
    (tmp_path / "configs.json").write_text(json.dumps(cfgs))
    (tmp_path / "parent.py").write_text(PARENT)
    out = tmp_path / "sweep.csv"
    partial = Path(str(out) + ".partial.jsonl")
    parent = subprocess.Popen([sys.executable, str(tmp_path / "parent.py"),
                               str(tmp_path / "configs.json"), str(out)], cwd=tmp_path)
    workers: list[int] = []
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120:
            workers = _children(parent.pid)
            if (len(workers) >= 2 and partial.exists()
                    and len(read_partial(partial)) >= 3):
                break
            assert parent.poll() is None, "the sweep ended on its own"
            time.sleep(0.05)
        assert len(workers) >= 2, workers
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=10)
        t_kill = time.monotonic()
        while time.monotonic() - t_kill < 10 and any(_alive(w) for w in workers):
            time.sleep(0.05)
        left = [w for w in workers if _alive(w)]
        assert not left, f"workers {left} outlived their killed parent by 10 s"
    finally:
        for w in workers:                       # today's orphans: end them (our own, by pid)
            if _alive(w):
                os.kill(w, signal.SIGKILL)
        if parent.poll() is None:
            parent.kill()
    assert not out.exists()
    done = read_partial(partial)
    assert 3 <= len(done) < len(cfgs)
    assert 4 not in [r["index"] for r in done]

    # resume: only the configurations missing from the partial file run; then the CSV. The
    # writer is done (the same file, so the same configuration): #4 runs
    os.close(lock)
    rows = run_sweep(cfgs, jobs=2, progress=False, resume=partial)
    assert not partial.exists()
    back = read_csv(out)
    assert [r["index"] for r in back] == list(range(len(cfgs)))      # every row exactly once
    assert [r["index"] for r in rows] == list(range(len(cfgs)))
    ran_again = [r for r in rows if r["index"] not in {d["index"] for d in done}]
    assert 4 in [r["index"] for r in ran_again]
    assert len(ran_again) == len(cfgs) - len(done)
    # and the rows of an uninterrupted sweep (timing columns aside)
    whole = run_sweep(cfgs, jobs=2, progress=False, out=tmp_path / "whole.csv")
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    assert _deterministic(rows) == _deterministic(whole)
    assert _deterministic(back) == _deterministic(read_csv(tmp_path / "whole.csv"))


def test_resume_of_a_finished_partial_runs_nothing_and_refuses_another_grid(tmp_path):
    out = tmp_path / "s.csv"
    cfgs = [dict(BASE, seed=i) for i in range(3)]
    full = run_sweep(cfgs, jobs=1, progress=False, out=out)
    # a partial file as a killed sweep leaves it: rows 0 and 2, and half a line being written
    partial = tmp_path / "s.csv.partial.jsonl"
    import json

    partial.write_text("".join(json.dumps(full[i]) + "\n" for i in (0, 2)) + '{"index": 1, "st')
    out.unlink()
    rows = run_sweep(cfgs, jobs=1, progress=False, resume=partial)
    assert _deterministic(rows) == _deterministic(full)
    assert [r["index"] for r in read_csv(out)] == [0, 1, 2]
    assert not partial.exists()
    assert rows[0]["wall_time"] == full[0]["wall_time"]      # kept from the file, not rerun
    assert rows[2]["wall_time"] == full[2]["wall_time"]
    # a partial file of another sweep is refused before anything runs, naming the file
    partial.write_text(json.dumps(full[0]) + "\n")
    out.unlink()
    other = [dict(BASE, seed=i + 10) for i in range(3)]
    with pytest.raises(ValueError, match=r"s\.csv\.partial\.jsonl.*configuration 0"):
        run_sweep(other, jobs=1, progress=False, resume=partial)
    assert partial.exists()
    assert not out.exists()
    with pytest.raises(ValueError, match="no such file"):
        run_sweep(cfgs, jobs=1, progress=False, resume=tmp_path / "nope.partial.jsonl")


def test_cli_resume_writes_the_csv(tmp_path, capsys):
    from mpc_muscle import cli

    argv = ["sweep", "--grid", "Hp=4,5", "load=0,3.5", "--duration", "2", "--jobs", "1", "-q"]
    assert cli.main([*argv, "--out", str(tmp_path / "whole.csv")]) == 0
    whole = read_csv(tmp_path / "whole.csv")
    import json

    partial = tmp_path / "sweep.csv.partial.jsonl"
    partial.write_text("".join(json.dumps(r) + "\n" for r in whole[:3]))
    capsys.readouterr()
    assert cli.main([*argv, "--resume", str(partial)]) == 0
    out = capsys.readouterr().out
    assert "4 configurations, 0 failed" in out
    assert "1 run, 3 resumed" in out
    assert _deterministic(read_csv(tmp_path / "sweep.csv")) == _deterministic(whole)
    assert not partial.exists()
