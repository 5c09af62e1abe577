"""The README's example runs as written (it is the first code a newcomer copies)."""

from __future__ import annotations

import re

from conftest import REPO


def test_readme_example_runs(tmp_path, monkeypatch, capsys):
    text = (REPO / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks, "the README has no python example"
    monkeypatch.chdir(tmp_path)
    exec(compile(blocks[0], "README.md", "exec"), {})
    out = capsys.readouterr().out.split()
    assert "I" in out                         # the Bouc-Wen class line
    assert float(out[-1]) < 5.0               # AMPC tracks within millimetres


def test_ci_runs_exactly_the_readme_test_command():
    # the README's second command is what CI runs (lint, types and tests alike)
    readme = (REPO / "README.md").read_text()
    block = re.findall(r"```bash\n(.*?)```", readme, re.S)[0]
    test_cmd = [ln for ln in block.splitlines() if "pytest" in ln]
    assert len(test_cmd) == 1
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    assert test_cmd[0].strip() in [ln.strip() for ln in ci]
    assert "ruff check" in test_cmd[0] and "mypy mpc_muscle" in test_cmd[0]
