"""A reference that is not numbers is refused naming it (issue 23, item 16).

Provenance: ``ctrl.step(90.0, "x")`` raised "could not convert string to float: 'x'" (no word
of ``r``), a dict or a complex a ``TypeError``, and ``"95"`` or ``b"1"`` were taken as 95 mm
and 1 mm; ``simulate`` with an ``r(t)`` returning text the same conversion error.
"""

from __future__ import annotations

import numpy as np
import pytest

import mpc_muscle as mm


def _controllers():
    g3, g4 = mm.catalog.load("thesis-g3"), mm.catalog.load("thesis-g4")
    return {"PI": lambda: mm.PI(kp=0.65, ki=12.12, Ts=0.1), "MRAC": lambda: mm.MRAC(g3),
            "MPC": lambda: mm.MPC(g3, Hp=5), "MPC-1pt": lambda: mm.OneCoincidentMPC(g3, Hp=3),
            "AMPC": lambda: mm.AdaptiveMPC(g3, Hp=5),
            "OnOff-pred": lambda: mm.PredictiveOnOff(g4),
            "OnOff-relay": lambda: mm.RelayOnOff(band=2.0)}


BAD = {"text": "x", "numeric text": "95", "bytes": b"1", "list of text": ["x"],
       "mixed list": [90.0, "x"], "dict": {"r": 90.0}, "complex": 1 + 2j, "None": None,
       "text array": np.array(["x"]), "numeric text array": np.array(["95", "96"]),
       "bool": True, "object": object()}


@pytest.mark.parametrize("kind", list(_controllers()))
def test_a_reference_that_is_not_numbers_is_refused_naming_r(kind):
    make = _controllers()[kind]
    for what, r in BAD.items():
        ctrl = make()
        with pytest.raises(ValueError, match=r"^r must be a real number \[mm\] or a sequence "
                           r"of them \(the preview r\(k\+1\) \.\. r\(k\+H\)\), got ") as info:
            ctrl.step(90.0, r)
        assert "could not convert" not in str(info.value), (kind, what)
    # numbers still pass, in every form
    for r in (90.0, 90, np.float64(90.0), [90.0, 91.0], (90, 91), np.array([90.0, 91.0])):
        make().step(90.0, r)


def test_simulate_names_a_reference_that_is_not_numbers():
    g3 = mm.catalog.load("thesis-g3")

    def run(r):
        return mm.simulate(mm.VirtualRig(physics="python"), mm.MPC(g3, Hp=5), r, 0.5)
    with pytest.raises(ValueError, match=r"reference must be .*, got 'x'"):
        run("x")
    with pytest.raises(ValueError, match=r"reference r\(t\) .* must return real numbers "
                       r"\[mm\].*got 'x'"):
        run(lambda t: "x")
    with pytest.raises(ValueError, match=r"reference must be an array of real numbers"):
        run(["x"])
