"""The CI's two environments test what pyproject.toml promises: .ci/oldest.txt pins every
dependency at its lower bound, and .ci/run runs the README's test command in both venvs."""

from __future__ import annotations

import re
import sys

from conftest import REPO
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: pinned beside the requirement that brings them at the same version: dask[distributed]==V
#: requires distributed==V
COMPANIONS = {"distributed": "dask"}


def _requirements() -> list[Requirement]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    return [Requirement(r) for r in [*project["dependencies"], *extras["dev"], *extras["docs"]]]


def _pins() -> dict[str, Requirement]:
    pins = {}
    for line in (REPO / ".ci" / "oldest.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            r = Requirement(line)
            pins[canonicalize_name(r.name)] = r
    return pins


def _lower_bound(r: Requirement) -> Version:
    lows = [Version(s.version) for s in r.specifier if s.operator == ">="]
    assert len(lows) == 1, f"{r}: state one lower bound (>=), so CI can test it"
    return lows[0]


def test_oldest_pins_each_dependency_at_its_lower_bound():
    pins = _pins()
    for r in _requirements():
        name = canonicalize_name(r.name)
        assert name in pins, f"{r} has no pin in .ci/oldest.txt (add {r.name}=={_lower_bound(r)})"
        pin = pins[name]
        (spec,) = pin.specifier
        says = f".ci/oldest.txt pins {pin}, pyproject.toml says {r}"
        assert spec.operator == "==", says
        assert Version(spec.version) == _lower_bound(r), says
        assert str(pin.marker or "") == str(r.marker or ""), f"{pin} vs {r}: same marker"


def test_oldest_pins_nothing_else():
    wanted = {canonicalize_name(r.name) for r in _requirements()}
    extra = set(_pins()) - wanted - set(COMPANIONS)
    assert not extra, f".ci/oldest.txt pins {sorted(extra)}, which pyproject.toml does not require"
    pins = _pins()
    for companion, owner in COMPANIONS.items():
        assert pins[companion].specifier == pins[owner].specifier


def test_ci_runs_the_readme_command_in_both_venvs():
    readme = (REPO / "README.md").read_text()
    (cmd,) = [ln for ln in readme.splitlines() if ln.startswith("python -m pip install -e ")]
    assert "python -m pytest" in cmd
    assert "python -m sphinx" in cmd
    run = (REPO / ".ci" / "run").read_text()
    assert cmd in run.splitlines()
    assert 'grep -qxF "$README_CMD" README.md' in run
    assert re.search(r'PIP_CONSTRAINT=\$REPO/\.ci/oldest\.txt', run)
    assert "pip install -q --upgrade -e" in run
    assert "python3 -m venv" in run
    assert 'MPC_MUSCLE_REQUIRE="${MPC_MUSCLE_REQUIRE-cc,chromium,arm}"' in run
    assert "-m slow" in run


def test_oldest_venv_runs_the_readme_command_unchanged():
    """Every step of the README's command must pass on the oldest versions too, mypy included
    (it once only reported there: numpy 1.23's annotations and mypy 1.5 gave 11 errors)."""
    run = (REPO / ".ci" / "run").read_text()
    body = run[run.index("\noldest() {\n"):]
    body = body[:body.index("\n}\n")]
    steps = [ln.strip() for ln in body.splitlines()[1:] if ln.strip() and not ln.strip().startswith("#")]
    assert 'bash -c "$README_CMD"' in steps, body
    assert not any("mypy" in s for s in steps), "the oldest venv changes the README's mypy step"


def test_ci_runs_the_readme_main_command_in_a_fresh_venv():
    """The wheel test (a non-editable install loads the catalogue) is slow; CI's first job is
    the README's main command itself, a non-editable install and compare, in its own venv."""
    readme = (REPO / "README.md").read_text()
    (cmd,) = [ln for ln in readme.splitlines() if ln.startswith("python -m pip install . && ")]
    assert "mpc-muscle compare" in cmd
    run = (REPO / ".ci" / "run").read_text()
    assert cmd in run.splitlines()
    assert 'grep -qF "$MAIN_CMD" README.md' in run
    assert "run_in_venv main main" in run
    body = run[run.index("\nmain() {\n"):]
    body = body[:body.index("\n}\n")]
    assert 'bash -c "$MAIN_CMD"' in body
    assert "for k in main newest oldest slow" in run
