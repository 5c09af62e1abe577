"""The benchmarks write JSON results and docs/performance.md is rendered from them.

Every script in benchmarks/ runs in its ``--quick`` mode and writes a results file with the
schema keys (machine, load, versions, date, command, median / p99 per case, ratios against
the contender of the same run); the renderer refuses a file lacking a key; the committed page
is the render of the committed results (``python benchmarks/render.py`` after a run), and a
benchmark without results shows "not measured", not an older number.
"""

from __future__ import annotations

import copy
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
sys.path.insert(0, str(BENCH))

import _results  # noqa: E402
import render  # noqa: E402

SCRIPTS = sorted(p.stem for p in BENCH.glob("bench_*.py"))
NEEDS_CC = {"bench_codegen_mpc", "bench_codegen_onoff", "bench_cross", "bench_c_daqp"}
#: benchmarks that need a contender's sources fetched with pip (no network: they print SKIP)
NEEDS_DOWNLOAD = {"bench_c_daqp"}
#: the Cortex-M benchmark builds with the ARM toolchain and runs QEMU
NEEDS_ARM = {"bench_cross"}


def _committed() -> dict[str, dict]:
    return render.load_results(_results.RESULTS)


@pytest.mark.parametrize("name", SCRIPTS)
def test_each_benchmark_writes_its_results_in_quick_mode(name, tmp_path, request):
    if name in NEEDS_CC and shutil.which(os.environ.get("CC", "cc")) is None:
        pytest.skip("cc: no C compiler to build the exported controllers")
    if name in NEEDS_ARM and not (shutil.which("arm-none-eabi-gcc")
                                  and shutil.which("qemu-system-arm")):
        pytest.skip("arm-none-eabi-gcc / qemu-system-arm not on PATH: no Cortex-M build")
    # the oscillator benchmark times fits on the reference data beside the checkout: the
    # fixture finds it (or $MPC_MUSCLE_DATA) and skips, saying so, where a clone has none
    data = ([str(request.getfixturevalue("boucwen_benchmark_dir"))]
            if name == "bench_oscillator" else [])
    out = tmp_path / f"{name}.json"
    proc = subprocess.run([sys.executable, str(BENCH / f"{name}.py"), "--quick", "--json",
                           str(out), *data], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip(), "the printed table is kept"
    if name in NEEDS_DOWNLOAD and proc.stdout.startswith("SKIP") and not out.exists():
        pytest.skip(f"{name}: {proc.stdout.strip()[:300]}")
    doc = render.load_results(tmp_path)[name]          # validated against the schema
    assert doc["quick"] is True
    assert doc["benchmark"] == name
    assert doc["command"].startswith(f"python benchmarks/{name}.py --quick")
    m = doc["machine"]
    assert m["cores"] >= 1
    assert m["cpu"]
    assert m["python"]
    if hasattr(os, "getloadavg"):
        assert len(m["load_start"]) == 3
        assert len(m["load_end"]) == 3
    assert doc["versions"]["numpy"]
    assert doc["versions"]["mpc_muscle"]
    assert doc["date"] <= doc["date_end"]
    assert doc["cases"], "a quick run still measures something"
    names = {c["name"] for c in doc["cases"]}
    for c in doc["cases"]:
        assert c["samples"] >= 1
        assert c["median"] is not None
        assert c["p99"] is not None
        assert c["p99"] >= c["median"] > 0.0
        if c["contender"] is not None:       # a ratio against a case of the same run
            assert c["contender"] in names
            other = next(o for o in doc["cases"] if o["name"] == c["contender"])
            assert c["ratio"] == pytest.approx(c["median"] / other["median"], rel=1e-12)
    assert doc["interleaved"] is (name not in {"bench_sweep", "bench_oscillator"})


def test_every_script_has_committed_results():
    assert set(SCRIPTS) <= set(_committed()), "run the script, then python benchmarks/render.py"


@pytest.mark.parametrize(("where", "key"), [("", k) for k in _results.REQUIRED]
                         + [("machine", k) for k in _results.REQUIRED_MACHINE]
                         + [("case", k) for k in _results.REQUIRED_CASE])
def test_the_renderer_refuses_a_results_file_lacking_a_schema_key(where, key, tmp_path):
    doc = copy.deepcopy(_committed()["bench_loop"])
    target = doc if where == "" else doc["machine"] if where == "machine" else doc["cases"][1]
    del target[key]
    (tmp_path / "bench_loop.json").write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(ValueError, match=rf"lacks the schema key\(s\) .*\b{key}\b"):
        render.load_results(tmp_path)


def test_the_committed_performance_page_is_the_render_of_the_committed_results():
    text, _ = render.render(_committed())
    page = (ROOT / "docs" / "performance.md").read_text(encoding="utf-8")
    assert page == text, "docs/performance.md is stale: run python benchmarks/render.py"


def test_every_figure_the_template_names_is_in_the_committed_results():
    # a figure the page shows as "not measured" although its benchmark ran is a misspelt case;
    # only contenders not installed on the benchmark machine may be missing
    results = _committed()
    _, missing = render.render(results)
    vers = results["bench_mpc_external"]["versions"]
    allowed = {lib for lib, dist in (("CVXPY", "cvxpy"), ("do-mpc", "do-mpc"))
               if vers.get(dist) is None}
    bad = [m for m in missing
           if not any(m.startswith(f"bench_mpc_external: {lib}") for lib in allowed)]
    assert bad == []


def test_a_benchmark_without_results_is_not_measured_not_an_old_number():
    results = _committed()
    rig_row = next(line for line in render.render(results)[0].splitlines()
                   if line.startswith("| rig step, Ts 0.1 s"))
    assert "not measured" not in rig_row
    del results["bench_rig"]
    text, missing = render.render(results)
    row = next(line for line in text.splitlines() if line.startswith("| rig step, Ts 0.1 s"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "not measured"
    assert cells[2].count("not measured") == 1
    assert "bench_rig (no results file)" in missing
    assert "### Run bench_rig" not in text


def test_every_figure_states_its_run_and_the_page_says_when_the_machine_was_loaded():
    results = _committed()
    text, _ = render.render(results)
    for name, doc in results.items():
        assert f"### Run {name}" in text
        assert doc["command"] in text
        assert doc["date"] in text
    lines = text.splitlines()
    heads = {lines[i - 1] for i, line in enumerate(lines) if line.startswith("| ---")}
    rows = [line for line in lines
            if line.startswith("| ") and "---" not in line and line not in heads]
    assert len(heads) >= 2
    assert rows
    for row in rows:                     # the last column names the run: date, CPU, load
        last = re.split(r"(?<!\\)\|", row.strip("|"))[-1]
        assert last.strip() == "-" or ("load" in last and "x " in last), row
    quiet = copy.deepcopy(results)
    for doc in quiet.values():
        doc["machine"]["load_start"] = doc["machine"]["load_end"] = [0.1, 0.1, 0.1]
    assert "loaded machine" in text if render.loaded(results) else True
    assert "taken on a loaded machine" not in render.render(quiet)[0]
    quick = copy.deepcopy(quiet)
    quick["bench_loop"]["quick"] = True
    assert "`--quick` settings" in render.render(quick)[0]


def test_the_summary_says_which_targets_a_run_missed():
    # a new user's trial: rows missing their own targets (loaded runs) read as if met
    import copy

    results = copy.deepcopy(_committed())

    def row(text):
        line = next(ln for ln in text.splitlines() if ln.startswith("| rig step, Ts 0.1 s"))
        return [c.strip() for c in line.strip("|").split("|")][3]

    case = next(c for c in results["bench_rig"]["cases"]
                if c["name"] == "step Ts 0.1 proportional 0 kg compiled")
    case["median"] = 14.9
    assert row(render.render(results)[0]) == "<= 15 us: met"
    case["median"] = 15.1
    assert row(render.render(results)[0]) == "<= 15 us: **missed**"
    figs = render.Figures(results)
    assert figs.target("x", "bench_rig", median="no such case", le=1) == "x"   # not measured
    with pytest.raises(ValueError, match="one of median / p99 / fig / ratio"):
        figs.target("x", "bench_rig", le=1)
    assert figs.target(">= 2x", "bench_sweep", fig="speedup_jobs2_vs_serial", ge=2.0) \
        == ">= 2x: **missed**"
