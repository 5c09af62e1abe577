"""``mm.codegen.load(directory)``: a build of ``mpc-muscle export --compile`` loaded again
without exporting (SPEC section 13; issue 26 item 7).

Before: ``mm.codegen`` had no ``load``; a CLI-exported build could only be used by exporting
the controller again in Python.
"""

from __future__ import annotations

import json

import pytest
from codegen_support import lockstep, needs_cc

import mpc_muscle as mm
from mpc_muscle.cli import main
from mpc_muscle.configs import resolve


def _cli_export(name, out, *extra):
    assert main(["export", name, "--out", str(out), "--compile", *extra]) == 0


@needs_cc
@pytest.mark.parametrize("name", ["PI", "OnOff-pred"])
def test_a_cli_build_loads_and_steps_as_the_python_controller(name, tmp_path, capsys):
    _cli_export(name, tmp_path)
    capsys.readouterr()
    c = mm.codegen.load(tmp_path)
    py = resolve(name).build()
    assert isinstance(c, mm.codegen.compiled.CompiledController)
    assert c.export.controller is None
    assert (c.Ts, c.u_min, c.u_max, c.preview) == (py.Ts, py.u_min, py.u_max,
                                                   getattr(py, "horizon", 1))
    upy, uc, spy, sc = lockstep(py, c, n=1500, load_kg=3.5, preview=c.preview, bad_every=97)
    assert upy == uc              # the same doubles (PI) / the same modes (On/Off)
    assert spy == sc
    assert "bad_measurement" in sc


@needs_cc
def test_load_picks_a_build_by_name_and_refuses_what_does_not_match(tmp_path, capsys):
    _cli_export("PI", tmp_path, "--name", "pi_a")
    _cli_export("OnOff-relay", tmp_path, "--name", "relay_b")
    capsys.readouterr()
    with pytest.raises(ValueError, match=r"holds the builds pi_a, relay_b: give name"):
        mm.codegen.load(tmp_path)
    relay = mm.codegen.load(tmp_path, name="relay_b")
    assert relay.step(10.0, 50.0) is mm.ValveMode.SUPPLY
    with pytest.raises(ValueError, match=r"name: no build 'mpc' in .*found: pi_a, relay_b"):
        mm.codegen.load(tmp_path, name="mpc")
    # a source edited after the build: the library is not that code any more
    src = tmp_path / "pi_a.c"
    src.write_text(src.read_text() + "\n/* edited */\n")
    with pytest.raises(ValueError, match=r"pi_a.c changed since the build 'pi_a' was compiled"):
        mm.codegen.load(tmp_path, name="pi_a")
    # a record that is not one
    rec = tmp_path / "build" / "relay_b.build.json"
    rec.write_text(json.dumps({"format": 1, "name": "relay_b"}))
    with pytest.raises(ValueError, match=r"not a build record of this version .*missing: library"):
        mm.codegen.load(tmp_path, name="relay_b")


def test_load_without_a_build_says_how_to_make_one(tmp_path):
    mm.codegen.export(mm.PI(0.65, 12.12, 0.01), tmp_path)      # sources only, not compiled
    with pytest.raises(ValueError, match=r"directory: no compiled export in .*"
                                         r"mpc-muscle export NAME --out DIR --compile"):
        mm.codegen.load(tmp_path)
    with pytest.raises(ValueError, match="name must be a C identifier"):
        mm.codegen.load(tmp_path, name="../x")
