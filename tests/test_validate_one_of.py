"""One "must be one of" check (mpc_muscle._validate.one_of) instead of hand-written copies.

Issue 25 item 5: 26 raises spelled "X must be one of ..." by hand, each formatting its choices
its own way (a list, a tuple, a joined string). ``one_of`` names the parameter and every
allowed value, and suggests the closest for a misspelt name.
"""

from __future__ import annotations

import re

import pytest
from conftest import REPO

from mpc_muscle._validate import one_of
from mpc_muscle.exceptions import IdentificationError


def test_one_of_returns_the_choice_and_names_every_allowed_value():
    assert one_of("method", "bnb", ("bnb", "enumerate")) == "bnb"
    assert one_of("n", 2, (1, 2, 3)) == 2
    with pytest.raises(ValueError, match=r"^method must be one of 'bnb', 'enumerate', got 'xyz'$"):
        one_of("method", "xyz", ("bnb", "enumerate"))
    with pytest.raises(ValueError, match=r"; did you mean 'discharge'\?$"):
        one_of("mode", "dischrage", ("supply", "discharge", "keep"))


@pytest.mark.parametrize("value", [True, None, 1.5, [1], float("nan")])
def test_one_of_refuses_look_alikes_and_unhashables(value):
    with pytest.raises(ValueError, match=r"^n must be one of 1, 2, got "):
        one_of("n", value, (1, 2))          # True is not 1 here


def test_one_of_raises_the_callers_error_class():
    with pytest.raises(IdentificationError, match="form must be one of 'I', 'II'"):
        one_of("form", "III", ("I", "II"), error=IdentificationError)


@pytest.mark.parametrize(("call", "match"), [
    ("mm.rig.VirtualRig(physics='fast')", "physics must be one of 'auto', 'compiled', 'python', got 'fast'"),
    ("mm.configs.ControllerConfig('x', 'pid', 0.1)", "kind must be one of 'ampc', "),
    ("mm.ValveMode.coerce('suply')", "did you mean 'supply'"),
    ("mm.dynamics.BoucWen(1.0, 0.5, 0.5, form='III')", "form must be one of "),
])
def test_entry_points_use_it(call, match):
    import mpc_muscle as mm  # noqa: F401  (used by the eval)

    with pytest.raises(ValueError, match=re.escape(match)):
        eval(call)


#: hand-written two-choice raises ("x must be 'a' or 'b'", "must be either") left in files
#: other helpers are editing in this wave (issue 25 item 5): each to become one_of(...)
REMAINING = {"estimation/rls.py": 1}


def test_no_new_hand_written_one_of_checks():
    pattern = re.compile(r"raise \w+\(\s*f?[\"'][^\"']*must be one of")
    pair = re.compile(r"raise \w+\(\s*f?[\"'][^\"]*must be (?:either|'[^']*' or '|\"[^\"]*\" or \")")
    found, pairs = {}, {}
    for f in sorted((REPO / "mpc_muscle").rglob("*.py")):
        rel = f.relative_to(REPO / "mpc_muscle").as_posix()
        if rel == "_validate.py":                       # one_of itself
            continue
        text = f.read_text()
        if n := len(pattern.findall(text)):
            found[rel] = n
        if n := len(pair.findall(text)):
            pairs[rel] = n
    assert not found, f"use mpc_muscle._validate.one_of: {found}"
    extra = {k: v for k, v in pairs.items() if v > REMAINING.get(k, 0)}
    assert not extra, f"use mpc_muscle._validate.one_of: {extra}"
