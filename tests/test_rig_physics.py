"""The compiled rig physics against the interpreted reference (mpc_muscle.rig.physics)."""

from __future__ import annotations

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.rig import physics

#: compiled vs interpreted, true displacement [mm] (the issue's bound; measured: 0, bit-identical)
TOL_COMPILED_MM = 1e-9

needs_numba = pytest.mark.skipif(physics.compiled_advance() is None, reason="numba missing")


def _run(physics_kind, load, valves, Ts, n, seed=0):
    rig = mm.VirtualRig(load_kg=load, Ts=Ts, valves=valves, seed=seed, physics=physics_kind)
    rng = np.random.default_rng(seed)
    if valves == "onoff":
        cmds = rng.choice([-10.0, 0.0, 10.0], size=n)
    else:
        cmds = np.repeat(rng.uniform(-10.0, 10.0, n // 5 + 1), 5)[:n]  # held 5 samples
    out = np.empty((n, 5))
    for k, u in enumerate(cmds):
        m = rig.step(float(u))
        s = rig.state
        out[k] = (s.displacement, s.pressure, s.load_displacement, m.displacement, m.flow_in)
    return out


@needs_numba
@pytest.mark.parametrize("valves", ["proportional", "onoff"])
@pytest.mark.parametrize("load", [0.0, 3.5, 7.0])
def test_compiled_equals_interpreted_over_random_steps(load, valves):
    n, Ts = 10_000, 0.01
    a = _run("compiled", load, valves, Ts, n)
    b = _run("python", load, valves, Ts, n)
    assert np.max(np.abs(a[:, 0] - b[:, 0])) <= TOL_COMPILED_MM
    assert np.max(np.abs(a[:, 2] - b[:, 2])) <= TOL_COMPILED_MM
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    assert np.ptp(a[:, 0]) > 10.0                     # the commands moved the muscle


@needs_numba
def test_compiled_equals_interpreted_in_pressure_and_isometric_modes():
    for kw in (dict(mode="pressure"), dict(isometric_length=480.0, load_kg=3.5)):
        rigs = [mm.VirtualRig(Ts=0.1, physics=k, **kw) for k in ("compiled", "python")]
        for k in range(300):
            cmd = 0.13 + 0.12 * np.sin(0.05 * k) if "mode" in kw else 8.0 * np.sin(0.1 * k)
            ms = [r.step(float(cmd)) for r in rigs]
            assert ms[0] == ms[1]
        assert rigs[0].state == rigs[1].state


def test_physics_choice_is_validated_and_reported():
    with pytest.raises(ValueError, match="physics must be one of"):
        mm.VirtualRig(physics="fortran")
    assert mm.VirtualRig(physics="python").physics == "python"
    expected = "python" if physics.compiled_advance() is None else "compiled"
    assert mm.VirtualRig().physics == expected


def test_without_numba_the_interpreted_kernel_runs_after_one_warning():
    import subprocess
    import sys
    from pathlib import Path
    code = ("import sys, warnings\n"
            "sys.modules['numba'] = None  # import numba fails\n"
            "import mpc_muscle as mm\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always')\n"
            "    rigs = [mm.VirtualRig(), mm.VirtualRig(Ts=0.01)]\n"
            "    rigs[0].step(5.0)\n"
            "print(rigs[0].physics, rigs[1].physics, sum('numba' in str(x.message) for x in w))\n")
    repo = Path(__file__).resolve().parents[1]
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=repo,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["python", "python", "1"]
    res = subprocess.run([sys.executable, "-c", "import sys; sys.modules['numba'] = None\n"
                          "import mpc_muscle as mm; mm.VirtualRig(physics='compiled')"],
                         capture_output=True, text=True, cwd=repo, timeout=120)
    assert res.returncode != 0
    assert "physics='compiled' needs numba" in res.stderr


@needs_numba
def test_no_control_period_compiles_a_kernel():
    """The compiled kernels are compiled / loaded at construction with the argument types of
    the real calls: a step never compiles another version (it would take 20 ms - 2 s)."""
    from mpc_muscle.controllers.onoff.bnb_kernel import compiled_bnb
    from mpc_muscle.estimation import rls_standard
    from mpc_muscle.qp.box_qp_kernel import compiled_box_qp
    from mpc_muscle.qp.step_response_kernel import compiled_box_data, compiled_condense
    rig = mm.VirtualRig(Ts=0.01, load_kg=3.5)
    ampc = mm.AdaptiveMPC(mm.catalog.load("thesis-g3"), Hp=5, Hu=5, solver="active-set")
    onoff = mm.PredictiveOnOff(mm.catalog.load("thesis-g4"), 12, switch_penalty=1.0)
    kernels = (physics.compiled_advance(), compiled_condense(), compiled_bnb(),
               compiled_box_data(), *compiled_box_qp(), *rls_standard.compiled())
    before = [len(k.signatures) for k in kernels]
    m = rig.reset()
    for k in range(20):
        m = rig.step(ampc.step(m.displacement, np.full(5, 95.0 + 20 * (k % 2))))
        onoff.step(m.displacement, np.full(12, 60.0 + k))
    assert ampc._rb is not None
    assert [len(k.signatures) for k in kernels] == before == [1] * 8
