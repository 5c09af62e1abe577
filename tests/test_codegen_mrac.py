"""Code generation of MRAC (thesis 5.3): projection update, b_1 projection, innovation gate."""

from __future__ import annotations

import math

import numpy as np
import pytest
from codegen_support import ABSURD, compiled, lockstep, needs_cc

import mpc_muscle as mm

G2 = mm.configs.resolve("MRAC").build().model


@needs_cc
@pytest.mark.parametrize("load_kg", [0.0, 3.5])
def test_thesis_mrac_in_c_equals_python_on_the_rig(tmp_path, load_kg):
    cfg = mm.configs.resolve("MRAC")
    py, c = cfg.build(), compiled(cfg.build(), tmp_path)
    upy, uc, spy, sc = lockstep(py, c, n=10_000, load_kg=load_kg, bad_every=97)
    # the same IEEE double operations in the same order (mpc_muscle._ordered.dot, C built with
    # -ffp-contract=off): equal to the bit, on any numpy / BLAS / CPU that rounds to nearest
    assert np.array_equal(upy, uc)
    assert spy == sc
    assert "bad_measurement" in sc
    assert np.ptp(upy) > 1.0          # the loop moves


@needs_cc
@pytest.mark.parametrize("kw", [
    dict(lam=1.5, eps=0.2, ref_pole=0.6),
    dict(innovation_gate=None, b1_min=0.01),
    dict(adapt=False, u_min=-5.0, u_max=8.0),
    dict(innovation_gate=mm.InnovationGate(k=3.0, floor=0.5, persist=1, warmup=5)),
])
def test_mrac_settings_in_c_equal_python(tmp_path, kw):
    py, c = mm.MRAC(G2, **kw), compiled(mm.MRAC(G2, **kw), tmp_path)
    upy, uc, spy, sc = lockstep(py, c, n=3_000, load_kg=2.0, seed=2, bad_every=61)
    assert np.array_equal(upy, uc)
    assert spy == sc


@needs_cc
def test_mrac_theta_and_gate_follow_python(tmp_path):
    py, c = mm.MRAC(G2), compiled(mm.MRAC(G2), tmp_path)
    ys = 50.0 + 0.1 * np.arange(80.0)
    ys[[40, 55, 70]] += 45.0             # one-sample spikes
    for y in ys:
        assert py.step(y, 40.0) == c.step(y, 40.0)
    assert py.innovation_gate.rejected > 0


@needs_cc
def test_mrac_absurd_measurements_hold_the_python_command(tmp_path):
    py, c = mm.MRAC(G2), compiled(mm.MRAC(G2), tmp_path)
    for y in (10.0, 12.0, *ABSURD, "text", None, 10**400, 30.0, 31.0):
        a, b = py.step(y, 50.0), c.step(y, 50.0)
        assert a == b
        assert math.isfinite(b)
        assert py.info.status == c.info.status
    c.reset()
    py.reset()
    assert c.step(5.0, 20.0) == py.step(5.0, 20.0)
    with pytest.raises(ValueError, match="finite"):
        c.step(10.0, math.nan)


@needs_cc
def test_mrac_g3_structure_in_c(tmp_path):
    g3 = mm.catalog.load("thesis-g3").with_theta([1.4406, -0.4619, 0.1766])
    py, c = mm.MRAC(g3), compiled(mm.MRAC(g3), tmp_path)
    upy, uc, _, _ = lockstep(py, c, n=2_000, load_kg=1.0)
    assert np.array_equal(upy, uc)


def test_mrac_with_input_delay_is_refused():
    # MRAC itself refuses nk != 1, so the emitter never sees one; its message names it
    with pytest.raises(mm.exceptions.ModelError, match="nk = 1"):
        mm.MRAC(mm.ARX([0.9, 0.3], 1, 1, 2, 0.01))


@needs_cc
def test_mrac_state_and_tables_are_small(tmp_path):
    c = compiled(mm.MRAC(G2), tmp_path)
    assert c.table_bytes == 32
    assert c.state_bytes <= 160
    us, ns = c.bench(np.linspace(90, 110, 500), 100.0)
    assert np.all(np.abs(us) <= 10)
    assert np.all(ns >= 0)
