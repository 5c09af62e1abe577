"""Shared fixtures: tolerances in one place, the location of the reference data, and the
``MPC_MUSCLE_REQUIRE`` switch (SPEC section 13).

``MPC_MUSCLE_REQUIRE=cc,chromium,arm`` turns the skips of tests that need those tools into
failures, so a CI that installed them cannot pass with the tests silently skipped. A test that
skips for a missing tool says so in its reason with the words of :data:`TOOL_SKIP_WORDS`
("no C compiler", "no Chromium", "arm-none-eabi-gcc" / "qemu-system-arm not on PATH").
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: high-accuracy references (``.npz``) and the note of how each was made (README.md there)
REFERENCE_DIR = Path(__file__).resolve().parent / "reference"

#: the environment variable naming the tools whose absence fails a run instead of skipping
REQUIRE_ENV = "MPC_MUSCLE_REQUIRE"
#: tool -> words one of which a test's skip reason contains when that tool is missing
TOOL_SKIP_WORDS: dict[str, tuple[str, ...]] = {
    "cc": ("C compiler",),                              # tests/codegen_support.py, cli export
    "chromium": ("Chromium",),                          # tests/test_report.py
    "arm": ("arm-none-eabi", "qemu-system-arm"),        # the Cortex-M targets (SPEC 13)
}


def required_tools(value: str | None = None) -> frozenset[str]:
    """The tools ``MPC_MUSCLE_REQUIRE`` (or ``value``) names; unknown names are refused."""
    raw = os.environ.get(REQUIRE_ENV, "") if value is None else value
    names = frozenset(n.strip() for n in raw.split(",") if n.strip())
    unknown = sorted(names - TOOL_SKIP_WORDS.keys())
    if unknown:
        raise pytest.UsageError(f"{REQUIRE_ENV}={raw!r}: unknown tool(s) {', '.join(unknown)}; "
                                f"known: {', '.join(TOOL_SKIP_WORDS)}")
    return names


_REQUIRED: frozenset[str] = frozenset()


def pytest_configure(config: pytest.Config) -> None:
    """Read the switch once (a bad value is a usage error before any test runs)."""
    global _REQUIRED
    _REQUIRED = required_tools()


def pytest_report_header(config: pytest.Config) -> str | None:
    """Say which tools must be present, so a log shows the switch was on."""
    if not _REQUIRED:
        return None
    return f"{REQUIRE_ENV}: {', '.join(sorted(_REQUIRED))} (a skip for their absence fails)"


def _missing_tool(reason: str) -> str | None:
    """The required tool whose absence ``reason`` names, if any."""
    low = reason.lower()
    for tool in sorted(_REQUIRED):
        if any(w.lower() in low for w in TOOL_SKIP_WORDS[tool]):
            return tool
    return None


def _fail_if_required(rep: pytest.CollectReport | pytest.TestReport) -> None:
    if not _REQUIRED or not rep.skipped or hasattr(rep, "wasxfail"):
        return
    longrepr = rep.longrepr
    reason = str(longrepr[2] if isinstance(longrepr, tuple) else longrepr)
    tool = _missing_tool(reason)
    if tool is not None:
        rep.outcome = "failed"
        rep.longrepr = (f"{REQUIRE_ENV} requires {tool!r}, but the test skipped for its "
                        f"absence: {reason}")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]):
    """A skip for a tool ``MPC_MUSCLE_REQUIRE`` names becomes a failure naming the tool."""
    outcome = yield
    _fail_if_required(outcome.get_result())


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector):
    """The same for a whole module skipped at collection."""
    outcome = yield
    _fail_if_required(outcome.get_result())


# -- Tolerances, one place (osqp-python's conftest) ----------------------------------------------
# Each says what it compares and why it is that size; tests import them by name.

# exact arithmetic identities
#: algebraically exact identities evaluated in floating point (window RLS = batch least squares
#: on the window, lean rebuild = full condensing), relative (SPEC section 5)
EXACT_RTOL = 1e-9
#: CasADi vs numpy path of the same RK4 step (same operations, different order), relative
RTOL_CASADI_NUMPY = 1e-12

# QP solvers and MPC moves [V]
#: exact QP methods (active-set, explicit, DAQP) vs quadprog (Goldfarb-Idnani, exact to
#: rounding) on the MPC's QPs
TOL_EXACT = 1e-9
#: the OSQP backend alone at its default tight tolerances (eps 1e-8) vs quadprog
TOL_OSQP = 1e-6
#: condensed MPC (any backend) vs the sparse (states as variables) reference formulation
TOL_SPARSE = 1e-6
#: certified answers (OSQP under the duality-gap bound CERTIFY_TOL = 1e-6 V, else DAQP) vs
#: quadprog, which itself differs from DAQP by up to 2e-7 V on degenerate vertices
TOL_CERTIFIED = 1e-5

# On/Off search
#: optimal costs of two exact searches (enumeration, branch and bound), relative
RTOL_ONOFF_METHODS = 1e-12
#: reported optimal cost vs the cost recomputed by brute force, relative (the issue's figure)
RTOL_ONOFF_COST = 1e-9


def shared_data_dir() -> Path | None:
    """``../shared/data`` beside the checkout (or ``$MPC_MUSCLE_DATA``), if present."""
    env = os.environ.get("MPC_MUSCLE_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(REPO.parent / "shared" / "data")
    for c in candidates:
        if c.is_dir():
            return c
    return None


@pytest.fixture(scope="session")
def boucwen_benchmark_dir() -> Path:
    """Folder of the Noel-Schoukens Bouc-Wen benchmark CSV files."""
    d = shared_data_dir()
    if d is None or not (d / "boucwen-benchmark").is_dir():
        pytest.skip("reference data ../shared/data/boucwen-benchmark not found "
                    "(set MPC_MUSCLE_DATA)")
    return d / "boucwen-benchmark"
