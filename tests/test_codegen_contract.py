"""The exported C keeps its header's contract for every kind (issue 23, items 2 and 14).

* A reference that is NaN, +-inf or beyond +-1e6 mm in any preview slot gives the safe command
  (the last command held, or Keep) with ``STATUS_FALLBACK`` and leaves the state as it was: the
  next step equals a run without the bad step. Python refuses the same references with a
  ValueError naming r, its unit and the range (the Python and the compiled wrapper alike).
* A name that clashes with a generated helper is refused before anything is written; a
  "compiler" that produces nothing is a CompileError naming it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from codegen_support import BAD_REFERENCES, RawC, compiled, exportable_kinds, needs_cc

import mpc_muscle as mm
from mpc_muscle.valve_mode import ValveMode

KINDS = exportable_kinds()
N_STEPS = 40
BAD_AT = 15


def _inputs(n, H, seed=0):
    """Measurements around a slowly moving muscle and a reference preview of length H [mm]."""
    rng = np.random.default_rng(seed)
    k = np.arange(n + H + 1)
    ref = 60.0 + 30.0 * np.sin(0.11 * k) + np.where((k // 13) % 2 == 0, 15.0, -15.0)
    y = 55.0 + 25.0 * np.sin(0.11 * k[:n] - 0.4) + rng.normal(0.0, 0.5, n)
    return y, [ref[i + 1: i + 1 + H] for i in range(n)]


def _safe(value_before, is_mode, lo, hi):
    if is_mode:
        return 0.0
    return min(max(value_before, lo), hi)


@needs_cc
@pytest.mark.parametrize("kind", list(KINDS))
def test_bad_reference_in_any_slot_is_refused_by_the_c_with_state_unchanged(tmp_path, kind):
    ctrl = KINDS[kind]()
    c = compiled(ctrl, tmp_path)
    H = c.preview
    is_mode = c.export.output == "mode"
    y, refs = _inputs(N_STEPS, H)
    base = RawC(c)
    want = [base.step(y[k], refs[k]) for k in range(N_STEPS)]
    assert all(st != "fallback" for _, st in want[BAD_AT:]), want
    failures = []
    for slot in range(H):
        for bad in BAD_REFERENCES:
            run = RawC(c)
            got = [run.step(y[k], refs[k]) for k in range(BAD_AT)]
            before = run.state()
            r = np.array(refs[BAD_AT], dtype=float)
            r[slot] = bad
            u, st = run.step(y[BAD_AT], r)
            safe = _safe(got[-1][0], is_mode, c.u_min, c.u_max)
            if st != "fallback" or u != safe:
                failures.append(f"slot {slot} r={bad}: {u} {st} (want {safe} fallback)")
                continue
            if run.state() != before:
                failures.append(f"slot {slot} r={bad}: the state changed")
                continue
            rest = [run.step(y[k], refs[k]) for k in range(BAD_AT, N_STEPS)]
            if rest != want[BAD_AT:]:
                k0 = next(i for i, (a, b) in enumerate(zip(rest, want[BAD_AT:], strict=True)) if a != b)
                failures.append(f"slot {slot} r={bad}: step {BAD_AT + k0} after it "
                                f"{rest[k0]} != {want[BAD_AT + k0]} without it")
    assert not failures, f"{kind}: {len(failures)} of {H * len(BAD_REFERENCES)}: " \
                         + "; ".join(failures[:6])


@pytest.mark.parametrize("kind", list(KINDS))
def test_python_refuses_the_same_references_naming_r_unit_and_range(kind):
    ctrl = KINDS[kind]()
    H = mm.controllers.base.preview_length(ctrl)
    y, refs = _inputs(N_STEPS, H)
    want = []
    for k in range(N_STEPS):
        a = ctrl.step(y[k], refs[k])
        want.append(a.value if isinstance(a, ValveMode) else a)
    for slot in range(H):
        for bad in BAD_REFERENCES:
            # a fresh controller per case: the box-QP MPC's commands after a few reset()s
            # differ from a fresh one's in the last bit (its solver's caches), which is not
            # what this test is about
            ctrl = KINDS[kind]()
            for k in range(BAD_AT):
                ctrl.step(y[k], refs[k])
            r = np.array(refs[BAD_AT], dtype=float)
            r[slot] = bad
            with pytest.raises(ValueError, match=r"r must .*\[mm\].*1e\+?0?6"):
                ctrl.step(y[BAD_AT], r)
            if H == 1:
                with pytest.raises(ValueError, match=r"r must .*\[mm\].*1e\+?0?6"):
                    ctrl.step(y[BAD_AT], bad)          # the scalar fast paths
            rest = []
            for k in range(BAD_AT, N_STEPS):
                a = ctrl.step(y[k], refs[k])
                rest.append(a.value if isinstance(a, ValveMode) else a)
            assert rest == want[BAD_AT:], (kind, slot, bad)


@needs_cc
def test_the_compiled_wrapper_refuses_what_python_refuses(tmp_path):
    c = compiled(KINDS["MPC-box"](), tmp_path)
    for bad in (math.nan, 1e300, -2e6):
        with pytest.raises(ValueError, match=r"r must .*\[mm\].*1e\+?0?6"):
            c.step(10.0, [20.0, 20.0, bad])
    c.step(10.0, 1e6)                                   # the limit itself is a reference
    with pytest.raises(ValueError, match="rs must"):
        c.bench([1.0, 2.0], 1e300)


# -- item 14: names that clash with generated helpers; a compiler that writes nothing ----------
@pytest.mark.parametrize(("kind", "name", "helper"), [
    ("AMPC", "mpc", "mpc_step"),
    ("MRAC", "gate", "gate_reset"),
    ("G4-auto", "update", "update_state"),
    ("BW-enum", "jump", "jump_reset"),
])
def test_a_name_that_clashes_with_a_generated_helper_is_refused(tmp_path, kind, name, helper):
    with pytest.raises(ValueError, match=rf"name {name!r} clashes with .*{helper}"):
        mm.codegen.export(KINDS[kind](), tmp_path / "out", name=name)
    assert not (tmp_path / "out").exists()              # refused before anything is written


@needs_cc
@pytest.mark.parametrize("kind", list(KINDS))
def test_every_name_the_export_accepts_compiles(tmp_path, kind):
    # the clash check must not refuse too much: the class name and the helper-like names of
    # the other kinds compile
    for name in ("ctl", "mpc", "gate", "update", "jump"):
        try:
            e = mm.codegen.export(KINDS[kind](), tmp_path / name, name=name)
        except ValueError as exc:
            if "clashes with" not in str(exc):      # a refusal for any other reason fails
                raise
            continue
        e.compile()


def test_a_compiler_that_produces_nothing_is_a_compile_error(tmp_path, monkeypatch):
    import shutil

    true = shutil.which("true")
    if true is None:
        pytest.skip("no `true` program")
    e = mm.codegen.export(mm.PI(1.0, 1.0, 0.01), tmp_path)
    monkeypatch.setenv("CC", true)
    with pytest.raises(mm.exceptions.CompileError, match=rf"{true}.*(no|nothing)"):
        e.compile()
