"""``repr`` of an open-loop run says it has no reference instead of ``mean |e| nan mm``.

Provenance: ``repr(mm.record(rig, u))`` read ``Run(run [?], ..., mean |e| nan mm (skip 0 s),
status open-loop 50)``: a recorded log has no reference, so its error is NaN throughout.
"""

from __future__ import annotations

import dataclasses

import numpy as np

import mpc_muscle as mm


def test_an_open_loop_run_says_open_loop_no_reference(tmp_path):
    run = mm.record(mm.VirtualRig(seed=1), mm.ident.prbs(50, 5, seed=2), seed=1)
    text = repr(run)
    assert "nan" not in text.lower(), text
    assert "open loop, no reference" in text, text
    assert "[open loop]" in text, text                  # not "[?]": there is no controller
    assert "50 samples" in text, text
    assert "status open-loop 50" in text, text
    csv_p, _ = run.save(tmp_path / "log")                # the same once saved and loaded
    assert "open loop, no reference" in repr(mm.Run.load(csv_p.with_suffix(".json")))


def test_a_closed_loop_run_keeps_its_mean_error_and_a_gap_is_counted():
    run = mm.experiments.run_configuration("PI-Ts0.1", 0.0, 1.0, seed=1)
    want = float(np.mean(np.abs(run.reference - run.true)))
    assert f"mean |e| {want:.2f} mm (skip 0 s)" in repr(run)
    ref = run.reference.copy()
    ref[:4] = np.nan                                     # samples without a reference
    gap = dataclasses.replace(run, reference=ref)
    part = float(np.mean(np.abs(ref[4:] - run.true[4:])))
    assert f"mean |e| {part:.2f} mm over 6 of 10 samples (skip 0 s)" in repr(gap), repr(gap)
