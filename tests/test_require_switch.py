"""``MPC_MUSCLE_REQUIRE`` (SPEC section 13): with a tool named there and absent from PATH, the
tests that need it fail, naming the tool, instead of skipping; without the switch they skip
and ``-rs`` (in the default options) lists why."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys

import pytest
from conftest import REPO, REQUIRE_ENV, TOOL_SKIP_WORDS, required_tools

#: a test of the package that skips without a C compiler (tests/codegen_support.needs_cc)
CC_TEST = "tests/test_codegen.py::test_pi_absurd_measurements_give_the_python_safe_command"


def _pytest(args, cwd, empty_path, require=None):
    env = {k: v for k, v in os.environ.items()
           if k not in (REQUIRE_ENV, "PYTEST_ADDOPTS") and not k.startswith("COV_CORE")}
    env["PATH"] = str(empty_path)             # no compiler, no browser, no toolchain
    if require is not None:
        env[REQUIRE_ENV] = require
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rfEs", "-p", "no:cacheprovider",
                           *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_a_compiler_test_fails_naming_cc_when_required(tmp_path):
    empty = tmp_path / "bin"
    empty.mkdir()
    assert not any(shutil.which(c, path=str(empty)) for c in ("cc", "gcc", "clang"))
    res = _pytest([CC_TEST], REPO, empty, require="cc")
    out = res.stdout + res.stderr
    assert res.returncode == 1, out
    assert "1 error" in out, out
    assert "MPC_MUSCLE_REQUIRE requires 'cc'" in out, out
    assert "no C compiler" in out                               # the skip's own reason


SYNTHETIC = '''
import shutil
import pytest

@pytest.mark.skipif(shutil.which("chromium") is None, reason="no Chromium to render the page")
def test_browser():
    pass

def test_arm():
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not on PATH")

def test_unrelated():
    pytest.skip("pandas is an optional extra")
'''


@pytest.mark.parametrize(("require", "failed", "skipped"), [
    (" chromium , ", ["test_browser"], ["arm-none-eabi-gcc not on PATH"]),
    ("cc,chromium,arm", ["test_browser", "test_arm"], []),
])
def test_each_tool_fails_only_its_own_skips(tmp_path, require, failed, skipped):
    (tmp_path / "bin").mkdir()
    shutil.copy(REPO / "tests" / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "test_tools.py").write_text(SYNTHETIC)
    res = _pytest(["test_tools.py"], tmp_path, tmp_path / "bin", require=require)
    out = res.stdout + res.stderr
    assert res.returncode == 1, out
    # a skipif marker skips at setup, so its failure is a setup error; pytest.skip() in the
    # test body a failure
    assert f"{1 + len(skipped)} skipped" in out, out
    for name in failed:
        assert re.search(rf"(FAILED|ERROR) test_tools.py::{name}\b", out), out
    for tool in required_tools(require) - {"cc"}:
        assert f"MPC_MUSCLE_REQUIRE requires {tool!r}" in out
    for reason in [*skipped, "pandas is an optional extra"]:   # other skips stay, listed (-rs)
        assert re.search(rf"SKIPPED \[1\] test_tools.py:\d+: {reason}", out), out


def test_an_unknown_tool_is_a_usage_error_naming_the_known_ones(tmp_path):
    (tmp_path / "bin").mkdir()
    shutil.copy(REPO / "tests" / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "test_tools.py").write_text(SYNTHETIC)
    res = _pytest(["test_tools.py"], tmp_path, tmp_path / "bin", require="cc,chrome")
    out = res.stdout + res.stderr
    assert res.returncode == 4, out                        # pytest's usage error
    assert "unknown tool(s) chrome" in out
    assert "known: cc, chromium, arm" in out
    assert set(TOOL_SKIP_WORDS) == {"cc", "chromium", "arm"}
