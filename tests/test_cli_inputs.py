"""Command-line inputs a unit slip or a typo leaves (issue 23, items 15 and 16)."""

from __future__ import annotations

import pytest

from mpc_muscle import cli


def test_simulate_load_in_grams_is_a_usage_error_naming_the_range(capsys):
    # `simulate --load 3500` ended in "mpc-muscle: error: math domain error" (exit 2)
    assert cli.main(["simulate", "--load", "3500", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "load_kg [kg] must be within 0 .. " in err and "got 3500 - grams?" in err


def test_simulate_warns_on_more_than_an_hour_of_simulated_time(monkeypatch, capsys):
    # `simulate --duration 30000` (meant as ms) ran 3,000,000 steps without a word
    import mpc_muscle.experiments as ex

    class Stop(Exception):
        pass

    def run_configuration(*a, **k):
        raise Stop
    monkeypatch.setattr(ex, "run_configuration", run_configuration)
    with pytest.raises(Stop):
        cli.main(["simulate", "--duration", "30000"])
    err = capsys.readouterr().err
    assert ("mpc-muscle: warning: MpcMuscleWarning: duration 30000 s is more than an hour of "
            "simulated time (3,000,000 steps at Ts = 0.01 s) - milliseconds?") in err, err
    with pytest.raises(Stop):
        cli.main(["simulate", "--duration", "3600"])
    assert "more than an hour" not in capsys.readouterr().err
