"""Open-loop records and the load carried from log to identified model (issue 26 item 4).

Provenance: ``mpc-muscle identify`` wrote ``load_kg = 0.0`` into the model TOML from a log
taken under 3.5 kg and had no option to set it; a plain CSV could not carry the load.
"""

from __future__ import annotations

import numpy as np
import pytest
import tomllib

import mpc_muscle as mm
from mpc_muscle.cli import main


def _toml_load(path):
    return tomllib.loads(path.read_text())["model"][0]["load_kg"]


def test_record_a_prbs_with_a_load_and_identify_from_the_file(tmp_path, capsys):
    rig = mm.VirtualRig(load_kg=3.5, Ts=0.1, seed=3)
    u = mm.ident.prbs(400, 10, (-10.0, 10.0), seed=1)
    run = mm.record(rig, u, seed=3)
    np.testing.assert_array_equal(run.command, u)
    assert np.all(np.isnan(run.reference))
    assert run.status[0] == "open-loop"
    csv_p, json_p = run.save(tmp_path / "prbs")
    text = csv_p.read_text()
    assert text.startswith("# load_kg = 3.5\n# Ts = 0.1\n")
    json_p.unlink()                          # a plain CSV: the header alone carries the load
    log = mm.ident.read_log(csv_p)
    assert log.meta["load_kg"] == 3.5
    assert log.Ts == 0.1
    assert main(["identify", str(csv_p), "--out", str(tmp_path), "--name", "g", "-q"]) == 0
    assert "load 3.5 kg" in capsys.readouterr().out
    assert _toml_load(tmp_path / "g.toml") == 3.5


# the CLI prints a warning as one stderr line (cli.runs.reported_warnings): this one is let
# through to it, not raised, and the line is asserted
@pytest.mark.filterwarnings("always:log .* records load_kg = 3.5; --load-kg 1 kg:UserWarning")
def test_cli_record_then_identify_carries_the_load(tmp_path, capsys):
    assert main(["record", "--prbs", "--load-kg", "3.5", "--duration", "30", "--bit-time",
                 "0.5", "--out", str(tmp_path), "--name", "rec"]) == 0
    out = capsys.readouterr().out
    assert "load 3.5 kg" in out
    assert "mpc-muscle identify" in out
    assert main(["identify", str(tmp_path / "rec.csv"), "--out", str(tmp_path), "-q"]) == 0
    assert _toml_load(tmp_path / "identified.toml") == 3.5
    # --load-kg overrides the log's own, with a warning naming both
    assert main(["identify", str(tmp_path / "rec.csv"), "--out", str(tmp_path), "--name",
                 "o", "--load-kg", "1.0", "-q"]) == 0
    assert (f"mpc-muscle: warning: UserWarning: log '{tmp_path / 'rec.csv'}' records load_kg = "
            "3.5; --load-kg 1 kg is used\n") in capsys.readouterr().err
    assert _toml_load(tmp_path / "o.toml") == 1.0


# the CLI prints a warning as one stderr line (cli.runs.reported_warnings): this one is let
# through to it, not raised, and the line is asserted
@pytest.mark.filterwarnings("always:log .* records no load:UserWarning")
def test_identify_a_log_without_a_load_says_0_kg_is_assumed(tmp_path, capsys):
    u = mm.ident.prbs(300, 5, seed=2)
    run = mm.record(mm.VirtualRig(seed=1), u)
    log = tmp_path / "plain.csv"
    lines = ["t [s],u [V],l [mm]"] + [f"{t:.17g},{a:.17g},{b:.17g}" for t, a, b in
                                      zip(run.t, run.command, run.measured, strict=True)]
    log.write_text("\n".join(lines) + "\n")
    assert main(["identify", str(log), "--out", str(tmp_path), "-q"]) == 0
    assert (f"mpc-muscle: warning: UserWarning: log '{log}' records no load: 0 kg assumed (give "
            "--load-kg, or a '# load_kg = ...' line in its header)\n") in capsys.readouterr().err
    assert _toml_load(tmp_path / "identified.toml") == 0.0


def test_record_checks_its_inputs():
    rig = mm.VirtualRig(Ts=0.1)
    with pytest.raises(ValueError, match="u"):
        mm.record(rig, [0.0, float("nan")])
    with pytest.raises(ValueError, match="Ts"):
        mm.record(rig, [0.0, 1.0], Ts=0.01)
    run = mm.record(mm.VirtualRig(valves="onoff"), [mm.ValveMode.SUPPLY] * 5 +
                    [mm.ValveMode.KEEP] * 5)
    assert run.mode[:5] == ["SUPPLY"] * 5
    assert run.mode[5:] == ["KEEP"] * 5


def _recorded(tmp_path, name, *extra):
    assert main(["record", "--prbs", "--duration", "20", "--out", str(tmp_path), "--name", name,
                 *extra]) == 0
    log = mm.ident.read_log(tmp_path / f"{name}.csv")
    return log.channels["displacement"], log.channels["command"]


def test_records_of_different_settings_do_not_share_their_noise(tmp_path, capsys):
    """Without --seed, two recordings at different loads must not carry the same sensor noise.

    With one default seed for every recording, a 0 kg and a 3.5 kg log had the same noise
    sample by sample (residual correlation 0.98), so a calibration from both treated one noise
    draw as two and its intervals missed the truth. The default seed is derived from the
    recording's settings: the same settings give the same log (reproducible), other settings
    another draw; the seed is printed and recorded.
    """
    y0, _ = _recorded(tmp_path, "a0")
    y0b, _ = _recorded(tmp_path, "a0b")
    y35, _ = _recorded(tmp_path, "a35", "--load-kg", "3.5")
    out = capsys.readouterr().out
    assert "seed" in out
    np.testing.assert_array_equal(y0, y0b)            # same settings, same log
    # the potentiometer's noise: the high-passed outputs of the two loads do not match
    d0, d35 = np.diff(y0, 2), np.diff(y35, 2)
    assert abs(np.corrcoef(d0, d35)[0, 1]) < 0.5
    # an explicit seed is still obeyed
    ya, _ = _recorded(tmp_path, "s1", "--seed", "7")
    yb, _ = _recorded(tmp_path, "s2", "--seed", "7")
    np.testing.assert_array_equal(ya, yb)
