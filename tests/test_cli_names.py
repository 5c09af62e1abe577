"""One name rule for every verb that writes files (issue 23, item 8).

Provenance: ``mpc-muscle identify LOG --name ../../escaped --out DIR`` wrote the TOML and the
PNG two folders above DIR (``export`` checked its name, ``identify`` did not), and a name
outside the Basic Multilingual Plane wrote a TOML the catalogue could not read back.
"""

from __future__ import annotations

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle import cli


def _log(path):
    g3 = mm.catalog.load("thesis-g3")
    u = mm.prbs(400, bit_period=5, seed=0, levels=(-5, 5))
    t = np.arange(u.size) * 0.1
    np.savetxt(path, np.column_stack([t, u, g3.simulate(u)]), delimiter=",",
               header="t [s],u [V],l [mm]", comments="")
    return path


def _main(argv):
    """``cli.main(argv)``'s exit status (argparse's usage errors exit through SystemExit)."""
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return exc.code


def _files(root):
    return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())


BAD_NAMES = ["../../escaped", "../x", "a/b", "a\\b", "/abs", ".", "..", ".hidden", "",
             "x" * 101, "model\U0001F600", "modèle", "a b", "a\x00b", "CON", "nul.txt", "a.",
             "-rf"]
GOOD_NAMES = ["identified", "G3-fit_2", "run.v2", "MPC_load3p5", "x" * 100]


@pytest.mark.parametrize("name", BAD_NAMES)
def test_file_name_rule_refuses_what_leaves_the_folder_or_cannot_be_read_back(name):
    from mpc_muscle._validate import file_name

    with pytest.raises(ValueError, match=r"--name must be a file name .*got"):
        file_name(name, "--name")


@pytest.mark.parametrize("name", GOOD_NAMES)
def test_file_name_rule_keeps_ordinary_names(name):
    from mpc_muscle._validate import file_name

    assert file_name(name, "--name") == name


@pytest.mark.parametrize("name", ["../../escaped", "model\U0001F600", ".hidden"])
def test_identify_writes_nothing_for_a_bad_name(tmp_path, capsys, name):
    log = _log(tmp_path / "log.csv")
    out = tmp_path / "a" / "b"
    before = _files(tmp_path)
    assert _main(["identify", str(log), "--out", str(out), "--name", name, "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "argument --name: must be a file name" in err, err
    assert _files(tmp_path) == before           # nothing written, above --out or in it
    assert not (tmp_path / "escaped.toml").exists()


def test_identify_with_a_good_name_writes_a_toml_the_catalogue_reads(tmp_path, capsys):
    log = _log(tmp_path / "log.csv")
    out = tmp_path / "out"
    assert _main(["identify", str(log), "--out", str(out), "--name", "G3-fit_2.v1",
                  "--load-kg", "0", "-q"]) == 0
    assert "G3-fit_2.v1" in mm.catalog.load_file(out / "G3-fit_2.v1.toml")
    assert (out / "G3-fit_2.v1-compare.png").is_file()


def test_simulate_and_export_use_the_same_rule(tmp_path, capsys):
    out = tmp_path / "o"
    assert _main(["simulate", "--duration", "1", "--out", str(out), "--name", "../up"]) == 2
    assert "argument --name: must be a file name" in capsys.readouterr().err
    assert not out.exists()
    assert not (tmp_path / "up.csv").exists()
    assert _main(["export", "PI", "--out", str(out), "--name", "../up"]) == 2
    assert "argument --name: must be a file name" in capsys.readouterr().err
    # the C identifier rule stays on top of it for export
    assert _main(["export", "PI", "--out", str(out), "--name", "pi.v2"]) == 2
    assert "C identifier" in capsys.readouterr().err
    assert not out.exists()
