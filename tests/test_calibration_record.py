"""Calibration intervals on logs made by ``mm.record`` (issue 26 item 5, a new user's trial).

Provenance: ``mpc-muscle record --prbs --load-kg 0`` and ``--load-kg 3.5`` (the defaults: the
same PRBS and sensor-noise seed 1) on the shipped rig, then ``mpc-muscle calibrate`` with the
prior = the truth: discharge_area 15.8 fell outside [15.621, 15.776] (2.6 standard errors) and
compliance 3.86 outside [3.872, 4.005] (2.3). Measured cause: both logs carry the same sensor
noise sample by sample (same seed), and the long-run covariance summed each log's score as if
the logs were independent; over 200 noise seeds the estimates spread 1.2-1.4x the reported
standard errors (coverage 80-90 %), while with independent seeds the spread matched them.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.ident import prbs, read_log
from mpc_muscle.rig import LogSettings, RigParameters, VirtualRig, calibrate
from mpc_muscle.rig.calibration_intervals import long_run_covariance
from mpc_muscle.rig.simulation_error import SimulationError, parameter_bounds

PRIOR = RigParameters.load()
#: identifiable from a +-10 V PRBS (the dead band is never entered: no effect)
NAMES = ["supply_area", "discharge_area", "k_contract", "friction_f1", "compliance"]


def recorded(load_kg: float, seed: int = 1, prbs_seed: int = 1, n: int = 600,
             params: RigParameters | None = None):
    """What ``mpc-muscle record --prbs --load-kg KG --seed SEED`` writes (PRBS bit 1 s)."""
    u = prbs(n, 10, (-10.0, 10.0), seed=prbs_seed)
    rig = VirtualRig(load_kg=load_kg, Ts=0.1, seed=seed, params=params)
    run = mm.record(rig, u, seed=seed, config={"input": "PRBS"})
    return read_log(run)


@pytest.fixture(scope="module")
def user_case():
    """The trial: two default records (0 and 3.5 kg, seed 1 both), the default set."""
    logs = [recorded(0.0), recorded(3.5)]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cal = calibrate(logs)
    return cal, caught


def test_the_same_log_twice_tells_no_more_than_once():
    """Two copies of one log carry one log's information: the same intervals (the fit is the
    same). A per-log sum counted the copy as independent and narrowed them by sqrt(2).
    (Tolerance 1 %: the degrees-of-freedom factor m / (m - n) differs by 0.4 %.)"""
    log = recorded(3.5, n=300)
    names = ["k_contract", "friction_f1", "compliance"]
    once = calibrate(log, names)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mm.exceptions.CalibrationWarning)
        twice = calibrate([log, log], names)
    assert any("same sensor noise" in w for w in twice.warnings)
    for name in names:
        assert twice.parameters[name] == pytest.approx(once.parameters[name], rel=1e-6)
        lo1, hi1 = once.intervals[name]
        lo2, hi2 = twice.intervals[name]
        assert hi2 - lo2 == pytest.approx(hi1 - lo1, rel=0.01), name
        assert twice.std_errors[name] == pytest.approx(once.std_errors[name], rel=0.01), name


def test_logs_with_the_same_noise_warn(user_case):
    cal, caught = user_case
    shared = [w for w in cal.warnings if "same sensor noise" in w]
    assert len(shared) == 1, cal.warnings
    assert "--seed" in shared[0]
    assert any("same sensor noise" in str(w.message) for w in caught
               if issubclass(w.category, mm.exceptions.CalibrationWarning))


def test_independent_records_do_not_warn_of_shared_noise():
    logs = [recorded(0.0, seed=1, n=300), recorded(3.5, seed=2, n=300)]
    cal = calibrate(logs, ["k_contract", "friction_f1"])
    assert not any("same sensor noise" in w for w in cal.warnings), cal.warnings


def _record_coverage(same_seed: bool, n_prbs: int, n_noise: int) -> tuple[float, np.ndarray]:
    """Coverage of the 95 % standard-error intervals over records of the default rig.

    For each of ``n_prbs`` PRBS seeds the two records (0 and 3.5 kg, 60 s) are made with
    ``n_noise`` noise seeds, the same in both logs (``same_seed``) or not. The estimate of each
    is the Gauss-Newton step from the truth ``-(J^T J)^-1 J^T r`` (the calibrated values equal
    it to within 0.1 standard errors on these logs: the fit is linear at this noise level, so
    a full fit per realisation is not needed) and its standard errors are
    :func:`long_run_covariance` of that realisation's residuals, as :func:`calibrate` reports
    them. Returns (coverage of all values, coverage per parameter).
    """
    lo, hi = parameter_bounds(NAMES, PRIOR, None)
    z0 = np.zeros(len(NAMES))

    def problem(logs):
        return SimulationError(logs, [LogSettings.of(g) for g in logs], PRIOR, NAMES, lo, hi, {})

    inside = []
    for ps in range(1, n_prbs + 1):
        base = [recorded(0.0, prbs_seed=ps), recorded(3.5, prbs_seed=ps)]
        J = problem(base).jacobian(z0, range(len(NAMES)))
        Ai = np.linalg.pinv(J.T @ J)
        for s in range(1, n_noise + 1):
            seed = 1000 * ps + s
            prob = problem([recorded(0.0, seed=seed, prbs_seed=ps),
                            recorded(3.5, seed=seed if same_seed else seed + 500,
                                     prbs_seed=ps)])
            est = -Ai @ J.T @ prob.residual(z0)
            se = np.sqrt(np.diag(long_run_covariance(prob, z0, J)))
            inside.append(np.abs(est) <= 1.96 * se)
    cover = np.array(inside)
    return float(cover.mean()), cover.mean(axis=0)


@pytest.mark.slow
@pytest.mark.parametrize("same_seed", [True, False], ids=["same noise", "independent noise"])
def test_intervals_cover_over_noise_seeds_of_records(same_seed):
    """Coverage of the 95 % intervals over 5 PRBS x 30 noise seeds (750 true values; binomial
    standard deviation 0.8 %). Measured before the fix: 88 % with the same noise in both logs
    (each parameter 86-90 %), 95 % with independent noise; after it 95 % both."""
    total, each = _record_coverage(same_seed, 5, 30)
    assert total >= 0.93, (total, dict(zip(NAMES, each.round(3), strict=True)))
    assert np.all(each >= 0.9), dict(zip(NAMES, each.round(3), strict=True))


# --- the calibrate table (same trial: no units, 'rms'/'noise'/'lag-1' unexplained, a
# parameter at its bound shown with the prior as if calibrated) -----------------------------


@pytest.fixture(scope="module")
def at_bound_fit():
    """Compliance doubled on the rig, its bounds (3, 4.5) mL/MPa: the fit runs to 4.5."""
    from dataclasses import replace

    log = recorded(3.5, n=300, params=replace(PRIOR, compliance=2 * PRIOR.compliance))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cal = calibrate(log, ["k_contract", "compliance"], bounds={"compliance": (3.0, 4.5)})
    return cal, caught


def _row(text: str, name: str) -> str:
    (row,) = [line for line in text.splitlines() if line.startswith(name + " ")]
    return row


def test_parameter_at_its_bound_is_marked_and_warns(at_bound_fit):
    cal, caught = at_bound_fit
    assert cal.at_bound == {"compliance": ("upper", 4.5)}
    assert cal.status("compliance") == "at bound"
    assert cal.status("k_contract") == "fitted"
    assert cal.parameters["compliance"] == PRIOR.compliance  # kept at the prior, not invented
    row = _row(cal.summary(), "compliance")
    assert "at bound" in row
    assert "AT BOUND" in row
    assert "upper bound 4.5 mL/MPa" in row
    # prior column 3.86, calibrated column "at bound": not the prior shown as calibrated
    assert row.split()[2:5] == [f"{PRIOR.compliance:.5g}", "at", "bound"], row
    msgs = [str(w.message) for w in caught
            if issubclass(w.category, mm.exceptions.CalibrationWarning)]
    assert any("compliance ran to its upper bound 4.5 mL/MPa" in m for m in msgs), msgs
    assert any("compliance ran to its upper bound" in w for w in cal.warnings)
    d = cal.to_dict()
    assert d["status"] == {"k_contract": "fitted", "compliance": "at bound"}
    assert d["at_bound"] == {"compliance": {"side": "upper", "bound": 4.5}}


def test_table_has_units_and_explains_its_columns(user_case):
    cal, _ = user_case
    text = cal.summary()
    for name, unit in [("supply_area", "mm^2"), ("k_contract", "N/mm"),
                       ("friction_f1", "N/MPa"), ("compliance", "mL/MPa"), ("dead_band", "V")]:
        assert f" {unit} " in _row(text, name), _row(text, name)
    assert "= prior" in _row(text, "dead_band")  # not identifiable: not shown as calibrated
    assert "displacement [mm]" in text
    assert "pressure [MPa]" in text
    header = next(line for line in text.splitlines() if line.startswith("log "))
    for col in ("rms", "noise", "rms/noise", "lag-1"):
        assert col in header.split()
        assert any(line.strip().startswith(col + " ") for line in text.splitlines()), col
    assert "sqrt(noise^2 + resolution^2 / 12)" in text
    assert "autocorrelation" in text
    assert cal.to_dict()["units"]["compliance"] == "mL/MPa"


def test_cli_calibrate_prints_the_units_and_legend(tmp_path, capsys):
    from mpc_muscle.cli import main

    u = prbs(300, 10, (-10.0, 10.0), seed=1)
    run = mm.record(VirtualRig(load_kg=3.5, Ts=0.1, seed=1), u, seed=1)
    csv_path, _ = run.save(tmp_path / "rec")
    assert main(["calibrate", str(csv_path), "--out", str(tmp_path / "cal"), "-q",
                 "--parameters", "k_contract,friction_f1"]) == 0
    out = capsys.readouterr().out
    assert " N/mm " in _row(out, "k_contract")
    assert "rms/noise   ~1" in out
    assert "lag-1       lag-1 autocorrelation" in out
