"""``mpc-muscle identify`` says why a free-run fit is poor and which option helps.

Provenance: on an open-loop log made by ``mpc-muscle record --prbs --load-kg 3.5`` identify
reported a free-run fit of -37 % without ``--remove-mean`` and no hint; the log's operating
point (mean displacement ~46 mm) is far from 0 and an ARX model has no offset term.
"""

from __future__ import annotations

import re

import pytest

from mpc_muscle.cli import main

_FREE = re.compile(r"^free run\s+(-?[\d.]+|-inf)$", re.M)


def _identify(capsys, log, out, *flags):
    assert main(["identify", str(log), "--out", str(out), "-q", *flags]) == 0
    text = capsys.readouterr().out
    return text, float(_FREE.search(text).group(1))


@pytest.fixture(scope="module")
def prbs_log(tmp_path_factory):
    """The new user's log: ``record --prbs --load-kg 3.5`` (60 s, levels -10 / 10 V)."""
    d = tmp_path_factory.mktemp("rec")
    assert main(["record", "--prbs", "--load-kg", "3.5", "--out", str(d), "--name", "rec"]) == 0
    return d / "rec.csv"


def test_a_poor_free_run_fit_names_the_operating_point_and_remove_mean(prbs_log, tmp_path,
                                                                       capsys):
    plain, free = _identify(capsys, prbs_log, tmp_path / "a")
    assert free < 0.0                                   # the reported -37 %
    hints = [ln for ln in plain.splitlines() if ln.startswith("hint:")]
    assert hints, plain
    text = " ".join(hints)
    assert "operating point" in text, text
    assert "--remove-mean" in text, text
    # the hint's figure is what --remove-mean gives on this log, and that fit is good
    promised = float(re.search(r"with --remove-mean the free-run fit is (-?[\d.]+) %",
                               text).group(1))
    fixed_text, fixed = _identify(capsys, prbs_log, tmp_path / "b", "--remove-mean")
    assert promised == pytest.approx(fixed, abs=0.005)
    assert fixed >= 50.0 > free
    assert "hint:" not in fixed_text, fixed_text        # a good fit: no hint


def test_a_log_that_hardly_moves_gets_an_excitation_hint_not_remove_mean(tmp_path, capsys):
    # a PRBS inside the valves' dead band: the rig barely moves (sensor noise), nothing fits
    from mpc_muscle.rig import RigParameters

    v = f"{0.7 * RigParameters.load().dead_band:.3g}"
    assert main(["record", "--prbs", "--levels", f"-{v}", v, "--out", str(tmp_path),
                 "--name", "small"]) == 0
    capsys.readouterr()
    text, free = _identify(capsys, tmp_path / "small.csv", tmp_path / "o", "--remove-mean")
    assert free < 50.0
    hint = " ".join(ln for ln in text.splitlines() if ln.startswith("hint:"))
    assert "output varies by only" in hint, text
    assert "--levels" in hint, text
    assert "with --remove-mean the free-run fit is" not in hint
