"""The exported C on Cortex-M cores under QEMU (issue 29; SPEC section 13).

``Export.cross_compile(target, float)`` builds the controller with ``arm-none-eabi-gcc`` (warnings
are errors) for an emulated Cortex-M7 / M4F / M33; ``Target.run_qemu`` replays a recorded closed
loop of the Python controller on the virtual rig through the target binary. In double precision
the target's commands equal the Python controller's within 1e-9 V (On/Off modes identical); in
single precision within the bound of :func:`single_bound`; sizes and instructions per step come
from the build and the harness; the bad-input contract holds on the target too.

The tests that need the toolchain skip, with "arm-none-eabi-gcc / qemu-system-arm not on PATH",
on a machine without it; ``MPC_MUSCLE_REQUIRE=arm`` (tests/conftest.py) makes that a failure.
"""

from __future__ import annotations

import math
import re
import shutil
import sys

import numpy as np
import pytest
from codegen_support import ABSURD, BAD_REFERENCES, RawC, exportable_kinds, reference_signal

import mpc_muscle as mm
from mpc_muscle.codegen import cross
from mpc_muscle.valve_mode import ValveMode

KINDS = exportable_kinds()
HAVE_ARM = all(shutil.which(t) for t in ("arm-none-eabi-gcc", "arm-none-eabi-size",
                                          "qemu-system-arm"))
needs_arm = pytest.mark.skipif(not HAVE_ARM, reason="arm-none-eabi-gcc / qemu-system-arm not on "
                               "PATH (Debian: apt-get install gcc-arm-none-eabi "
                               "libnewlib-arm-none-eabi qemu-system-arm)")
#: double precision on the target vs the Python controller [V] (the issue's figure)
TOL_DOUBLE = 1e-9
N = 10_000
#: (kind, target) of the default suite; every other pair runs with -m slow
DEFAULT = {("MPC-box", "cortex-m7"), ("G4-auto", "cortex-m7")}
#: the fixed-gain laws whose single-precision commands single_bound covers; the adaptive laws
#: (MRAC, AMPC) integrate their own rounding into their estimates: measured, not bounded
FIXED_GAIN = ("PI", "PI-backcalc", "MPC-box", "MPC-rate", "MPC-soft", "MPC-unconstrained",
              "MPC-1pt")
#: float's unit roundoff
U32 = 2.0 ** -24


def recorded_loop(ctrl, preview, n=N, seed=0, load_kg=0.0):
    """Run ``ctrl`` on the virtual rig; ``(measurements, previews, commands, statuses)``.

    Commands are the values (On/Off: the mode's value string); the previews are the rows
    the controller was given.
    """
    rig = mm.VirtualRig(load_kg=load_kg, Ts=ctrl.Ts, seed=seed)
    m = rig.reset()
    ref = reference_signal(n + preview + 1, ctrl.Ts, seed)
    ys, rs, us, ss = np.empty(n), np.empty((n, preview)), [], []
    for k in range(n):
        ys[k] = m.displacement
        rs[k] = ref[k + 1: k + 1 + preview]
        a = ctrl.step(ys[k], rs[k])
        us.append(a.value if isinstance(a, ValveMode) else a)
        ss.append(ctrl.info.status)
        m = rig.step(a)
    return ys, rs, us, ss


def _modes(result):
    return [c.value if isinstance(c, ValveMode) else c for c in result.commands]


def single_bound(export, ys, rs):
    """First-order bound [V] of |single - double| for one step of a fixed-gain law.

    A step adds products of the law's constants (its tables and macros, the hex literals of
    ``NAME.c`` below 1e5 in magnitude: the guards' 1e6 / 1e300 are not gains) with the data
    (measurements, references, past commands, all within D = max(|y|, |r|, 10 V)); each
    product and sum rounds with a relative error <= 2^-24 and the longest dot product has
    Hu (Hp + na + nb) <= 45 terms, so with n = 64 (Higham, Thm 3.1) |error| <= gamma_n *
    sum |g_i x_i| <= n 2^-24 (G + 1) D, G the sum of the constants' magnitudes: rigorous for
    the laws' dot products, taken over for the active-set solves while the active set is the
    same (a Cholesky solve of a small well-conditioned matrix has a backward error of the same
    order). The replay feeds the recorded measurements, so the error carries over only through
    the controller's own state (the past command, the integral), which these laws clip or
    forget.
    """
    text = export.sources[0].read_text()
    consts = [abs(float.fromhex(h)) for h in re.findall(r"0x[0-9a-f.]+p[+-]\d+", text)]
    G = sum(v for v in consts if v < 1e5)
    D = max(float(np.max(np.abs(ys))), float(np.max(np.abs(rs))), 10.0)
    return 64 * U32 * (G + 1.0) * D


def _near_relay_tie(ctrl, y, r):
    """True when a relay threshold is within float's rounding of the error r - y [mm]."""
    e = r - y
    scale = 4 * U32 * (abs(r) + abs(y) + ctrl.below + ctrl.above)
    return min(abs(e - ctrl.below), abs(e + ctrl.above), abs(e)) <= scale


# -- names (no toolchain needed) -----------------------------------------------------------------

def test_bad_target_and_float_names_name_the_choices(tmp_path):
    exp = mm.codegen.export(mm.PI(0.65, 12.12, 0.1), tmp_path)
    with pytest.raises(ValueError, match=r"target must be one of 'cortex-m7', 'cortex-m4f', "
                                         r"'cortex-m33', got 'cortex-m0'"):
        exp.cross_compile("cortex-m0")
    with pytest.raises(ValueError, match=r"float must be one of 'double', 'single', got 'half'"):
        exp.cross_compile("cortex-m4f", float="half")
    with pytest.raises(ValueError, match=r"single-precision FPU \(cortex-m4f, cortex-m33\); "
                                         r"cortex-m7 \(fpv5-d16\) computes in double"):
        exp.cross_compile("cortex-m7", float="single")
    with pytest.raises(ValueError, match=r"target must be one of"):
        exp.cross_compile(7)  # type: ignore[arg-type]


def test_single_precision_rewrites_types_calls_and_literals():
    src = ("static const double T[2] = {0x1.8p+1 /* 3 */, (-0x1.0p-2)};\n"
           "double f(double x) { return fabs(x) * 0.5 + sqrt(x) + HUGE_VAL; }\n"
           "int g(double q) { return q <= 1e300 && q * 1e-160 > 1e-24; }\n")
    out = cross.single_precision(src)
    assert "double" not in out
    assert "0x1.8p+1f" in out
    assert "(-0x1.0p-2f)" in out
    assert "fabsf(x) * 0.5f + sqrtf(x) + HUGE_VALF" in out
    # beyond float's normal range: stays a double, the comparison keeps its meaning
    assert "q <= 1e300 && q * 1e-160 > 1e-24f" in out


# -- builds ----------------------------------------------------------------------------------------

@needs_arm
@pytest.mark.parametrize(("target", "precision"), [
    ("cortex-m7", "double"), ("cortex-m4f", "double"), ("cortex-m4f", "single"),
    ("cortex-m33", "double"), ("cortex-m33", "single")])
def test_builds_for_every_core_warning_free_with_sizes(tmp_path, target, precision):
    exp = mm.codegen.export(KINDS["MPC-box"](), tmp_path, name="mpc")
    t = exp.cross_compile(target, float=precision)
    for flag in ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffp-contract=off",
                 *cross.TARGETS[target].flags):
        assert flag in t.command
    assert t.elf.is_file()
    assert t.baseline_elf.is_file()
    size = t.size
    assert set(size) == {"flash", "ram"}
    # the controller's own code and tables are in flash; its state and stack in RAM
    assert size["flash"] >= exp.table_bytes + 1000
    assert t.state_bytes is not None
    assert t.stack_bytes is not None
    assert size["ram"] >= t.state_bytes + t.stack_bytes > t.state_bytes > 0
    assert f"{target} ({cross.TARGETS[target].machine}, {precision}): flash {size['flash']} " \
           f"bytes, RAM {size['ram']} bytes" in exp.summary()
    assert t.elf.with_name("mpc.o").is_file()


# -- replay of a recorded loop ---------------------------------------------------------------------

def _pairs():
    for kind in KINDS:
        for target in cross.TARGETS:
            marks = () if (kind, target) in DEFAULT else (pytest.mark.slow,)
            yield pytest.param(kind, target, marks=marks, id=f"{kind}-{target}")


@needs_arm
@pytest.mark.parametrize(("kind", "target"), list(_pairs()))
def test_double_on_the_target_equals_python_over_a_recorded_loop(tmp_path, kind, target):
    exp = mm.codegen.export(KINDS[kind](), tmp_path, name="ctl")
    ys, rs, us, ss = recorded_loop(KINDS[kind](), exp.preview)
    res = exp.cross_compile(target).run_qemu(ys, rs)
    assert res.statuses.tolist() == ss
    if exp.output == "mode":
        assert _modes(res) == us
        assert all(isinstance(c, ValveMode) for c in res.commands)
    else:
        err = float(np.max(np.abs(res.commands - np.array(us))))
        print(f"{kind} {target}: max |C - Python| = {err:.3g} V", file=sys.stderr)
        assert err <= TOL_DOUBLE, (kind, target, err)
    assert np.all(np.isfinite(res.instructions))
    assert np.all(res.instructions > 0)
    if target == "cortex-m7":    # every controller's largest step fits 1 ms at 480 MHz
        assert res.cycles_fraction(0.001, 480e6) < 1.0


def _single_cases():
    for kind in KINDS:
        marks = () if kind in ("MPC-box", "relay") else (pytest.mark.slow,)
        yield pytest.param(kind, marks=marks, id=kind)


@needs_arm
@pytest.mark.parametrize("kind", list(_single_cases()))
def test_single_on_the_target_within_the_bound(tmp_path, kind):
    exp = mm.codegen.export(KINDS[kind](), tmp_path, name="ctl")
    ctrl = KINDS[kind]()
    ys, rs, us, ss = recorded_loop(ctrl, exp.preview)
    res = exp.cross_compile("cortex-m4f", float="single").run_qemu(ys, rs)
    assert res.statuses.tolist() == ss
    if exp.output == "mode":
        got = _modes(res)
        bad = [k for k in range(N) if got[k] != us[k]]
        print(f"{kind} single: {len(bad)} of {N} modes differ at {bad[:10]}", file=sys.stderr)
        if isinstance(ctrl, mm.RelayOnOff):
            # a run of differing modes starts at a near-tie of a threshold (and the two-state
            # relay's hysteresis carries the flipped mode on inside the band)
            for k in bad:
                if k - 1 not in bad:
                    assert _near_relay_tie(ctrl, ys[k], rs[k, 0]), (k, ys[k], rs[k, 0])
            assert len(bad) <= 20
        else:
            assert not bad, bad    # no near-tie of the costs occurred on this loop
        return
    err = float(np.max(np.abs(res.commands - np.array(us))))
    print(f"{kind} single: max |C - Python| = {err:.3g} V", file=sys.stderr)
    if kind in FIXED_GAIN:
        bound = single_bound(exp, ys, rs)
        print(f"{kind} single: bound {bound:.3g} V", file=sys.stderr)
        assert err <= bound, (kind, err, bound)
    else:                       # adaptive: measured and reported (docs/embedded.md)
        assert err < 2.0


@needs_arm
def test_single_and_double_cores_agree_bit_for_bit(tmp_path):
    # the same IEEE arithmetic on the M4F and the M33 (and on the M7 in double): one answer
    exp = mm.codegen.export(KINDS["MPC-box"](), tmp_path, name="ctl")
    ys, rs, _, _ = recorded_loop(KINDS["MPC-box"](), exp.preview, n=500)
    a = exp.cross_compile("cortex-m4f", "single").run_qemu(ys, rs).values
    b = exp.cross_compile("cortex-m33", "single").run_qemu(ys, rs).values
    assert np.array_equal(a, b)
    host = exp.compile().step_many(ys, rs)[0]
    for t in ("cortex-m7", "cortex-m4f", "cortex-m33"):
        assert np.array_equal(exp.cross_compile(t).run_qemu(ys, rs).values, host), t


# -- work per step ---------------------------------------------------------------------------------

@needs_arm
def test_instructions_per_step_are_counted_and_budgeted(tmp_path):
    exp = mm.codegen.export(KINDS["MPC-box"](), tmp_path, name="ctl")
    ys, rs, _, ss = recorded_loop(KINDS["MPC-box"](), exp.preview, n=2000)
    m7 = exp.cross_compile("cortex-m7").run_qemu(ys, rs)
    again = exp.cross_compile("cortex-m7").run_qemu(ys, rs)
    assert np.array_equal(m7.instructions, again.instructions)   # QEMU's -icount: deterministic
    st = np.array(ss)
    # a bad measurement holds the last command: far fewer instructions than a QP solve
    assert np.median(m7.instructions[st == "solved"]) > 5 * np.max(
        m7.instructions[st == "bad_measurement"], initial=0.0)
    m4 = exp.cross_compile("cortex-m4f").run_qemu(ys, rs)
    m4s = exp.cross_compile("cortex-m4f", "single").run_qemu(ys, rs)
    # double without a double FPU is software: many times the instructions of single
    assert np.mean(m4.instructions) > 5 * np.mean(m4s.instructions)
    f = m7.cycles_fraction(0.001, cross.TARGETS["cortex-m7"].clock_hz)
    assert f == pytest.approx(np.max(m7.instructions) / 480e3)
    assert 0 < f < 1
    with pytest.raises(ValueError, match=r"period_s \[s\] and clock_hz \[Hz\] must be > 0"):
        m7.cycles_fraction(0.0, 480e6)


@needs_arm
def test_the_instruction_count_matches_the_calibration_loop(tmp_path):
    # the harness times a two-instruction loop of known length: ticks per instruction is
    # 2**6 ns x the SysTick clock (25 MHz on mps2-an500 / an386, 20 MHz on an505)
    exp = mm.codegen.export(mm.PI(0.65, 12.12, 0.1), tmp_path, name="pi")
    for target, mhz in (("cortex-m7", 25), ("cortex-m4f", 25), ("cortex-m33", 20)):
        t = exp.cross_compile(target)
        res = t.run_qemu(np.full(20, 50.0), np.full((20, 1), 60.0))
        assert res.ticks_per_instruction == pytest.approx(64e-9 * mhz * 1e6, rel=1e-4)
        # PI: tens of instructions on a double FPU
        assert 20 <= np.min(res.instructions) <= np.max(res.instructions) <= (
            200 if target == "cortex-m7" else 3000)


# -- the bad-input contract on the target ----------------------------------------------------------

@needs_arm
@pytest.mark.parametrize(("kind", "target"), [("MPC-box", "cortex-m7"), ("G4-auto", "cortex-m7"),
                                              ("PI", "cortex-m4f")])
def test_bad_measurements_and_references_give_the_safe_command_on_the_target(tmp_path, kind,
                                                                             target):
    exp = mm.codegen.export(KINDS[kind](), tmp_path, name="ctl")
    H = exp.preview
    ys, rs, _, _ = recorded_loop(KINDS[kind](), H, n=120)
    rows_y, rows_r, bad_ref = [], [], []
    for k in range(ys.size):
        y = ABSURD[k % len(ABSURD)] if k % 9 == 8 else ys[k]
        rows_y.append(y)
        rows_r.append(rs[k])
        bad_ref.append(False)
        if k % 11 == 10:                    # a refused reference in one slot, then the same row
            r = rs[k].copy()
            r[k % H] = BAD_REFERENCES[k % len(BAD_REFERENCES)]
            rows_y.append(ys[k])
            rows_r.append(r)
            bad_ref.append(True)
    res = exp.cross_compile(target).run_qemu(np.array(rows_y), np.array(rows_r))
    raw = RawC(exp.compile())                   # the host build of the same C, unchecked
    want = [raw.step(y, r) for y, r in zip(rows_y, rows_r, strict=True)]
    assert res.values.tolist() == [u for u, _ in want]
    assert res.statuses.tolist() == [s for _, s in want]
    last = 0.0
    for k, (y, refused) in enumerate(zip(rows_y, bad_ref, strict=True)):
        u, st = res.values[k], res.statuses[k]
        if refused:
            assert st == "fallback"
        elif not (abs(y) <= 1e6):
            assert st == "bad_measurement"
        else:
            assert st not in ("fallback", "bad_measurement")
        if st in ("fallback", "bad_measurement"):   # the safe command: hold, or Keep
            assert u == (0.0 if exp.output == "mode" else last)
        last = u
    # a refused reference leaves the state as it was: the rows without them give the same
    keep = [k for k, b in enumerate(bad_ref) if not b]
    clean = exp.cross_compile(target).run_qemu(np.array(rows_y)[keep], np.array(rows_r)[keep])
    assert np.array_equal(clean.values, res.values[keep])


@needs_arm
def test_run_qemu_refuses_what_it_cannot_replay(tmp_path):
    t = mm.codegen.export(mm.PI(0.65, 12.12, 0.1), tmp_path).cross_compile("cortex-m7")
    with pytest.raises(ValueError, match=r"measurements must be a non-empty 1-d array \[mm\]"):
        t.run_qemu([], [])
    with pytest.raises(ValueError, match=r"references must have one row of preview per step"):
        t.run_qemu([1.0, 2.0], np.ones((3, 1)))
    with pytest.raises(ValueError, match=r"must be real numbers \[mm\]"):
        t.run_qemu(["a", "b"], [60.0, 60.0])
    res = t.run_qemu([40.0, 41.0], [60.0, 60.0])         # one value per step
    assert res.statuses.tolist() == ["ok", "ok"]
    assert math.isfinite(res.values[1])


# -- the CLI ---------------------------------------------------------------------------------------

def _write_log(path, ctrl, n):
    """A plain CSV rig log of ``ctrl``'s recorded loop: t [s], u [V], l [mm], r [mm]."""
    H = mm.codegen.export(ctrl, path.parent / "probe").preview
    ys, rs, us, _ = recorded_loop(ctrl, H, n=n)
    ref = np.concatenate([[rs[0, 0]], rs[:-1, 0]])      # r(k): the first slot of row k - 1
    u = [float(ValveMode(v).voltage if isinstance(v, str) else v) for v in us]
    lines = ["t [s],u [V],l [mm],r [mm]"]
    lines += [f"{k * ctrl.Ts!r},{u[k]!r},{float(ys[k])!r},{float(ref[k])!r}" for k in range(n)]
    path.write_text("\n".join(lines) + "\n")
    return path


@needs_arm
def test_cli_export_target_prints_the_sizes_and_replays_a_log(tmp_path, capsys):
    from mpc_muscle.cli import main

    log = _write_log(tmp_path / "mpc.csv", mm.configs.resolve("MPC").build(), 400)
    assert main(["export", "MPC", "--out", str(tmp_path / "c"), "--target", "cortex-m7",
                 "--run-qemu", str(log)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^target: cortex-m7 \(mps2-an500, double\): flash \d+ bytes, RAM \d+ "
                     r"bytes \(stack \d+\)$", out, re.M)
    err = float(re.search(r"max \|C - Python\| = (\S+) V over 400 steps", out).group(1))
    assert err <= TOL_DOUBLE
    assert re.search(r"instructions per step: mean \d+, max \d+ \(QEMU counts instructions; "
                     r"cycles are an estimate\); largest step's share of a period on a STM32H7 "
                     r"at 480 MHz: 1 ms \S+ %, 10 ms \S+ %, 100 ms \S+ %", out)
    assert "stack high-water mark" in out
    relay = _write_log(tmp_path / "relay.csv", mm.configs.resolve("OnOff-relay").build(), 200)
    assert main(["export", "OnOff-relay", "--out", str(tmp_path / "r"), "--target",
                 "cortex-m33", "--float", "single", "--run-qemu", str(relay)]) == 0
    out = capsys.readouterr().out
    assert "qemu mps2-an505 (cortex-m33, single): 200 steps" in out
    assert re.search(r"modes differing from the Python controller: \d+ of 200", out)


def test_cli_export_target_usage_errors(tmp_path, capsys):
    from mpc_muscle.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["export", "PI", "--out", str(tmp_path), "--target", "cortex-m0"])
    assert exc.value.code == 2
    assert "invalid choice: 'cortex-m0'" in capsys.readouterr().err
    assert main(["export", "PI", "--out", str(tmp_path), "--run-qemu", "x.csv"]) == 2
    assert "--run-qemu needs --target" in capsys.readouterr().err
    out = tmp_path / "m7single"
    assert main(["export", "MPC", "--out", str(out), "--target", "cortex-m7",
                 "--float", "single"]) == 2
    err = capsys.readouterr().err
    assert "--float single) is for the cores with a single-precision FPU" in err
    assert "cortex-m4f, cortex-m33" in err
    assert not out.exists()                 # refused before anything was written


@needs_arm
def test_cli_run_qemu_refuses_a_log_of_another_period(tmp_path, capsys):
    from mpc_muscle.cli import main

    log = tmp_path / "slow.csv"          # 0.1 s samples; the thesis PI runs at Ts 0.01 s
    log.write_text("t [s],u [V],l [mm],r [mm]\n" + "".join(
        f"{0.1 * k:.1f},0.0,{40.0 + k},50.0\n" for k in range(50)))
    assert main(["export", "PI", "--out", str(tmp_path / "c"), "--target", "cortex-m7",
                 "--run-qemu", str(log)]) == 2
    err = capsys.readouterr().err
    assert "sample period is 0.1 s, the controller's Ts 0.01 s" in err
    assert not (tmp_path / "c").exists()        # refused before anything was written
    assert main(["export", "PI", "--out", str(tmp_path / "d"), "--target", "cortex-m7",
                 "--run-qemu", str(tmp_path / "none.csv")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


@needs_arm
def test_cli_run_qemu_takes_a_timeless_log_at_the_controllers_period(tmp_path, capsys):
    from mpc_muscle.cli import main

    log = tmp_path / "notime.csv"
    log.write_text("l [mm],r [mm]\n" + "".join(f"{40.0 + k},50.0\n" for k in range(50)))
    assert main(["export", "PI", "--out", str(tmp_path / "c"), "--target", "cortex-m7",
                 "--run-qemu", str(log)]) == 0
    out = capsys.readouterr().out
    assert "samples are taken at the controller's period, 0.01 s" in out
    assert "max |C - Python|" in out


@needs_arm
def test_cli_run_qemu_needs_a_reference_column(tmp_path, capsys):
    from mpc_muscle.cli import main

    log = tmp_path / "noref.csv"
    log.write_text("t [s],u [V],l [mm]\n" + "".join(f"{0.1 * k},0.0,{40.0 + k}\n"
                                                    for k in range(50)))
    assert main(["export", "PI", "--out", str(tmp_path / "c"), "--target", "cortex-m7",
                 "--run-qemu", str(log)]) == 2
    assert "the log needs the columns l [mm] (measured) and r [mm] (reference)" in \
        capsys.readouterr().err
