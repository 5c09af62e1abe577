"""Command-line inputs a unit slip or a typo leaves (issue 23, items 15 and 16)."""

from __future__ import annotations

import pytest

from mpc_muscle import cli


def test_simulate_load_in_grams_is_a_usage_error_naming_the_range(capsys):
    # `simulate --load 3500` ended in "mpc-muscle: error: math domain error" (exit 2)
    assert cli.main(["simulate", "--load", "3500", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "load_kg [kg] must be within 0 .. " in err
    assert "got 3500 - grams?" in err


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


def test_an_unknown_study_gets_a_did_you_mean(capsys):
    # `mpc-muscle study tabel_5_2` printed the list of every study, no suggestion
    assert cli.main(["study", "tabel_5_2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mpc-muscle: error: unknown study 'tabel_5_2'; did you mean "
                          "table_5_2_pi_vs_mpc?"), err
    assert err.count("\n") == 1
    assert cli.main(["study", "estimaton"]) == 2
    assert "did you mean estimation?" in capsys.readouterr().err
    assert cli.main(["study", "zzzz"]) == 2           # nothing close: the list, no guess
    err = capsys.readouterr().err
    assert "did you mean" not in err
    assert "choose from" in err
    assert "estimation" in err
