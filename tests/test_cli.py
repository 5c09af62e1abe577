"""The mpc-muscle command line."""

from __future__ import annotations

import json

import pytest

from mpc_muscle.cli import main


def test_models_table(capsys):
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    for name in ("thesis-g3", "thesis-g2", "thesis-g4-bw"):
        assert name in out
    g2 = next(line for line in out.splitlines() if line.startswith("thesis-g2 "))
    assert "NO" in g2 and "1.3126" in g2


def test_models_json(capsys):
    assert main(["models", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["thesis-g3"]["stable"] is True
    assert rows["thesis-g3"]["dc_gain"] == pytest.approx(8.291, abs=1e-3)


def test_bad_command_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["frobnicate"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err


def test_broken_pipe_ends_quietly():
    """``mpc-muscle ... | head``: the reader leaves; no error line, exit 1 (Python's advice)."""
    import subprocess
    import sys
    code = ("import mpc_muscle.cli as c\n"
            "def spam(args):\n"
            "    for i in range(10**6):\n"
            "        print('line', i)\n"
            "    return 0\n"
            "c.cmd_models = spam\n"
            "raise SystemExit(c.main(['models']))\n")
    p = subprocess.run(f'"{sys.executable}" -c "$CODE" | head -1', shell=True, env={
        **__import__("os").environ, "CODE": code}, capture_output=True, text=True, timeout=60)
    assert p.stdout == "line 0\n"
    assert "error" not in p.stderr and "Traceback" not in p.stderr, p.stderr
