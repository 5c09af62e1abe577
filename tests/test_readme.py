"""The README's example runs as written (it is the first code a newcomer copies)."""

from __future__ import annotations

import re

import pytest
from conftest import REPO


def test_readme_example_runs(tmp_path, monkeypatch, capsys):
    import numpy as np

    import mpc_muscle as mm

    text = (REPO / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks, "the README has no python example"
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), ns)
    out = capsys.readouterr().out.splitlines()
    # what the comments say: G3 = 0.1766 z / (z^2 - 1.4406 z + 0.4619) (four printed digits)
    g3 = ns["g3"]
    np.testing.assert_allclose(np.sort(np.real(g3.poles)), np.sort(np.roots([1, -1.4406, 0.4619])),
                               atol=1e-4)
    assert g3.dc_gain == pytest.approx(0.1766 / (1 - 1.4406 + 0.4619), rel=5e-3)  # 8.29 mm/V
    assert float(out[0].split()[-1]) == pytest.approx(round(g3.dc_gain, 2), rel=1e-12)
    assert out[0].startswith("[0.9589 0.4817]")          # real numbers, as the comment shows
    assert out[1] == "I"                                  # the Bouc-Wen class line (Table 4.1)
    assert round(float(out[2]), 1) == 95.0                # Eq. 4.8, the Table 6.2 muscle [N]
    # the last line is the AMPC run's mean |r - l_true| [mm] after the 5 s start-up ...
    run = ns["run"]
    e = np.abs(run.reference - run.true)[run.t >= 5.0]
    assert float(out[-1]) == pytest.approx(float(e.mean()), rel=1e-12)
    # ... and the RLS makes up for the load that degrades the plain MPC (thesis section 5.5,
    # Table 5.2): the same example with MPC tracks worse
    mpc = mm.MPC(g3, Hp=5, Hu=5, Q=1.0, R=0.1, solver="active-set")
    base = mm.simulate(mm.VirtualRig(load_kg=3.5, Ts=0.1, seed=0), mpc,
                       mm.references.Sine(offset=75, amplitude=25, frequency=0.2), 30.0)
    mpc_error = base.metrics(skip=5.0)["mean_abs_error"]
    assert float(out[-1]) < mpc_error, (float(out[-1]), mpc_error)


def test_ci_runs_exactly_the_readme_test_command():
    # the README's second command is what CI runs (lint, types and tests alike)
    readme = (REPO / "README.md").read_text()
    block = re.findall(r"```bash\n(.*?)```", readme, re.S)[0]
    test_cmd = [ln for ln in block.splitlines() if "pytest" in ln]
    assert len(test_cmd) == 1
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    assert test_cmd[0].strip() in [ln.strip() for ln in ci]
    assert "ruff check" in test_cmd[0]
    assert "mypy mpc_muscle" in test_cmd[0]
