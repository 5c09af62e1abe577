"""``mpc-muscle compare``, ``simulate`` and ``study``: end to end, JSON, errors, help."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from mpc_muscle.cli import main
from mpc_muscle.experiments import CONFIGURATIONS, METRIC_KEYS, run_configuration


def test_compare_end_to_end(tmp_path, capsys):
    assert main(["compare", "--duration", "2", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for name in CONFIGURATIONS:
        assert name in out
    assert (tmp_path / "compare.csv").exists()
    assert (tmp_path / "compare.json").exists()
    assert list(tmp_path.glob("*.png"))
    assert list(tmp_path.glob("*.pdf"))
    runs = list((tmp_path / "runs").glob("*.csv"))
    assert len(runs) == 2 * len(CONFIGURATIONS)
    lines = (tmp_path / "compare.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 * len(CONFIGURATIONS)


def test_compare_json_is_one_object(capsys):
    assert main(["compare", "--duration", "1", "--json", "--no-output"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == set(CONFIGURATIONS)
    for loads in data.values():
        assert set(loads) == {"0", "3.5"}
        for m in loads.values():
            assert set(m) == set(METRIC_KEYS)


def test_console_script_compare(tmp_path):
    exe = shutil.which("mpc-muscle")
    if exe is None:
        pytest.skip("mpc-muscle console script not installed")
    p = subprocess.run([exe, "compare", "--duration", "1", "--json", "--out", str(tmp_path),
                        "--controllers", "PI", "AMPC", "--no-figures"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    data = json.loads(p.stdout)
    assert set(data) == {"PI", "AMPC"}
    # the printed errors are those of the runs: |r - l_true| after the start-up, min(5 s,
    # duration / 2), recomputed here from the same configurations run in this process
    for name in ("PI", "AMPC"):
        for load in (0.0, 3.5):
            run = run_configuration(name, load, 1.0, seed=1)
            e = np.abs(run.reference - run.true)[run.t >= 0.5]
            got = data[name][f"{load:g}"]
            assert got["mean_abs_error"] == pytest.approx(float(e.mean()), rel=1e-12)
            assert got["max_abs_error"] == pytest.approx(float(e.max()), rel=1e-12)


@pytest.mark.parametrize(("argv", "match"), [
    (["compare", "--duration", "-1"], "--duration"),
    (["compare", "--duration", "abc"], "--duration"),
    (["compare", "--bogus"], "unrecognized arguments"),
    (["compare", "--loads", "-2"], "load"),
    (["compare", "--controllers", "nope"], "invalid choice"),
    (["simulate", "--controller", "nope"], "invalid choice"),
    (["study", "no_such_study"], "unknown study"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_usage_one_line_exit_2(argv, match, capsys):
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("mpc-muscle: error:")
    assert match in err


def test_simulate_toml(tmp_path, capsys):
    cfg = tmp_path / "run.toml"
    cfg.write_text('controller = "AMPC"\nload = 3.5\nduration = 2.0\n')
    assert main(["simulate", "--config", str(cfg), "--json", "--out", str(tmp_path)]) == 0
    m = json.loads(capsys.readouterr().out)
    assert set(METRIC_KEYS) <= set(m)
    assert (tmp_path / "AMPC_load3p5.csv").exists()
    bad = tmp_path / "bad.toml"
    bad.write_text('colour = "red"\n')
    assert main(["simulate", "--config", str(bad)]) == 2
    assert "unknown key" in capsys.readouterr().err


def test_study_list(capsys):
    assert main(["study", "--list"]) == 0
    assert "table_5_2_pi_vs_mpc" in capsys.readouterr().out


@pytest.mark.parametrize("sub", ["models", "identify", "compare", "simulate", "study"])
def test_help_on_each_subcommand(sub, capsys):
    with pytest.raises(SystemExit) as exc:
        main([sub, "--help"])
    assert exc.value.code == 0
    assert "usage: mpc-muscle" in capsys.readouterr().out


def test_module_entry_point_help():
    p = subprocess.run([sys.executable, "-m", "mpc_muscle.cli", "compare", "--help"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    assert "--duration" in p.stdout


def test_sweep_cli_runs_a_small_grid_and_rejects_bad_grids(tmp_path, capsys):
    out = tmp_path / "sweep.csv"
    assert main(["sweep", "--grid", "Hp=4,5", "load=0", "--duration", "2", "--jobs", "1",
                 "--no-progress", "--out", str(out)]) == 0
    assert "2 configurations, 0 failed" in capsys.readouterr().out
    assert out.read_text().count("\n") == 3
    assert main(["sweep", "--grid", "Hp", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "error" in err


@pytest.mark.filterwarnings("default::mpc_muscle.exceptions.ReachWarning")
def test_compare_says_which_of_its_warnings_are_expected(tmp_path, capsys):
    # a new user's trial: the terminal's only warning (a ReachWarning under 3.5 kg) read as a
    # problem; only report.html said it was expected
    from mpc_muscle.cli import main

    assert main(["compare", "--duration", "6", "--no-figures", "--out", str(tmp_path)]) == 0
    cap = capsys.readouterr()
    assert "ReachWarning" in cap.err
    line = next(ln for ln in cap.out.splitlines() if ln.startswith("warnings above:"))
    assert "1 expected" in line
    assert "under 3.5 kg" in line
