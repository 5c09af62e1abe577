"""``mpc-muscle export NAME --out DIR [--name PREFIX] [--compile]``: files, footprint, errors."""

from __future__ import annotations

import shutil

import pytest

from mpc_muscle.cli import main

needs_cc = pytest.mark.skipif(not any(shutil.which(c) for c in ("cc", "gcc", "clang")),
                              reason="no C compiler")


def test_export_pi_writes_the_sources_and_prints_the_footprint(tmp_path, capsys):
    assert main(["export", "pi", "--out", str(tmp_path)]) == 0     # a kind, any case
    out = capsys.readouterr().out
    assert out.startswith("PI (PI, Kp 0.65")
    assert "memory: constant tables 0 bytes" in out
    assert "state" not in out
    assert {p.name for p in tmp_path.iterdir()} >= {"pi.h", "pi.c", "pi_bench.c"}


@needs_cc
def test_export_compile_reports_the_state_bytes(tmp_path, capsys):
    assert main(["export", "MPC", "--out", str(tmp_path), "--name", "ctl", "--compile"]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "ctl.h").exists()
    assert (tmp_path / "ctl.c").exists()
    tables = int(out.split("constant tables ")[1].split()[0])
    state = int(out.split("compiled: state ")[1].split()[0])
    assert tables > 0
    assert state > 0
    assert f"tables + state {tables + state} bytes" in out


@pytest.mark.parametrize(("argv", "match"), [
    (["export", "nope", "--out", "x"], "invalid choice: 'nope'"),
    (["export", "PI"], "--out"),
])
def test_export_usage_errors_exit_2(argv, match, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert match in err


def test_bad_prefix_or_a_kind_not_exportable_exits_2(tmp_path, monkeypatch, capsys):
    import mpc_muscle.codegen as cg
    assert main(["export", "PI", "--out", str(tmp_path), "--name", "1pi"]) == 2
    assert "C identifier" in capsys.readouterr().err

    def refuse(controller, directory, name=None):
        raise ValueError(f"{type(controller).__name__} cannot be exported yet")
    monkeypatch.setattr(cg, "export", refuse)
    assert main(["export", "OnOff-pred-BW", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err == ("mpc-muscle: error: PredictiveOnOff cannot be exported "
                                       "yet\n")


def test_failed_compilation_exits_1_and_no_compiler_exits_2(tmp_path, monkeypatch, capsys):
    false = shutil.which("false")
    if false is None:
        pytest.skip("no `false` program")
    monkeypatch.setenv("CC", false)                 # a "compiler" that fails: SolverError
    assert main(["export", "PI", "--out", str(tmp_path), "--compile"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("mpc-muscle: error: compiling pi failed")
    monkeypatch.delenv("CC")
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))  # no cc, gcc, clang: ValueError
    assert main(["export", "PI", "--out", str(tmp_path), "--compile"]) == 2
    assert "no C compiler found" in capsys.readouterr().err


@pytest.mark.parametrize(("config", "name"), [("AMPC", "mpc"), ("MRAC", "gate"),
                                          ("OnOff-pred", "update")])
def test_a_clashing_name_exits_2_before_writing(tmp_path, capsys, config, name):
    out = tmp_path / "out"
    assert main(["export", config, "--out", str(out), "--name", name, "--compile"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"mpc-muscle: error: name {name!r} clashes with")
    assert not out.exists()


def test_a_compiler_that_writes_nothing_exits_1(tmp_path, monkeypatch, capsys):
    true = shutil.which("true")
    if true is None:
        pytest.skip("no `true` program")
    monkeypatch.setenv("CC", true)
    assert main(["export", "PI", "--out", str(tmp_path), "--compile"]) == 1
    assert "produced no library" in capsys.readouterr().err
