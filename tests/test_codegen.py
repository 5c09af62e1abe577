"""Code generation (issue "embedded code generation"): the framework and the PI controller."""

from __future__ import annotations

import math

import numpy as np
import pytest
from codegen_support import ABSURD, compiled, lockstep, needs_cc

import mpc_muscle as mm


def test_export_writes_header_and_sources_and_names_them(tmp_path):
    e = mm.codegen.export(mm.PI(0.65, 12.12, 0.01), tmp_path, name="pi_thesis")
    assert e.header.name == "pi_thesis.h"
    assert [p.name for p in e.sources] == ["pi_thesis.c", "pi_thesis_bench.c"]
    h = e.header.read_text()
    for sym in ("pi_thesis_init", "pi_thesis_step", "pi_thesis_reset", "pi_thesis_state"):
        assert sym in h
    src = e.sources[0].read_text()
    assert "malloc" not in src
    assert "printf" not in src
    assert "stdio" not in src


@pytest.mark.parametrize("name", ["1abc", "a-b", "", "x" * 60, 3])
def test_export_refuses_a_bad_name(tmp_path, name):
    with pytest.raises(ValueError, match="name must be a C identifier"):
        mm.codegen.export(mm.PI(1.0, 1.0, 0.01), tmp_path, name=name)


def test_export_refuses_a_controller_it_cannot_export(tmp_path):
    class Mine(mm.Controller):
        Ts = 0.1

        def step(self, y, r):
            return 0.0

        def reset(self):
            pass

    with pytest.raises(ValueError, match="Mine cannot be exported"):
        mm.codegen.export(Mine(), tmp_path)


def test_missing_compiler_is_a_clear_error(tmp_path, monkeypatch):
    e = mm.codegen.export(mm.PI(1.0, 1.0, 0.01), tmp_path)
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(ValueError, match="no C compiler found"):
        e.compile()


@needs_cc
@pytest.mark.parametrize("aw", ["clamp", "backcalc", "none"])
def test_pi_in_c_equals_python_on_the_rig(tmp_path, aw):
    kw = dict(kp=0.65, ki=12.12, Ts=0.01, anti_windup=aw)
    c = compiled(mm.PI(**kw), tmp_path)
    upy, uc, spy, sc = lockstep(mm.PI(**kw), c, n=10_000, load_kg=3.5, bad_every=101)
    assert np.max(np.abs(np.subtract(upy, uc))) <= 1e-9
    assert spy == sc
    assert "bad_measurement" in sc


@needs_cc
def test_pi_absurd_measurements_give_the_python_safe_command(tmp_path):
    py, c = mm.PI(0.65, 12.12, 0.01), compiled(mm.PI(0.65, 12.12, 0.01), tmp_path)
    for y in (10.0, 12.0, *ABSURD, "text", None, 10**400, 30.0):
        a, b = py.step(y, 50.0), c.step(y, 50.0)
        assert a == b
        assert math.isfinite(b)
        assert py.info.status == c.info.status
    c.reset()
    py.reset()
    assert c.step(5.0, 20.0) == py.step(5.0, 20.0)


@needs_cc
def test_compiled_controller_runs_in_simulate(tmp_path):
    c = compiled(mm.PI(0.65, 12.12, 0.01), tmp_path)
    run_c = mm.simulate(mm.VirtualRig(Ts=0.01, seed=1), c, lambda t: 40.0, 5.0)
    run_py = mm.simulate(mm.VirtualRig(Ts=0.01, seed=1), mm.PI(0.65, 12.12, 0.01),
                         lambda t: 40.0, 5.0)
    assert np.array_equal(run_c.command, run_py.command)
    assert np.array_equal(run_c.measured, run_py.measured)


@needs_cc
def test_bench_times_inside_c(tmp_path):
    c = compiled(mm.PI(0.65, 12.12, 0.01), tmp_path)
    us, ns = c.bench(np.linspace(0, 50, 1000), 40.0)
    assert us.shape == ns.shape == (1000,)
    assert np.all(ns >= 0)
    assert np.all(np.abs(us) <= 10)


@needs_cc
def test_compiled_controller_runs_in_the_realtime_loop(tmp_path):
    # the loop validates commands and handles faults the same for the C controller
    from mpc_muscle.realtime.clocks import SimulatedClock

    recs = []
    for ctrl in (mm.PI(0.65, 12.12, 0.01), compiled(mm.PI(0.65, 12.12, 0.01), tmp_path)):
        recs.append(mm.run_realtime(mm.VirtualRig(Ts=0.01, seed=2), ctrl, 40.0, 300,
                                    clock=SimulatedClock(), seed=2))
    a, b = recs
    assert a.overruns == b.overruns == 0
    np.testing.assert_array_equal(a.command, b.command)
    assert np.abs(40.0 - b.measured[-50:]).mean() < 2.0


@needs_cc
def test_compiled_mpc_gets_its_preview_in_simulate_and_the_loop(tmp_path):
    # the loops feed a compiled controller its horizon's preview (not one sample): the exported
    # exact MPC then gives the Python exact MPC's commands
    from mpc_muscle.realtime.clocks import SimulatedClock

    conf = mm.configs.resolve("MPC", solver="active-set")
    c = compiled(conf.build(), tmp_path)
    assert c.preview == 5
    assert mm.controllers.base.preview_length(c) == 5
    ref = mm.references.thesis_sine(0.0)
    a = mm.simulate(mm.VirtualRig(Ts=0.1, seed=3), conf.build(), ref, 20.0)
    b = mm.simulate(mm.VirtualRig(Ts=0.1, seed=3), c, ref, 20.0)
    assert np.max(np.abs(a.command - b.command)) <= 1e-9
    la = mm.run_realtime(mm.VirtualRig(Ts=0.1, seed=3), conf.build(), ref, 100,
                         clock=SimulatedClock(), seed=3)
    lb = mm.run_realtime(mm.VirtualRig(Ts=0.1, seed=3), c, ref, 100, clock=SimulatedClock(),
                         seed=3)
    assert np.max(np.abs(la.command - lb.command)) <= 1e-9


def test_header_states_units_bounds_and_c_linkage(tmp_path):
    e = mm.codegen.export(mm.PI(0.65, 12.12, 0.01, u_min=-5.0, u_max=8.0), tmp_path)
    h = e.header.read_text()
    assert 'extern "C"' in h
    assert "pi_TS" in h
    assert "/* 0.01 */" in h
    assert "pi_U_MIN (-0x1.4" in h
    assert "/* -5 */" in h
    assert "/* 8 */" in h
    assert "pi_MODE_KEEP" not in h            # a voltage controller
    assert "must not be NULL" in h
    assert "ffast-math" in h


@pytest.mark.parametrize("name", ["int", "_x", "while"])
def test_export_refuses_keywords_and_reserved_names(tmp_path, name):
    with pytest.raises(ValueError, match="not a keyword"):
        mm.codegen.export(mm.PI(1.0, 1.0, 0.01), tmp_path, name=name)


@needs_cc
def test_relative_output_directory_compiles(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    c = mm.codegen.export(mm.PI(0.65, 12.12, 0.01), "out/pi_c").compile()
    assert c.step(10.0, 20.0) == mm.PI(0.65, 12.12, 0.01).step(10.0, 20.0)


def test_an_unresolvable_compiler_is_named(tmp_path, monkeypatch):
    e = mm.codegen.export(mm.PI(1.0, 1.0, 0.01), tmp_path)
    monkeypatch.setenv("CC", "arm-none-eabi-gcc-missing")
    with pytest.raises(ValueError, match="CC = 'arm-none-eabi-gcc-missing' is not an"):
        e.compile()
    monkeypatch.delenv("CC")
    with pytest.raises(ValueError, match="compiler = '/nonexistent/gcc'"):
        e.compile(compiler="/nonexistent/gcc")


@needs_cc
def test_a_compiler_error_is_a_compile_error(tmp_path):
    e = mm.codegen.export(mm.PI(1.0, 1.0, 0.01), tmp_path)
    e.sources[0].write_text(e.sources[0].read_text() + "\nstatic int unused_thing;\n")
    with pytest.raises(mm.exceptions.CompileError, match="unused_thing"):
        e.compile()
