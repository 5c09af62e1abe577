"""The mpc-muscle command line."""

from __future__ import annotations

import json

import pytest

import mpc_muscle as mm
from mpc_muscle.cli import main


def test_models_table(capsys):
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    for name in ("thesis-g3", "thesis-g2", "thesis-g4-bw"):
        assert name in out
    g2 = next(line for line in out.splitlines() if line.startswith("thesis-g2 "))
    assert "NO" in g2
    assert "1.3126" in g2


def test_models_json(capsys):
    assert main(["models", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["thesis-g3"]["stable"] is True
    assert rows["thesis-g3"]["dc_gain"] == pytest.approx(8.291, abs=1e-3)


def test_bad_command_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["frobnicate"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "error" in err


def test_broken_pipe_ends_quietly():
    """``mpc-muscle ... | head``: the reader leaves; no error line, exit 1 (Python's advice)."""
    import subprocess
    import sys
    code = ("import mpc_muscle.cli as c, mpc_muscle.cli.commands as cc\n"
            "def spam(args):\n"
            "    for i in range(10**6):\n"
            "        print('line', i)\n"
            "    return 0\n"
            "cc.cmd_models = spam\n"
            "raise SystemExit(c.main(['models']))\n")
    p = subprocess.run(f'"{sys.executable}" -c "$CODE" | head -1', shell=True, env={
        **__import__("os").environ, "CODE": code}, capture_output=True, text=True, timeout=60)
    assert p.stdout == "line 0\n"
    assert "error" not in p.stderr, p.stderr
    assert "Traceback" not in p.stderr, p.stderr


# -- version, help, exit status ------------------------------------------------------------

def test_version_in_process_and_as_module(capsys):
    import subprocess
    import sys

    import mpc_muscle
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out == f"mpc-muscle {mpc_muscle.__version__}\n"
    p = subprocess.run([sys.executable, "-m", "mpc_muscle.cli", "--version"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    assert p.stdout == f"mpc-muscle {mpc_muscle.__version__}\n"


def test_console_script_version():
    import shutil
    import subprocess

    import mpc_muscle
    exe = shutil.which("mpc-muscle")
    if exe is None:
        pytest.skip("mpc-muscle console script not installed")
    p = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    assert p.stdout.strip() == f"mpc-muscle {mpc_muscle.__version__}"


def test_help_documents_the_exit_status_and_loads_nothing_heavy():
    import subprocess
    import sys
    code = ("import sys\nfrom mpc_muscle.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print([m for m in ('scipy', 'tqdm', 'control', 'pandas', 'matplotlib', 'osqp',"
            " 'numba') if m in sys.modules])\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert "exit status:" in p.stdout
    assert "1  a run or a configuration failed" in p.stdout
    assert "2  a usage error" in p.stdout
    assert p.stdout.strip().splitlines()[-1] == "[]"


def test_bad_value_exits_2_and_a_failed_run_exits_1(monkeypatch, capsys):
    import numpy as np

    import mpc_muscle.experiments as ex
    from mpc_muscle.exceptions import SolverError
    assert main(["simulate", "--duration", "1", "--reference", "sine",
                 "--config", "/no/such/file.toml"]) == 2            # unreadable input
    assert capsys.readouterr().err.startswith("mpc-muscle: error:")

    def failing(exc):
        def run(*a, **kw):
            raise exc
        return run
    for exc, code in ((SolverError("QP infeasible at k = 3"), 1),
                      (np.linalg.LinAlgError("singular matrix"), 1),
                      (FloatingPointError("overflow"), 1),
                      (ValueError("bad setting x = -1 [mm]"), 2)):
        monkeypatch.setattr(ex, "run_configuration", failing(exc))
        assert main(["simulate", "--controller", "PI", "--duration", "1"]) == code, exc
        err = capsys.readouterr().err
        assert err == f"mpc-muscle: error: {exc}\n"


def test_sweep_with_a_failed_configuration_exits_1(tmp_path, capsys):
    good, bad = tmp_path / "good.csv", tmp_path / "bad.csv"
    good.write_text("t,r\n0,90\n10,90\n")
    bad.write_text("not, a\nreference\n")      # present (so it passes the checks), unreadable
    assert main(["sweep", "--grid", "reference=csv", f"reference.path={good},{bad}",
                 "controller=PI", "--duration", "0.5", "--jobs", "1", "-q"]) == 1
    assert "1 failed" in capsys.readouterr().out


# -- one controller naming -------------------------------------------------------------------

def test_controller_names_any_case_and_kinds_in_compare_simulate_sweep(capsys):
    assert main(["compare", "--controllers", "pi", "ONOFF-relay", "--loads", "0",
                 "--duration", "1", "--json", "--no-output"]) == 0
    assert set(json.loads(capsys.readouterr().out)) == {"PI", "OnOff-relay"}
    assert main(["compare", "--controllers", "relay", "--loads", "0", "--duration", "1",
                 "--json", "--no-output"]) == 0                     # a kind
    assert set(json.loads(capsys.readouterr().out)) == {"OnOff-relay"}
    assert main(["simulate", "--controller", "onoff-RELAY", "--duration", "1"]) == 0
    assert capsys.readouterr().out.startswith("On/Off relay")
    assert main(["sweep", "--grid", "controller=pi,OnOff-Relay", "--duration", "0.5",
                 "--jobs", "1", "-q"]) == 0
    out = capsys.readouterr().out
    assert "2 configurations, 0 failed" in out
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--controller", "nope"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'nope'" in err
    assert "AMPC" in err
    assert "mpc" in err


def test_sweep_help_names_the_configurations(capsys):
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "configuration names of compare and simulate" in out


# -- study --list ----------------------------------------------------------------------------

def test_study_list_one_line_description_each(capsys):
    import ast

    from mpc_muscle.cli.commands import studies_dir, study_names
    assert main(["study", "--list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = study_names()
    assert len(lines) == len(names) >= 10
    for name, line in zip(names, lines, strict=True):
        doc = ast.get_docstring(ast.parse((studies_dir() / f"{name}.py").read_text()))
        assert line.split()[0] == name
        assert line[len(name):].strip() == doc.strip().splitlines()[0]


# -- progress --------------------------------------------------------------------------------

class _TTY(__import__("io").StringIO):
    def isatty(self):
        return True


def test_progress_only_on_a_terminal_and_not_when_quiet(monkeypatch, capsys):
    import argparse

    from mpc_muscle.cli import progress
    assert not progress.enabled(argparse.Namespace())               # pytest's stderr: no TTY
    monkeypatch.setattr("sys.stderr", _TTY())
    assert progress.enabled(argparse.Namespace())
    assert not progress.enabled(argparse.Namespace(no_progress=True))
    assert not progress.enabled(argparse.Namespace(global_quiet=True))


def test_compare_bar_on_a_terminal(monkeypatch, capsys):
    import sys

    tty = _TTY()
    monkeypatch.setattr(sys, "stderr", tty)
    assert main(["compare", "--controllers", "PI", "--loads", "0", "3.5", "--duration", "0.5",
                 "--json", "--no-output"]) == 0
    assert "compare:" in tty.getvalue()
    assert "0/2" in tty.getvalue()
    assert "PI, 3.5 kg" in tty.getvalue()
    assert json.loads(capsys.readouterr().out)["PI"]["3.5"]["mean_abs_error"] >= 0
    quiet = _TTY()
    monkeypatch.setattr(sys, "stderr", quiet)
    for flags in (["-q", "compare"], ["compare", "--quiet"], ["compare", "--no-progress"]):
        assert main([*flags, "--controllers", "PI", "--loads", "0", "--duration", "0.5",
                     "--json", "--no-output"]) == 0
    assert quiet.getvalue() == ""


def test_elapsed_indicator_keeps_printed_lines_whole(monkeypatch, capsys):
    import sys
    import time

    from mpc_muscle.cli.progress import Elapsed
    tty = _TTY()
    monkeypatch.setattr(sys, "stderr", tty)
    with Elapsed("fit", True):
        print("a line")
        time.sleep(0.3)
    assert "fit: " in tty.getvalue()
    assert capsys.readouterr().out == "a line\n"
    with Elapsed("fit", False):
        print("b")
    assert capsys.readouterr().out == "b\n"


# -- simulate: reach, Nyquist, units ---------------------------------------------------------

def test_simulate_prints_metrics_with_units(capsys):
    assert main(["simulate", "--controller", "PI", "--duration", "1"]) == 0
    out = capsys.readouterr()
    lines = {ln.split()[0]: ln for ln in out.out.splitlines()[1:]}
    assert lines["mean"].endswith(" mm")
    assert lines["RMS"].endswith(" mm")
    assert "Supply time" in out.out
    assert out.out.count(" ms\n") == 2
    assert "warning" not in out.err


def test_simulate_warns_outside_the_rigs_reach_and_above_nyquist(capsys):
    assert main(["simulate", "--controller", "PI", "--duration", "0.5", "--offset", "150",
                 "--amplitude", "20", "--frequency", "60"]) == 0
    err = capsys.readouterr().err
    # the reach is the rig's static displacement at 0 MPa and at its supply pressure
    from mpc_muscle.rig.load import static_displacement
    P = mm.rig.RigParameters.load()
    lo, hi = static_displacement(P, 0.0, 0.0), static_displacement(P, 0.0, 0.27)
    assert (f"ReachWarning: reference 131 .. 169 mm leaves the rig's reach {lo:.4g} .. "
            f"{hi:.4g} mm") in err
    assert "Nyquist frequency 50 Hz of Ts = 0.01 s" in err
    assert all(ln.startswith("mpc-muscle: warning:") for ln in err.splitlines())
    assert main(["simulate", "--controller", "MPC", "--duration", "0.5", "--load", "3.5",
                 "--frequency", "4.9"]) == 0                         # Ts 0.1 s: 5 Hz Nyquist
    assert "Nyquist" not in capsys.readouterr().err
    assert main(["simulate", "--controller", "MPC", "--duration", "0.5", "--frequency", "5"]) == 0
    assert "Nyquist frequency 5 Hz" in capsys.readouterr().err


def test_aliased_metrics_are_marked_and_say_so(capsys):
    assert main(["simulate", "--controller", "MPC", "--duration", "1", "--frequency", "5"]) == 0
    out = capsys.readouterr()
    assert "metrics do not measure tracking of the 5 Hz sine (they compare the sampled, aliased" \
        in out.err
    head = out.out.splitlines()[0]
    assert "metrics from t = 0.5 s; ALIASED: 5 Hz is at or above the Nyquist frequency 5 Hz" \
        in head
    assert main(["simulate", "--controller", "MPC", "--duration", "1", "--frequency", "4"]) == 0
    assert "ALIASED" not in capsys.readouterr().out


def test_simulate_prints_step_times_with_3_significant_figures(capsys):
    import re
    assert main(["simulate", "--controller", "PI", "--duration", "1"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "step time" in ln]
    assert len(lines) == 2
    for ln in lines:
        value = ln.split()[-2]
        digits = re.sub(r"e.*$", "", value).replace(".", "").lstrip("0")
        assert 1 <= len(digits) <= 3, ln


# -- warnings, missing files, names ----------------------------------------------------------

def test_compare_warnings_are_one_line_each_once(monkeypatch, capsys):
    import warnings

    import mpc_muscle.experiments as ex
    from mpc_muscle.exceptions import ReachWarning
    original = ex.compare

    def warning_compare(*a, **kw):
        for _ in range(3):
            warnings.warn("reference 70 .. 120 mm leaves the reach", ReachWarning, stacklevel=1)
        return original(*a, **kw)
    monkeypatch.setattr(ex, "compare", warning_compare)
    with warnings.catch_warnings():
        warnings.simplefilter("default")   # as a user's shell has it (not pytest -W ignore)
        assert main(["compare", "--controllers", "PI", "--loads", "0", "--duration", "0.5",
                     "--json", "--no-output"]) == 0
    err = capsys.readouterr().err
    assert err == "mpc-muscle: warning: ReachWarning: reference 70 .. 120 mm leaves the reach\n"


@pytest.mark.parametrize(("argv", "message"), [
    (["simulate", "--config", "/nonexistent.toml"], "--config: no such file '/nonexistent.toml'"),
    (["identify", "/nonexistent.csv"], "identify: no such file '/nonexistent.csv'"),
    (["calibrate", "x.csv", "--out", "o", "--rig", "/no.toml"], "--rig: no such file '/no.toml'"),
])
def test_a_missing_file_is_named_by_its_option(argv, message, capsys):
    assert main(argv) == 2
    assert capsys.readouterr().err == f"mpc-muscle: error: {message}\n"


@pytest.mark.parametrize(("verb", "name", "near"), [
    (["simulate", "--controller"], "predictive_onoff", "predictive-onoff"),
    (["compare", "--controllers"], "OnOff pred", "OnOff-pred"),
    (["export", "--out", "o"], "ampc_", "AMPC"),
])
def test_an_unknown_controller_gets_a_did_you_mean(verb, name, near, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*verb, name])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"invalid choice: {name!r}; did you mean {near}" in err
    with pytest.raises(SystemExit):
        main(["simulate", "--controller", "zzzz"])
    assert "did you mean" not in capsys.readouterr().err


def test_compare_json_help_says_files_are_still_written(capsys):
    with pytest.raises(SystemExit):
        main(["compare", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "changes only what is printed: the files are still written to --out" in out
    assert "--no-output writes none" in out.replace("--no- output", "--no-output")


def test_resolve_suggests_the_close_names():
    # one home of the suggestion (configs), used by every front end
    from mpc_muscle.configs import resolve, suggestions

    assert suggestions("predictive_onoff")[0] == "predictive-onoff"
    assert suggestions("OnOff pred")[0] == "OnOff-pred"
    with pytest.raises(ValueError, match="did you mean predictive-onoff"):
        resolve("predictive_onoff")
