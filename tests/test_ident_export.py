"""The catalogue writer (mpc_muscle.ident.export): TOML values by tomli-w, numpy scalars too.

Issue 25 item 5: the hand-written value writer wrote ``np.int64(2)`` as the string ``"2"`` and
``np.bool_(True)`` as the string ``"True"``, so a number or flag read back as text.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.ident.export import model_to_toml, toml_value

if sys.version_info >= (3, 11):
    import tomllib
else:                                   # pragma: no cover
    import tomli as tomllib


@pytest.mark.parametrize(("value", "expected"), [
    (np.int64(2), 2), (np.int32(-3), -3), (np.bool_(True), True), (np.bool_(False), False),
    (np.float64(0.1), 0.1), (np.float32(0.5), 0.5), (np.str_("G3"), "G3"),
    ([np.int64(1), np.float64(2.5), np.bool_(False)], [1, 2.5, False]),
    (np.array([1.0, 2.0]), [1.0, 2.0]), (True, True), (7, 7), (1e-300, 1e-300),
    ('quote " backslash \\ tab \t é \x7f', 'quote " backslash \\ tab \t é \x7f'),
])
def test_values_read_back_as_the_same_type_and_value(value, expected):
    text = f"v = {toml_value(value)}\n"
    got = tomllib.loads(text)["v"]
    assert got == expected, text
    assert type(got) is type(expected), text


def test_an_entry_reads_back_through_the_catalogue(tmp_path):
    m = mm.catalog.load("thesis-g3")
    f = tmp_path / "m.toml"
    f.write_text(model_to_toml(m, name="m", source="t", load_kg=np.float32(3.5),
                               notes="é and \"quotes\""), encoding="utf-8")
    back = mm.catalog.load_file(f)["m"]
    assert np.array_equal(back.theta, m.theta)
    assert (back.na, back.nb, back.nk) == (m.na, m.nb,
                                                                                   m.nk)
    doc = tomllib.loads(f.read_text(encoding="utf-8"))["model"][0]
    assert doc["load_kg"] == 3.5
    assert doc["stable"] is True
    assert doc["notes"] == 'é and "quotes"'
