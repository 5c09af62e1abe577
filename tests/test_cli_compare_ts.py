"""The terminal table of ``mpc-muscle compare`` names each row's sampling period.

Provenance: PI runs at Ts 0.01 s and the other controllers at 0.1 s (PI-Ts0.1 is the PI at
0.1 s); the report groups its rows by Ts but the terminal table had no Ts column, so PI's
rows looked comparable with the others'.
"""

from __future__ import annotations

import json

from mpc_muscle.cli import main
from mpc_muscle.configs import resolve
from mpc_muscle.experiments import METRIC_KEYS, format_table


def _row(name, Ts):
    return {"controller": name, "label": name, "load_kg": 0.0, "Ts": Ts,
            **{k: (0 if k == "switches" else 1.0) for k in METRIC_KEYS}}


def test_format_table_has_a_ts_column_in_seconds():
    lines = format_table([_row("PI", 0.01), _row("PI-Ts0.1", 0.1)]).splitlines()
    head, units = lines[0].split(), lines[1].split()
    assert head[:3] == ["controller", "load", "Ts"]
    assert units[:2] == ["[kg]", "[s]"]
    assert lines[3].split()[:3] == ["PI", "0", "0.01"]
    assert lines[4].split()[:3] == ["PI-Ts0.1", "0", "0.1"]


def test_cli_compare_prints_each_controllers_ts_and_json_is_unchanged(capsys):
    names = ["PI", "PI-Ts0.1", "MPC"]
    assert main(["compare", "--controllers", *names, "--loads", "0", "--duration", "0.5",
                 "--no-output"]) == 0
    rows = {ln.split()[0]: ln.split() for ln in capsys.readouterr().out.splitlines()
            if ln.split() and ln.split()[0] in names}
    for name in names:
        assert float(rows[name][2]) == resolve(name).Ts, rows[name]
    assert main(["compare", "--controllers", "PI", "--loads", "0", "--duration", "0.5",
                 "--no-output", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["PI"]["0"]) == set(METRIC_KEYS)     # the --json keys as before


def test_cli_compare_says_where_rows_rank_and_points_to_the_report(capsys, tmp_path):
    """A new user read MPC-1pt's 0.71 mm (Ts 0.01 s) as the overall winner: the terminal must
    say that rows rank only within one load and Ts, and send the reader to report.html."""
    out = tmp_path / "c"
    assert main(["compare", "--controllers", "PI", "MPC", "--loads", "0", "--duration", "0.5",
                 "--out", str(out), "--no-figures"]) == 0
    text = capsys.readouterr().out
    assert "rank rows only within one load and one Ts" in text
    assert "Ts 0.01 and 0.1 s" in text
    assert f"read first: {out / 'report.html'}" in text
    assert (out / "report.html").is_file()
    # one sampling period: nothing to warn about
    assert main(["compare", "--controllers", "MPC", "--loads", "0", "--duration", "0.5",
                 "--no-output"]) == 0
    assert "rank rows only" not in capsys.readouterr().out
