"""The thesis scorecard's machinery (issue 24 items 1, 4, 5; SPEC section 13).

What is tested is the machinery, not today's verdicts (the rig is being recalibrated): the
verdict rule, the row metadata, the JSON layout, that every row measures a finite value on the
quick protocol, that rows share their runs, that ``params`` reaches every measurement, the twin
catalogue entries and their regeneration, and the findings page as the render of its scorecard.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.thesis import card as cardmod
from mpc_muscle.thesis.scorecard import Scorecard

ROOT = Path(__file__).resolve().parents[1]
#: SPEC section 13: the keys every row has
KEYS = {"id", "source", "quantity", "unit", "thesis", "project", "ratio", "verdict", "protocol",
        "study"}
CHEAP = ["eq3.3-contraction", "fig4.4-step-settling", "eq4.17-g1-dc-gain", "table5.2-pi",
         "table5.2-pi-load", "table5.2-pi-degradation", "fig3.4-force-delay"]


@pytest.mark.parametrize(("kind", "thesis", "project", "holds", "ratio", "word"), [
    ("number", 2.0, 2.0, True, 1.0, "reproduced"),
    ("number", 2.0, 2.9, True, 1.45, "reproduced"),
    ("number", 2.0, 1.4, True, 0.7, "reproduced"),
    ("number", 2.0, 3.1, True, 1.55, "direction"),
    ("number", 2.0, 1.2, True, 0.6, "direction"),
    ("number", 2.0, 2.0, False, 1.0, "not reproduced"),     # the claim fails
    ("number", 2.0, math.nan, True, math.nan, "not reproduced"),
    ("finding", "> 1", 3.0, True, None, "reproduced"),
    ("finding", "> 1", 0.5, False, None, "not reproduced"),
    ("finding", "> 1", math.nan, True, None, "not reproduced"),
    ("conflicting", 4.0, 2.0, True, 0.5, "conflicting"),
])
def test_verdict_rule(kind, thesis, project, holds, ratio, word):
    r, w = mm.thesis.verdict(kind, thesis, project, holds)
    assert w == word
    if ratio is None:
        assert r is None
    elif math.isnan(ratio):
        assert math.isnan(r)
    else:
        assert r == pytest.approx(ratio)


def test_band_edges_are_reproduced_and_the_default_claim_is_same_sign():
    assert mm.thesis.verdict("number", 1.0, 1.5, True)[1] == "reproduced"
    assert mm.thesis.verdict("number", 1.0, 1 / 1.5, True)[1] == "reproduced"
    same = cardmod.same_sign(2.0)
    assert same.holds(0.1)
    assert not same.holds(-0.1)
    assert not same.holds(math.nan)
    with pytest.raises(ValueError, match="kind must be one of"):
        mm.thesis.verdict("numbr", 1.0, 1.0, True)


def test_rows_have_complete_metadata():
    rows = mm.thesis.rows()
    assert len(rows) >= 30
    ids = [r.id for r in rows]
    assert len(set(ids)) == len(ids)
    for r in rows:
        assert r.source, r.id
        assert r.quantity, r.id
        assert r.unit, r.id
        assert r.protocol, r.id
        assert (ROOT / r.study).is_file(), f"{r.id}: {r.study} is not a study script"
        assert r.kind in cardmod.KINDS
        if r.kind == "finding":
            assert isinstance(r.thesis, str), r.id
            assert r.claim is not None, r.id
        else:
            assert isinstance(r.thesis, float), r.id
            assert math.isfinite(r.thesis), r.id
        if r.kind == "conflicting":
            assert len(r.citations) >= 2, r.id
            assert all(math.isfinite(v) for _, v in r.citations), r.id


def test_bad_row_definitions_are_refused():
    ok = dict(id="x", source="Table 1", quantity="q", unit="-", measure=lambda ctx: 1.0,
              protocol="p", study="studies/x.py")
    with pytest.raises(ValueError, match="needs a claim"):
        mm.thesis.Row(thesis="> 1", kind="finding", **ok)
    with pytest.raises(ValueError, match="numeric thesis value"):
        mm.thesis.Row(thesis="1.5", **ok)
    with pytest.raises(ValueError, match="cites both passages"):
        mm.thesis.Row(thesis=1.0, kind="conflicting", **ok)
    with pytest.raises(ValueError, match=r"unknown scorecard row 'table5\.2-p'; did you mean"):
        mm.thesis.row("table5.2-p")


@pytest.fixture(scope="module")
def quick_card():
    """The whole quick scorecard on the shipped rig (the quick protocol's one run here)."""
    return mm.thesis.scorecard(quick=True)


def test_every_row_measures_a_finite_value_with_the_spec_keys(quick_card):
    assert [r["id"] for r in quick_card.rows] == [r.id for r in mm.thesis.rows()]
    for r in quick_card.rows:
        assert KEYS <= set(r), r["id"]
        assert r["verdict"] in mm.thesis.VERDICTS
        assert r["project"] is not None, r["id"]
        assert math.isfinite(r["project"]), r["id"]
        if r["verdict"] not in ("reproduced", "conflicting"):
            assert r["cause"], r["id"]
        else:
            assert "cause" not in r, r["id"]
        if r["kind"] == "conflicting":
            assert len(r["citations"]) == 2
            assert r["side"] in [c["passage"]
                                                            for c in r["citations"]]
    counts = quick_card.counts()
    assert set(counts) == set(mm.thesis.VERDICTS)
    assert sum(counts.values()) == len(quick_card.rows)


def test_json_layout_round_trips(quick_card):
    data = json.loads(quick_card.to_json())
    assert isinstance(data["rows"], list)
    assert data["counts"] == quick_card.counts()
    assert data["quick"] is True
    assert data["rig"] == mm.thesis.params_digest(None)
    back = Scorecard.from_json(quick_card.to_json())
    assert back.rows == data["rows"]
    assert back.markdown() == quick_card.markdown()


def test_rows_share_their_runs_within_a_context():
    ctx = mm.thesis.Context(quick=True)
    ctx.value("table5.2-pi")
    ctx.value("table5.2-pi-load")
    runs = set(ctx.cache)
    ctx.value("table5.2-pi-degradation")            # reads the two runs above
    assert set(ctx.cache) == runs


def test_measure_and_evaluate_take_the_rig_parameters():
    P = mm.RigParameters.load()
    faster = dataclasses.replace(P, supply_area=2.0 * P.supply_area)
    base = mm.thesis.evaluate(["fig4.4-step-settling", "eq3.3-contraction"], params=P)
    fast = mm.thesis.evaluate(["fig4.4-step-settling", "eq3.3-contraction"], params=faster)
    assert fast["fig4.4-step-settling"] < base["fig4.4-step-settling"]
    assert fast["eq3.3-contraction"] == pytest.approx(base["eq3.3-contraction"], abs=1e-3)
    assert mm.thesis.measure("fig4.4-step-settling", params=faster) == \
        fast["fig4.4-step-settling"]
    with pytest.raises(ValueError, match="params must be RigParameters"):
        mm.thesis.measure("eq3.3-contraction", params={"supply_area": 1.0})


def test_a_twin_model_is_identified_on_the_candidate_rig():
    P = mm.RigParameters.load()
    ctx = mm.thesis.Context(dataclasses.replace(P, onoff_area=2.0 * P.onoff_area))
    g4_default = mm.catalog.load("twin-g4")
    g4 = mm.thesis.twin_models.twin(ctx, "twin-g4")
    assert not np.allclose(g4.theta, g4_default.theta)


def test_twin_entries_load_and_record_the_rig():
    names = mm.thesis.twin_models.NAMES
    assert set(names) == {"twin-g2", "twin-g3", "twin-g3-bw", "twin-g4", "twin-g4-bw"}
    for name in names:
        m = mm.catalog.load(name)
        e = mm.catalog.entry(name)
        Ts, _valves, orders, hybrid, _ = mm.thesis.twin_models.SPECS[name]
        assert e.path.name == "twin.toml"
        assert m.Ts == Ts
        assert isinstance(m, mm.HysteresisARX) == hybrid
        arx = m.arx if hybrid else m
        assert (arx.na, arx.nb, arx.nk) == orders
        assert arx.is_stable
        assert e.data["provenance"]["rig_digest"] == mm.thesis.params_digest(None)


def test_the_shipped_rig_reads_the_catalogue_entries():
    ctx = mm.thesis.Context()
    m = mm.thesis.twin_models.twin(ctx, "twin-g2")
    assert getattr(m, "catalog_entry", None) is not None
    assert not [k for k in ctx.cache if k[0] == "prbs"]   # nothing was identified


@pytest.mark.slow
def test_regeneration_reproduces_the_shipped_twin_file():
    shipped = (ROOT / "models" / "twin.toml").read_text(encoding="utf-8")
    assert mm.thesis.twin_models.twin_toml() == shipped


def test_the_committed_findings_were_made_from_this_tree():
    # every source file of the package, the catalogue and the rig parameters are in the key:
    # a change to any of them without `mpc-muscle thesis --findings docs` fails here (the docs
    # build would rerun the scorecard; the committed page would be stale)
    stored = json.loads((ROOT / "docs" / "findings.json").read_text(encoding="utf-8"))
    meta = stored.get("meta", stored)
    assert meta.get("source_key") == mm.thesis.findings.cache_key(versions=False), (
        "docs/findings.md is stale: run `mpc-muscle thesis --findings docs`")


def test_the_findings_page_is_the_render_of_its_scorecard():
    docs = ROOT / "docs"
    card = Scorecard.from_json((docs / "findings.json").read_text(encoding="utf-8"))
    assert (docs / "findings.md").read_text(encoding="utf-8") == card.markdown()
    assert card.quick is False
    assert len(card.rows) == len(mm.thesis.rows())


@pytest.mark.slow
def test_the_findings_page_equals_a_fresh_full_scorecard():
    fresh = mm.thesis.scorecard(quick=False, jobs=2)
    page = (ROOT / "docs" / "findings.md").read_text(encoding="utf-8")
    # the page names the package version it was made with (provenance); with the version taken
    # from git it differs in every other checkout, so it is compared apart from the results
    stored = Scorecard.from_json((ROOT / "docs" / "findings.json").read_text(encoding="utf-8"))
    made_with = f"mpc_muscle {stored.version}, "
    assert made_with in page
    assert page.replace(made_with, f"mpc_muscle {fresh.version}, ") == fresh.markdown()


@pytest.mark.slow
def test_worker_processes_give_the_serial_values():
    ids = CHEAP
    a = mm.thesis.scorecard(quick=True, rows=ids)
    b = mm.thesis.scorecard(quick=True, rows=ids, jobs=2)
    assert [r["project"] for r in a.rows] == [r["project"] for r in b.rows]


def test_cli_thesis_json_and_text(capsys):
    from mpc_muscle.cli import main

    assert main(["thesis", "--quick", "--json", "--rows", ",".join(CHEAP[:3])]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [r["id"] for r in data["rows"]] == CHEAP[:3]
    assert "wall_time" in data
    assert main(["thesis", "--quick", "--rows", CHEAP[0]]) == 0
    out = capsys.readouterr().out
    assert CHEAP[0] in out
    assert "wall time" in out
    assert main(["thesis", "--rows", "no-such-row"]) == 2


def test_single_meter_method_ii_sees_only_the_inflow_and_lags():
    """The thesis's method II: one lagged inlet meter, no compensation (Figs. 6.5-6.9)."""
    rig = mm.VirtualRig(Ts=0.01, flowmeters="fd-m10ay", seed=1)
    est = mm.thesis.single_meter_method_ii()
    pair = mm.FlowDisplacementEstimator(meter="lag")
    meas = [rig.reset()]
    for u in [10.0] * 150 + [-10.0] * 150:
        meas.append(rig.step(u))
    one = mm.estimation.estimate_series(est, meas)
    two = mm.estimation.estimate_series(pair, meas)
    k_peak = 150
    assert np.all(np.diff(one) >= -1e-12)           # an outflow is never seen
    assert one[-1] > two[-1] + 10.0                 # the pair follows the extension
    # uncompensated: at the end of the contraction the single meter lags the pair
    assert one[k_peak] < two[k_peak] - 1.0


def test_probes_measure_one_change_at_a_time():
    """A row not reproduced carries its probes' values and verdicts as the cause (item 5)."""
    from mpc_muscle.thesis.scorecard import probe_cause

    P = mm.RigParameters.load()
    r = mm.thesis.Row(
        "x-settling", "Fig. 4.4", "settling", "s", 1.0,
        lambda ctx: mm.thesis.valve_step(ctx, 10.0, duration=1.0)["l"][-1],
        protocol="p", study="studies/x.py",
        probes=(mm.thesis.Probe("supply x2", rig=lambda Q: dataclasses.replace(
                    Q, supply_area=2.0 * Q.supply_area)),
                mm.thesis.Probe("constant", measure=lambda ctx: 1.2)))
    full = mm.thesis.Context(quick=False)
    m = mm.thesis.Measured(float(r.measure(full)))
    cause = probe_cause(r, m, full)
    fast = mm.thesis.Context(dataclasses.replace(P, supply_area=2.0 * P.supply_area),
                             quick=False)
    assert cause.startswith("one change at a time, measured: supply x2: ")
    assert f"{float(r.measure(fast)):.4g} s" in cause
    assert "constant: 1.2 s (reproduced, ratio 1.2)" in cause
    assert "full scorecard" in probe_cause(r, m, mm.thesis.Context(quick=True))
    with pytest.raises(ValueError, match="exactly one of rig= and measure="):
        mm.thesis.Probe("both", rig=lambda Q: Q, measure=lambda ctx: 1.0)


def test_a_fit_that_did_not_converge_is_no_measurement():
    """A Bouc-Wen fit stopped at IPOPT's iteration limit gives no hysteretic weight.

    On the rig with doubled friction at 3.5 kg the fit drifts along a valley (1 - alpha -> 0,
    A -> 3e5) and stops at 500 iterations; the digits of where it stops depend on the machine
    (the findings page printed 1.412e-08 on one, 1.410e-08 on another and 1.13e-08 on a third).
    Such a stop is not a measurement: the row and its probes must say so, with no number.
    """
    from mpc_muscle.ident import BoucWenFit
    from mpc_muscle.thesis.rows_ch3_4 import _weight
    from mpc_muscle.thesis.scorecard import probe_cause

    real = mm.thesis.Context(quick=True)
    good = _weight(real, 0.0)
    assert math.isfinite(good.value)
    assert 0.0 < good.value < 1.0

    ctx = mm.thesis.Context(quick=True)
    fit = real.memo(("bw-fit", 0.0), lambda: None)
    stopped = dataclasses.replace(fit, success=False, status="Maximum_Iterations_Exceeded",
                                  iterations=500)
    ctx.cache[("bw-fit", 3.5)] = stopped
    m = _weight(ctx, 3.5)
    assert math.isnan(m.value)
    assert "did not converge" in m.cause
    assert "Maximum_Iterations_Exceeded" in m.cause
    assert isinstance(fit, BoucWenFit)

    r = mm.thesis.Row("x-weight", "Table 4.3", "weight", "-", 0.02, lambda c: _weight(c, 0.0),
                      protocol="p", study="studies/x.py",
                      probes=(mm.thesis.Probe("stopped fit", measure=lambda c: _weight(ctx, 3.5)),))
    full = mm.thesis.Context(quick=False)
    cause = probe_cause(r, mm.thesis.Measured(0.5), full)
    assert "stopped fit: the Bouc-Wen fit did not converge" in cause
    assert "nan" not in cause
    assert "e-0" not in cause
