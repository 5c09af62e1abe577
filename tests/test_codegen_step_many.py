"""The compiled wrapper's batch call and its lean per-step path (issue 27, item 3).

* ``CompiledController.step_many(ys, rs)`` (``NAME_step_many`` in C, one call for a whole
  recorded loop) gives, for every exportable kind, the commands of stepping one by one bit for
  bit, the same statuses, the same state after it and the last step's ``info``.
* ``step`` takes the fast path only for a float64 preview of exactly ``preview`` values or a
  float; every other form of ``r`` (lists, tuples, object arrays, longer previews) and of
  ``y`` (None, text, numpy scalars, absurd floats) gives what the checked path gives.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from codegen_support import ABSURD, compiled, exportable_kinds, needs_cc

import mpc_muscle as mm
from mpc_muscle.codegen.cwriter import MODE_CODES
from mpc_muscle.valve_mode import ValveMode

KINDS = exportable_kinds()
N = 300


def _inputs(n, H, seed=0):
    """Measurements [mm] with a bad one every 23 samples and previews ``(n, H)`` [mm]."""
    rng = np.random.default_rng(seed)
    k = np.arange(n + H + 1)
    ref = 60.0 + 30.0 * np.sin(0.07 * k) + np.where((k // 17) % 2 == 0, 15.0, -15.0)
    y = 55.0 + 25.0 * np.sin(0.07 * k[:n] - 0.4) + rng.normal(0.0, 0.5, n)
    for i in range(22, n, 23):
        y[i] = ABSURD[(i // 23) % len(ABSURD)]
    rs = np.array([ref[i + 1: i + 1 + H] for i in range(n)])
    return y, rs


_CODE = {v: float(c) for c, v in MODE_CODES.items()}


def _value(u):
    """A command [V], or the valve mode's C code (what ``step_many`` returns)."""
    return _CODE[u.value] if isinstance(u, ValveMode) else u


@needs_cc
@pytest.mark.parametrize("kind", list(KINDS))
def test_step_many_equals_stepping_one_by_one_bit_for_bit(tmp_path, kind):
    c = compiled(KINDS[kind](), tmp_path)
    y, rs = _inputs(N, c.preview)
    one = [(_value(c.step(float(y[k]), rs[k])), c.info.status) for k in range(N)]
    state_one = c._state.raw
    after_one = _value(c.step(40.0, rs[0]))
    c.reset()
    us, st = c.step_many(y, rs)
    assert us.dtype == np.float64
    assert us.shape == (N,)
    want_u = np.array([u for u, _ in one])
    assert np.array_equal(us.view(np.int64), want_u.view(np.int64)), kind
    assert st.tolist() == [s for _, s in one]
    assert "bad_measurement" in st.tolist()
    assert c.info.status == one[-1][1]
    assert c._state.raw == state_one
    assert _value(c.step(40.0, rs[0])) == after_one


@needs_cc
@pytest.mark.parametrize("kind", ["MPC-box", "AMPC", "G4-auto", "PI"])
def test_step_many_reference_forms_are_those_of_step(tmp_path, kind):
    c = compiled(KINDS[kind](), tmp_path)
    y, rs = _inputs(60, c.preview)
    short = rs[:, :1]
    for batch, per_step in ((rs[:, 0], lambda k: float(rs[k, 0])),      # one per step
                            (short, lambda k: short[k]),                # extended
                            (np.hstack([rs, rs + 1.0]), lambda k: rs[k]),  # truncated
                            (50.0, lambda k: 50.0)):
        c.reset()
        want = [_value(c.step(float(y[k]), per_step(k))) for k in range(y.size)]
        c.reset()
        us, _ = c.step_many(y, batch)
        assert np.array_equal(us, want)


@needs_cc
def test_step_many_refuses_what_step_refuses(tmp_path):
    c = compiled(KINDS["MPC-box"](), tmp_path)
    y, rs = _inputs(10, c.preview)
    bad = rs.copy()
    bad[4, 2] = math.nan
    before = c._state.raw
    with pytest.raises(ValueError, match=r"rs must .*\[mm\].*1e\+?0?6.*step 4, preview slot 2"):
        c.step_many(y, bad)
    with pytest.raises(ValueError, match=r"rs must .*\[mm\].*1e\+?0?6"):
        c.step_many(y, 2e6)
    assert c._state.raw == before
    with pytest.raises(ValueError, match=r"ys must be real numbers \[mm\]"):
        c.step_many(["a", "b"], 1.0)
    with pytest.raises(ValueError, match=r"ys must be a non-empty 1-d"):
        c.step_many([], 1.0)
    with pytest.raises(ValueError, match=r"rs must be .*shape \(10, m\)"):
        c.step_many(y, rs[:5])


@needs_cc
@pytest.mark.parametrize("kind", ["MPC-box", "G4-auto"])
def test_every_form_of_r_and_y_gives_the_checked_result(tmp_path, kind):
    ctrl = KINDS[kind]()
    a, b = compiled(ctrl, tmp_path / "a"), compiled(KINDS[kind](), tmp_path / "b")
    y, rs = _inputs(40, a.preview)
    forms = [lambda r: r.tolist(), lambda r: tuple(r), lambda r: np.array(r, dtype=object),
             lambda r: np.concatenate([r, [1e300]]),  # longer: the tail is not read
             lambda r: np.asfortranarray(r), lambda r: r[::1].copy()]
    ys = [None, "x", np.float64(math.nan), np.array(1e7), 1e7, -math.inf, True]
    for k in range(y.size):
        r = rs[k]
        want = _value(a.step(float(y[k]), r))
        got = _value(b.step(float(y[k]), forms[k % len(forms)](r)))
        assert got == want
        assert a.info.status == b.info.status
    for bad_y in ys:
        want = _value(a.step(math.nan, rs[0]))
        got = _value(b.step(bad_y, rs[0]))
        assert got == want, bad_y
        assert b.info.status == a.info.status == "bad_measurement", bad_y
    assert a._state.raw == b._state.raw


@needs_cc
def test_info_is_made_once_per_step_from_the_c_status(tmp_path):
    c = compiled(KINDS["MPC-box"](), tmp_path)
    c.step(10.0, 20.0)
    first = c.info
    assert first is c.info
    assert isinstance(first, mm.StepInfo)
    c.step(math.nan, 20.0)
    assert c.info is not first
    assert c.info.status == "bad_measurement"
    assert c.info.fallback
    c.info = mm.StepInfo(status="mine")
    assert c.info.status == "mine"
    c.reset()
    assert c.info.status == "ok"
    with pytest.raises(ValueError, match=r"r must .*\[mm\]"):
        c.step(10.0, np.array([20.0, 20.0, math.inf, 20.0, 20.0]))
