"""Per-log loads on the calibrate command line: ``mpc-muscle calibrate LOG:3.5 LOG2:0``.

Provenance: issue 26 item 4, ``--load-kg`` applied to every log, so logs taken under
different loads could not be calibrated together from the CLI.
"""

from __future__ import annotations

import pytest

import mpc_muscle as mm
import mpc_muscle.rig
from mpc_muscle.cli import main
from mpc_muscle.cli.commands import log_and_load


class _Stop(Exception):
    pass


@pytest.fixture
def seen(monkeypatch):
    got = {}

    def fake(logs, names, rig, **kw):
        got["logs"], got["rig"] = logs, rig
        raise _Stop

    monkeypatch.setattr(mpc_muscle.rig, "calibrate", fake)
    return got


def _plain_log(path, load=None):
    run = mm.record(mm.VirtualRig(seed=1), mm.ident.prbs(50, 5, seed=1))
    head = "" if load is None else f"# load_kg = {load}\n"
    rows = [f"{t:.17g},{u:.17g},{y:.17g}" for t, u, y in
            zip(run.t, run.command, run.measured, strict=True)]
    path.write_text(head + "t [s],u [V],l [mm]\n" + "\n".join(rows) + "\n")
    return path


def test_each_log_gets_its_own_load(tmp_path, seen, capsys):
    a, b, c = (_plain_log(tmp_path / n) for n in ("a.csv", "b.csv", "c.csv"))
    with pytest.raises(_Stop):
        main(["calibrate", f"{a}:3.5", f"{b}:0", str(c), "--load-kg", "1.5", "--out",
              str(tmp_path / "out"), "-q"])
    loads = [log.meta.get("load_kg") for log in seen["logs"]]
    assert loads == [3.5, 0.0, None]          # c: no load of its own -> the rig's --load-kg
    assert seen["rig"].load_kg == 1.5


# the CLI prints a warning as one stderr line (cli.runs.reported_warnings): this one is let
# through to it, not raised, and the line is asserted
@pytest.mark.filterwarnings("always:log .* records load_kg = 3.5:UserWarning")
def test_a_per_log_load_against_the_recorded_one_warns_and_wins(tmp_path, seen, capsys):
    a = _plain_log(tmp_path / "a.csv", load=3.5)
    with pytest.raises(_Stop):
        main(["calibrate", f"{a}:2", "--out", str(tmp_path / "out"), "-q"])
    assert seen["logs"][0].meta["load_kg"] == 2.0
    assert (f"mpc-muscle: warning: UserWarning: log '{a}' records load_kg = 3.5; {a}: 2 kg is "
            "used\n") in capsys.readouterr().err


def test_log_and_load_parsing(tmp_path):
    odd = tmp_path / "run:1.csv"
    odd.write_text("x")
    assert log_and_load(str(odd)) == (str(odd), None)          # an existing name is whole
    assert log_and_load("logs/a.csv:3.5") == ("logs/a.csv", 3.5)
    assert log_and_load("logs/a.csv") == ("logs/a.csv", None)
    assert log_and_load("C:/logs/a.csv") == ("C:/logs/a.csv", None)
    with pytest.raises(ValueError, match="must be a number of kg >= 0"):
        log_and_load("a.csv:-1")
    real = tmp_path / "a.csv"
    real.write_text("x")
    # an existing log with a suffix that is not a number: the suffix is the mistake, not the file
    with pytest.raises(ValueError, match=r"the load of '.*a\.csv:abc' must be a number of kg "
                                         r">= 0, got 'abc'"):
        log_and_load(f"{real}:abc")


def test_a_missing_log_is_a_usage_error(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "nope.csv") + ":3.5", "--out",
                 str(tmp_path)]) == 2
    assert "calibrate: no such file" in capsys.readouterr().err
