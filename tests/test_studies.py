"""Smoke test: every study script's ``main`` runs with a tiny duration and writes figures."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

STUDIES = Path(__file__).resolve().parents[1] / "studies"
NAMES = ["table_5_2_pi_vs_mpc", "mpc_vs_ampc_load", "coincident_points", "reference_frequency",
         "onoff_table_5_4", "hysteresis_loops", "model_comparison", "design_hp_r_sweep",
         "constrained_vs_unconstrained", "solver_comparison", "mrac_figs_5_7_5_10",
         "pi_ts_and_load", "saturation_figs_5_16_5_17", "one_point_ampc_long_term",
         "sensorless_sine_tracking", "identification_workflow", "sampling_time",
         "static_model_vs_load", "pressure_estimation_load", "codegen_ampc_realtime"]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"study_{name}", STUDIES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


#: studies whose main takes over ~10 s on 2 cores even at duration 1 s (the identification
#: workflow ~45 s): run with -m slow (.ci/run runs them); the others stay in the default suite
SLOW_STUDIES = {"identification_workflow", "mpc_vs_ampc_load", "reference_frequency",
                "mrac_figs_5_7_5_10", "model_comparison", "onoff_table_5_4",
                "hysteresis_loops"}


# the study shows references beyond the tight bounds' reach on purpose (its figure's point)
@pytest.mark.filterwarnings("ignore::mpc_muscle.exceptions.ReachWarning:study_constrained_vs_unconstrained")
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_STUDIES
                                  else n for n in NAMES])
def test_study_main_runs(name, tmp_path, capsys):
    mod = _load(name)
    res = mod.main(duration=1.0, out=tmp_path)
    assert res["rows"], "a study returns its table rows"
    assert capsys.readouterr().out.strip(), "a study prints its table"
    assert list(tmp_path.rglob("*.png")), "a study writes figures"


def _listed_rows(path: Path) -> set[str]:
    """The ``ROWS`` tuple a study script shows through the thesis scorecard (ast, no import)."""
    import ast

    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "ROWS"
                                                for t in node.targets):
            return set(ast.literal_eval(node.value))
    return set()


def test_every_scorecard_row_is_shown_by_its_study():
    """Each row names a study, and that study shows it through mm.thesis (issue 24)."""
    import mpc_muscle as mm

    for r in mm.thesis.rows():
        path = STUDIES.parent / r.study
        assert path.is_file(), f"{r.id}: no study {r.study}"
        assert r.id in _listed_rows(path), f"{r.study} does not show {r.id} (ROWS)"
    ids = {r.id for r in mm.thesis.rows()}
    for path in STUDIES.glob("*.py"):
        assert _listed_rows(path) <= ids, f"{path.name} lists rows the scorecard lacks"


def test_a_study_returns_the_scorecard_numbers(tmp_path, capsys):
    """The numbers a study shows for its rows are the scorecard's (one measurement)."""
    import mpc_muscle as mm

    res = _load("pi_ts_and_load").main(duration=2.0, out=tmp_path)
    capsys.readouterr()
    card = mm.thesis.scorecard(rows=[r["id"] for r in res["scorecard"]],
                               context=mm.thesis.study_context(2.0))
    assert res["scorecard"] == card.rows


def test_every_study_script_is_smoke_tested():
    scripts = {p.stem for p in STUDIES.glob("*.py")} - {"estimation"}
    assert scripts == set(NAMES)


def test_study_list_describes_every_study(capsys):
    """``mpc-muscle study --list``: one line per script, its name then its docstring's first line."""
    import ast

    from mpc_muscle.cli import main

    assert main(["study", "--list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    scripts = sorted(p.stem for p in STUDIES.glob("*.py") if not p.name.startswith("_"))
    assert [ln.split()[0] for ln in lines] == scripts
    for name, line in zip(scripts, lines, strict=True):
        first = ast.get_docstring(ast.parse((STUDIES / f"{name}.py").read_text())).splitlines()[0]
        assert first, f"{name} has no one-line description"
        assert line.split(None, 1)[1] == first
