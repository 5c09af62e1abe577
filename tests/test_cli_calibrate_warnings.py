"""``mpc-muscle calibrate`` prints each CalibrationWarning once.

Provenance: the summary table lists each CalibrationWarning (``WARNING (CalibrationWarning):
...``) and the CLI's warning handler printed it again on stderr (``mpc-muscle: warning:
CalibrationWarning: ...``), so every warning appeared twice in the output.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest

import mpc_muscle as mm
import mpc_muscle.rig
from mpc_muscle.cli import main
from mpc_muscle.references import random_levels


def _log_csv(path, params, load_kg=3.5, n=300):
    """Open-loop log of a rig with ``params`` (levels held 1 s); its CSV carries the load."""
    rig = mm.VirtualRig(load_kg=load_kg, Ts=0.1, seed=1, params=params)
    run = mm.record(rig, random_levels(n, -10.0, 10.0, hold=10, seed=3), seed=1)
    csv_path, _ = run.save(path)
    return csv_path


#: the CLI runs with Python's default warning filters (tests: "error")
pytestmark = pytest.mark.filterwarnings("default")


def test_each_calibration_warning_is_printed_once(tmp_path, capsys):
    """k_stretch +30 % on the rig, not calibrated: autocorrelated residuals, one warning."""
    prior = mm.RigParameters.load()
    log = _log_csv(tmp_path / "log", replace(prior, k_stretch=1.3 * prior.k_stretch))
    code = main(["calibrate", str(log), "--out", str(tmp_path / "cal"), "-q",
                 "--parameters", "supply_area,discharge_area,k_contract,friction_f1"])
    out, err = capsys.readouterr()
    assert code == 0, out + err
    (text,) = json.loads((tmp_path / "cal" / "calibration.json").read_text())["warnings"]
    assert "autocorrelated" in text
    assert (out + err).count(text) == 1, out + err
    assert "CalibrationWarning" in out


def test_other_warnings_raised_while_calibrating_still_reach_stderr(tmp_path, capsys,
                                                                   monkeypatch):
    """Only what the table shows is held back; a warning it does not list is printed."""
    real = mpc_muscle.rig.calibrate

    def noisy(*args, **kwargs):
        warnings.warn("a warning the summary does not list", mm.exceptions.MpcMuscleWarning,
                      stacklevel=1)
        return real(*args, **kwargs)

    monkeypatch.setattr(mpc_muscle.rig, "calibrate", noisy)
    log = _log_csv(tmp_path / "log", mm.RigParameters.load(), n=200)
    assert main(["calibrate", str(log), "--out", str(tmp_path / "cal"), "-q",
                 "--parameters", "k_contract"]) == 0
    _out, err = capsys.readouterr()
    assert err.count("a warning the summary does not list") == 1, err
    assert np.isfinite(json.loads((tmp_path / "cal" / "calibration.json").read_text())
                       ["parameters"]["k_contract"])
