"""The thesis's hybrid (Eq. 4.19-4.26) runs its loop the way a passive muscle cannot (issue 24).

Provenance: issue 24 asks for a Bouc-Wen fit on the twin that keeps alpha <= 0.97; the fit kept
alpha ~ 1 on every rig tried. Held at rest after each hold of the staircase, Eq. 4.19 gives
``(1 - a1 alpha) l = b p + a1 (1 - alpha) w``, so the quasi-static loop area of ``p dl`` is
``-a1 (1 - alpha) / b`` times that of ``w dl``, which class I (Table 4.1) makes positive: with
``0 <= alpha < 1`` the hybrid's loop runs ascending above descending (it would return work on
every cycle), while a muscle with friction dissipates (descending above ascending). These
tests hold the identity against simulation (an independent reference: the algebra of the
fixed point), the sign for random class I parameters, the thesis's own Table 4.2 / 4.3 models
on the thesis's staircase, and the scorecard row that states the contradiction.
"""

from __future__ import annotations

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.thesis.card import nearest_citation
from mpc_muscle.thesis.protocols import LEVELS, level_ends, loop_area, staircase_input

HOLD = 60.0      # long holds: the model at rest at every level's end (pole 0.9356: e^-40)


def _ends(m, cycles=3, hold=HOLD, **kw):
    out = m.simulate(staircase_input(cycles, hold), y0=0.0, **kw)
    if kw.get("return_w"):
        y, w = out
        return level_ends(np.asarray(y), cycles, hold)[-1], level_ends(np.asarray(w), cycles,
                                                                      hold)[-1]
    return level_ends(np.asarray(out), cycles, hold)[-1]


def _w_area(l_ends, w_ends):
    """Cyclic trapezoid sum of w dl (the Bouc-Wen loop's area)."""
    return float(np.sum(0.5 * (w_ends + np.roll(w_ends, -1)) * (np.roll(l_ends, -1) - l_ends)))


def _random_class_one(rng):
    A = rng.uniform(0.2, 3.0)
    s = 10 ** rng.uniform(-3, -1)              # beta + gamma
    r = rng.uniform(-0.95, 1.0)                # gamma / beta: beta - gamma >= 0
    beta = s / (1 + r)
    return mm.BoucWen(A=A, beta=beta, gamma=r * beta, n=1)


def test_the_loop_area_is_minus_a1_one_minus_alpha_over_b_times_the_bouc_wen_loops():
    g1 = mm.catalog.load("thesis-g1")
    a1, b = float(g1.theta[0]), float(g1.theta[1])
    rng = np.random.default_rng(24)
    checked = 0
    for _ in range(40):
        bw = _random_class_one(rng)
        assert bw.bibo_class == "I"
        alpha = rng.uniform(0.5, 0.999)
        l_e, w_e = _ends(mm.HysteresisARX(g1, bw, alpha=alpha), return_w=True)
        if not np.all(np.isfinite(l_e)) or np.abs(l_e).max() > 1e4:
            continue                            # a model that drifts away: no loop to read
        checked += 1
        w_loop = _w_area(l_e, w_e)
        assert w_loop > 0                       # class I: the Bouc-Wen loop dissipates
        area = loop_area(l_e)
        assert area == pytest.approx(-a1 * (1 - alpha) / b * w_loop, rel=1e-6, abs=1e-9)
        assert area < 0                         # ascending above descending
    assert checked >= 30


def test_alpha_one_and_a_single_valued_curve_have_no_loop():
    g1 = mm.catalog.load("thesis-g1")
    bw = mm.BoucWen(A=1.0, beta=0.004, gamma=-0.0002, n=1)
    assert abs(loop_area(_ends(mm.HysteresisARX(g1, bw, alpha=1.0)))) < 1e-9
    assert abs(loop_area(3.0 * np.asarray(LEVELS) ** 0.5)) < 1e-12
    with pytest.raises(ValueError, match="one value per level"):
        loop_area(np.zeros(3))


def test_a_friction_loop_descending_above_ascending_is_positive():
    p = np.asarray(LEVELS)
    up = np.arange(len(p)) < 6
    l_e = 500 * p - np.where(up, 5.0, -5.0) * (p > 0)   # friction: lower on the way up
    assert loop_area(l_e) > 0


@pytest.mark.parametrize("name", ["thesis-g1-bw", "thesis-g1-bw-load"])
def test_the_thesis_models_return_work_on_the_thesis_staircase(name):
    m = mm.catalog.load(name)
    assert loop_area(_ends(m, cycles=5, hold=5.0)) < 0     # section 4.6.1: 5 s per level


def test_the_scorecard_row_cites_both_passages_and_the_rig_loop_is_passive():
    ctx = mm.thesis.Context(quick=True)
    card = mm.thesis.scorecard(rows=["eq4.26-loop-orientation"], context=ctx)
    (row,) = card.rows
    assert row["verdict"] == "conflicting"
    assert row["thesis"] < 0 < row["project"]
    assert len(row["citations"]) == 2
    assert row["side"].startswith("4.5 / Table 4.1")


def test_the_nearest_citation_of_a_signed_value_is_by_distance():
    cites = (("a", -7.0), ("b", 0.0))
    assert nearest_citation(cites, 3.6) == "b"
    assert nearest_citation(cites, -5.0) == "a"
    assert nearest_citation(cites, float("nan")) == ""
    assert nearest_citation((("x", 1044.0), ("y", 519.0)), 502.0) == "y"   # log ratio
