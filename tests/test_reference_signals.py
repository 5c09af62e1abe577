"""The one reference factory (CLI, configuration files, sweeps) and the thesis reference."""

from __future__ import annotations

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle import references as refs
from mpc_muscle.sweep import build


@pytest.mark.parametrize(("kind", "params"), [
    ("sine", dict(offset=95.0, amplitude=25.0, frequency=0.2)),
    ("rectangle", dict(low=70.0, high=120.0, period=5.0)),
    ("step", dict(final=80.0, t_step=1.0, initial=20.0)),
    ("staircase", dict(levels=[10.0, 40.0, 70.0], hold=2.0)),
    ("constant", dict(value=42.0)),
])
def test_make_reference_builds_each_kind(kind, params):
    r = refs.make_reference(kind, **params)
    assert isinstance(r, refs.REFERENCE_KINDS[kind])
    assert np.all(np.isfinite(r(np.linspace(0.0, 10.0, 11))))


@pytest.mark.parametrize(("kind", "params", "match"), [
    ("triangle", {}, "reference kind must be one of"),
    ("sine", dict(amplitude=25.0, wobble=1.0), "sine"),
    ("csv", {}, "needs a 'path'"),
    ("constant", dict(value=float("nan")), "value"),
])
def test_make_reference_rejects_bad_input(kind, params, match):
    with pytest.raises(ValueError, match=match):
        refs.make_reference(kind, **params)


def test_cli_sweep_and_experiments_share_the_thesis_reference():
    # a sweep's default sine, the CLI's shaped sine and the experiments' thesis sine are one
    for load in (0.0, 3.5):
        _, _, r_sweep, _, _ = build({"plant": {"kind": "rig", "load_kg": load}})
        r_cli = refs.shaped_reference("sine", refs.thesis_offset(load), refs.THESIS_AMPLITUDE,
                                      refs.THESIS_FREQUENCY)
        assert r_sweep == r_cli == mm.experiments.thesis_sine(load)
    assert refs.thesis_offset(0.0) == 95.0
    assert refs.thesis_offset(7.0) == 75.0
    with pytest.raises(ValueError, match="reference must be one of"):
        refs.shaped_reference("prbs", 95.0, 25.0, 0.2)
