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
