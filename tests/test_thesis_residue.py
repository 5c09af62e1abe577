"""Causes the scorecard states for rows it does not reproduce, computed from the thesis's models.

Provenance: issue 24 item 5 (honest residue): row 6.4.3-pi-follows-the-sine stays not
reproduced on the twin; its cause is that the thesis's own G3 (Eq. 5.49) needs 2.4x the
valves' range to move the 6.4.3 sine's 50 mm at 0.25 Hz.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

import mpc_muscle as mm
from mpc_muscle.thesis import rows_ch6


def test_the_g3_gain_at_a_frequency_matches_scipys_frequency_response():
    g3 = mm.catalog.load("thesis-g3")
    for f in (0.05, 0.1, 0.25, 0.5):
        _, h = signal.dfreqresp(g3.to_dlti(), w=[2 * np.pi * f * g3.Ts])
        assert rows_ch6._g3_gain_at(f) == pytest.approx(abs(h[0]), rel=1e-12)
    assert 50.0 / rows_ch6._g3_gain_at(0.25) > 20.0      # 23.9 V for the 6.4.3 sine


def test_the_6_4_3_row_states_the_reach_of_the_thesis_g3():
    card = mm.thesis.scorecard(rows=["6.4.3-pi-follows-the-sine"],
                               context=mm.thesis.Context(quick=True))
    (row,) = card.rows
    gain = row["detail"]["Eq. 5.49's |G3| at the sine's frequency [mm/V]"]
    assert gain == pytest.approx(rows_ch6._g3_gain_at(0.25), abs=1e-3)
    if row["verdict"] != "reproduced":
        assert "needs an input amplitude of 23.9 V" in row["cause"]
