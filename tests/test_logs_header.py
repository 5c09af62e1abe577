"""The metadata header of text logs (``# load_kg = 3.5``, ``# Ts = 0.1``) and its one reader.

Provenance: issue 26 item 4 (a plain CSV could not carry the load; the user guessed
``dataclasses.replace(log, meta={"load_kg": 3.5})``) and issue 25 item 5 (``Samples.from_csv``
parsed CSV headers a second way beside ``ident.logs``: no units, no comments).
"""

from __future__ import annotations

import pytest

import mpc_muscle as mm
from mpc_muscle.ident.header import format_header, parse_header
from mpc_muscle.references import Samples

BODY = "t [s],u [V],l [mm]\n0.0,0.0,1.0\n0.1,1.0,1.5\n0.2,1.0,2.0\n"


def test_read_log_takes_the_load_and_Ts_from_the_header(tmp_path):
    p = tmp_path / "log.csv"
    p.write_text("# taken on the bench, 3 June\n# load_kg = 3.5\n% Ts = 0.1\n"
                 "# valves = onoff\n" + BODY)
    log = mm.ident.read_log(p)
    assert log.meta == {"load_kg": 3.5, "valves": "onoff"}
    assert log.Ts == 0.1


@pytest.mark.parametrize(("line", "message"), [
    ("# load_kg = -1", "line 1: load_kg must be load \\[kg\\], >= 0"),
    ("# load_kg = heavy", "line 1: load_kg must be a number"),
    ("# valves = magic", "line 1: valves must be one of"),
    ("# Ts = 0.2", "the recorded Ts = 0.2 s disagrees with column 't \\[s\\]'"),
])
def test_a_bad_header_value_is_an_error_naming_the_line(tmp_path, line, message):
    p = tmp_path / "log.csv"
    p.write_text(line + "\n" + BODY)
    with pytest.raises(mm.IdentificationError, match=message):
        mm.ident.read_log(p)


def test_a_key_given_twice_and_a_header_against_the_run_json(tmp_path):
    with pytest.raises(mm.IdentificationError, match="load_kg given twice"):
        parse_header("# load_kg = 1\n# load_kg = 2\n" + BODY, "x")
    run = mm.record(mm.VirtualRig(load_kg=1.0), [0.0] * 5)
    csv_p, _ = run.save(tmp_path / "r")
    text = csv_p.read_text().replace("# load_kg = 1.0", "# load_kg = 2.0")
    csv_p.write_text(text)
    with pytest.raises(ValueError, match=r"is not the CSV r\.json was written with"):   # the CSV is no longer the one the JSON commits
        mm.ident.read_log(csv_p)


def test_format_and_parse_round_trip():
    meta = {"load_kg": 3.5, "supply_pressure": 0.27, "valves": "proportional",
            "mode": "valve", "flowmeters": "fig6.12", "other": 1}
    text = format_header(meta, 0.1)
    assert text.splitlines()[:2] == ["# load_kg = 3.5", "# Ts = 0.1"]
    back, Ts = parse_header(text + BODY)
    assert Ts == 0.1
    assert back == {k: v for k, v in meta.items() if k != "other"}


def test_samples_from_csv_reads_units_and_comments_like_every_log(tmp_path):
    p = tmp_path / "ref.csv"
    p.write_text("# a reference\nt [ms];r [cm]\n0;5\n1000;10\n2000;10\n")
    ref = Samples.from_csv(p)
    assert ref.t == (0.0, 1.0, 2.0)
    assert ref.r == (50.0, 100.0, 100.0)
    with pytest.raises(ValueError, match="column 'x' not in"):
        Samples.from_csv(p, column="x")
