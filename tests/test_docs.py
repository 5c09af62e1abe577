"""The documentation: tutorials, API pages, docstring examples and (slow) the Sphinx build.

Fast tests check that every tutorial compiles and is one the gallery runs, that the API
reference has a page for every public subpackage, and that the docstring examples pass as
doctests. The slow ones run each tutorial in a clean folder (it must write only to a temporary
folder) and build the HTML offline with warnings as errors, as the docs CI command does::

    python -m sphinx -W --keep-going -b html docs docs/_build/html
"""

from __future__ import annotations

import ast
import doctest
import importlib
import importlib.util
import inspect
import os
import pkgutil
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import mpc_muscle

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
EXAMPLES = ROOT / "examples"
TUTORIALS = sorted(EXAMPLES.glob("tutorial_*.py"))
#: the four tutorials of the issue "Users", item 1, by topic
TOPICS = ("identification", "mpc_design", "compare_controllers", "deploy")
#: the subpackages the API reference must cover (besides mpc_muscle.__all__ itself)
REQUIRED_API = ("catalog", "ident", "estimation", "rig", "controllers", "realtime", "sweep",
                "campaign", "codegen", "plotting")


def _conf():
    spec = importlib.util.spec_from_file_location("mpc_muscle_docs_conf", DOCS / "conf.py")
    conf = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(conf)
    return conf


def test_the_four_tutorials_exist_in_order():
    names = [p.stem for p in TUTORIALS]
    assert names == [f"tutorial_{i}_{t}" for i, t in enumerate(TOPICS, start=1)]


@pytest.mark.parametrize("path", TUTORIALS, ids=lambda p: p.stem)
def test_tutorial_compiles_and_has_a_gallery_title(path):
    src = path.read_text(encoding="utf-8")
    compile(src, str(path), "exec")
    doc = src.split('"""')[1]
    # the first line is an rst comment (ruff's summary line), then the page title
    first, blank, title, underline = doc.splitlines()[:4]
    assert first.startswith(".. ")
    assert first.endswith(".")
    assert blank == ""
    assert title
    assert re.fullmatch(r"=+", underline)
    assert len(underline) == len(title)
    # the gallery runs every tutorial at build time
    assert re.search(_conf().sphinx_gallery_conf["filename_pattern"], str(path))


def test_every_example_script_is_a_tutorial_the_gallery_runs():
    scripts = sorted(p for p in EXAMPLES.glob("*.py"))
    assert scripts == TUTORIALS
    header = (EXAMPLES / "GALLERY_HEADER.rst").read_text(encoding="utf-8")
    assert len(re.findall(r"^\d\. ", header, flags=re.M)) == len(TUTORIALS)


def test_api_reference_has_a_page_per_public_module():
    conf = _conf()
    pages = {p.stem for p in (DOCS / "api").glob("*.rst")} - {"index"}
    index = (DOCS / "api" / "index.rst").read_text(encoding="utf-8")
    for modname in conf.API_MODULES:
        short = modname.rsplit(".", 1)[-1]
        assert short in pages, modname
        page = (DOCS / "api" / f"{short}.rst").read_text(encoding="utf-8")
        assert f".. public-api:: {modname}" in page
        assert re.search(rf"^   {re.escape(short)}$", index, flags=re.M), short
    for sub in REQUIRED_API:
        assert f"mpc_muscle.{sub}" in conf.API_MODULES
    for name in mpc_muscle.__all__:  # the subpackages mm.__all__ exposes have pages too
        obj = getattr(mpc_muscle, name)
        if type(obj).__name__ == "module":
            assert obj.__name__ in conf.API_MODULES, obj.__name__


def test_api_page_lists_every_public_name():
    conf = _conf()
    for modname in conf.API_MODULES:
        mod = importlib.import_module(modname)
        text = "\n".join(conf.api_page_lines(modname))
        for name in conf.public_names(mod):
            assert re.search(rf"[.~ ]{re.escape(name)}\b", text), f"{modname}.{name}"


def test_markdown_pages_are_in_the_toctree():
    index = (DOCS / "index.md").read_text(encoding="utf-8")
    assert ":glob:" in index
    assert re.search(r"^\*$", index, flags=re.M)
    assert ":relative-docs: docs/" in index    # the README's docs/X.md links resolve
    for md in ("architecture", "performance", "findings", "thesis-deviations"):
        assert (DOCS / f"{md}.md").is_file()
    for fig in (DOCS / "figures").glob("*.png"):
        assert any(f"/figures/{fig.name}" in p.read_text(encoding="utf-8")
                   for p in (DOCS / "api").glob("*.rst")), fig.name


def _package_modules():
    for info in pkgutil.walk_packages(mpc_muscle.__path__, "mpc_muscle."):
        if not info.name.endswith("__main__"):
            yield info.name


def test_docstring_examples_pass_as_doctests():
    finder, runner = doctest.DocTestFinder(), doctest.DocTestRunner(
        optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    ran = 0
    for name in _package_modules():
        mod = importlib.import_module(name)
        for test in finder.find(mod, name):
            if test.examples:
                ran += 1
                runner.run(test)
    res = runner.summarize(verbose=False)
    assert ran > 0
    assert res.failed == 0


def _run_clean(cmd, cwd, tmp, timeout):
    env = dict(os.environ, MPLBACKEND="Agg", TMPDIR=str(tmp))
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.slow
@pytest.mark.parametrize("path", TUTORIALS, ids=lambda p: p.stem)
def test_tutorial_runs_and_writes_only_to_a_temporary_folder(path, tmp_path):
    # the docs build runs them too; this checks where they write
    cwd, tmp = tmp_path / "cwd", tmp_path / "tmp"
    cwd.mkdir()
    tmp.mkdir()
    before = sorted(p.name for p in EXAMPLES.iterdir())
    res = _run_clean([sys.executable, str(path)], cwd, tmp, timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]
    assert list(cwd.iterdir()) == []
    assert list(tmp.iterdir()) == []                  # and it removes what it wrote
    assert sorted(p.name for p in EXAMPLES.iterdir()) == before
    # what it prints is the gallery page: no path of the machine that built it
    # (before: tutorial 4 printed "... in /tmp/mm_tutorial_deploy__mmvt06v/c")
    for out in (res.stdout, res.stderr):
        assert str(tmp) not in out, out
        assert str(cwd) not in out, out
        assert "mm_tutorial_" not in out, out


@pytest.mark.slow
def test_docs_build_offline_with_warnings_as_errors(tmp_path):
    # a copy of the sources, so the test writes nothing into the work tree
    src = tmp_path / "src"
    shutil.copytree(DOCS, src / "docs", ignore=shutil.ignore_patterns("_build", "tutorials"))
    shutil.copytree(EXAMPLES, src / "examples")
    # docs/performance.md is rendered from the benchmarks' JSON at build time (conf.py)
    shutil.copytree(ROOT / "benchmarks", src / "benchmarks",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "README.md", src / "README.md")
    out = src / "docs" / "_build" / "html"
    res = _run_clean([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                      str(src / "docs"), str(out)], src, tmp_path, timeout=600)
    assert res.returncode == 0, (res.stdout + res.stderr)[-5000:]
    for page in ("index.html", "api/mpc_muscle.html", "api/ident.html",
                 "tutorials/index.html", "architecture.html", "findings.html"):
        assert (out / page).is_file(), page
    for t in TUTORIALS:
        html = (out / "tutorials" / f"{t.stem}.html").read_text(encoding="utf-8")
        assert "sphx-glr-script-out" in html, t.stem      # it ran and printed
    # the module docstrings that docstrings refer to are on the pages, linked
    assert 'id="module-notes-mpc-muscle-ident-logs"' in (out / "api/ident.html").read_text(
        encoding="utf-8")
    rig = (out / "api/rig.html").read_text(encoding="utf-8")
    assert 'module docstring of <a class="reference internal" href="#module-notes-mpc-' \
        'muscle-rig-calibration"' in rig
    for page in ("api/compiled.html", "api/cwriter.html"):
        assert (out / page).is_file(), page
    assert 'href="api/compiled.html#mpc_muscle.codegen.compiled.CompiledController"' in (
        out / "codegen.html").read_text(encoding="utf-8")
    # the gallery's output boxes wrap long lines (a ReachWarning is one line of 230 chars)
    assert "white-space: pre-wrap" in (out / "_static" / "mpc_muscle.css").read_text(
        encoding="utf-8")
    assert "_static/mpc_muscle.css" in (out / "tutorials" / "tutorial_3_compare_controllers"
                                        ".html").read_text(encoding="utf-8")
    # offline: no page loads a script, style sheet or image from the network
    for html in out.rglob("*.html"):
        text = html.read_text(encoding="utf-8")
        assert not re.search(r'<(script|link|img)[^>]+(src|href)="https?://', text), html


# -- public text (issue 26 item 7) ------------------------------------------------------------
#: an internal issue number: "issue 15", "issues 23/24", "issue #7"; a library's own tracker
#: named with it ("casadi issues #1875") is a reference, not ours
_ISSUE = re.compile(r"(?<!casadi )\bissues? #?\d+", re.I)


def _public_texts():
    """(where, text) of every docstring, ``#:`` comment, docs page, tutorial and the README."""
    for info in ["mpc_muscle", *_package_modules()]:
        path = Path(importlib.util.find_spec(info).origin)
        src = path.read_text(encoding="utf-8")
        tree = ast.parse(src)
        for node in ast.walk(tree):
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef,
                                 ast.AsyncFunctionDef)):
                doc = ast.get_docstring(node)
                if doc:
                    yield f"{info}:{getattr(node, 'lineno', 1)}", doc
        for i, line in enumerate(src.splitlines(), 1):
            if line.strip().startswith("#:"):
                yield f"{info}:{i}", line
    for page in [*DOCS.glob("*.md"), *(DOCS / "api").glob("*.rst"), *TUTORIALS,
                 ROOT / "README.md"]:
        yield str(page.relative_to(ROOT)), page.read_text(encoding="utf-8")


def test_no_public_text_names_an_internal_issue_number():
    # before: "The thesis scorecard: ... (issue 24)" on the mpc_muscle and thesis pages, 6 more
    bad = [f"{where}: {m.group(0)}" for where, text in _public_texts()
           for m in _ISSUE.finditer(text)]
    assert not bad, bad
    assert _ISSUE.search("see issue 15")
    assert not _ISSUE.search("casadi issues #1875")


def test_every_module_docstring_a_docstring_refers_to_is_rendered_and_linked():
    # before: read_log "(the rules of the module docstring)", rig.calibrate, load_mode,
    # run_campaign, the estimators: their modules' docstrings were on no page
    conf = _conf()
    homes = conf.module_homes()
    said = re.compile(r"\bmodule (docstring|docs)\b")
    checked = set()
    for modname in conf.API_MODULES:
        mod = importlib.import_module(modname)
        for name in conf.public_names(mod):
            obj = getattr(mod, name)
            if not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue
            docs = [inspect.getdoc(obj) or ""] + [
                inspect.getdoc(m) or "" for _, m in inspect.getmembers(obj, inspect.isfunction)
                if getattr(m, "__module__", None) == obj.__module__]
            if not any(said.search(d) for d in docs):
                continue
            where = obj.__module__
            page = homes.get(where)
            assert page is not None, f"{modname}.{name}: {where} is on no page"
            lines = conf.api_page_lines(page)
            assert f".. automodule:: {where}" in lines, (where, page)
            assert inspect.getdoc(sys.modules[where]), where
            linked = conf.link_module_docstring("see the module docstring", where)
            assert f"of :ref:`{where} <" in linked or f"of :mod:`{where}`" in linked, linked
            checked.add(where)
    assert {"mpc_muscle.ident.logs", "mpc_muscle.rig.calibration", "mpc_muscle.rig.load",
            "mpc_muscle.campaign"} <= checked, checked
    assert any(m.startswith("mpc_muscle.estimation.") for m in checked), checked


def test_names_the_codegen_page_uses_have_pages():
    # before: docs/codegen.md named `CompiledController` and `cwriter`, which had no page
    conf = _conf()
    text = (DOCS / "codegen.md").read_text(encoding="utf-8")
    for name, module in (("CompiledController", "mpc_muscle.codegen.compiled"),
                         ("cwriter", "mpc_muscle.codegen.cwriter")):
        assert name in text, name
        assert module in conf.API_MODULES, name
    assert "mm.codegen.load(" in text
    assert "load" in mpc_muscle.codegen.__all__
    assert "step_source" not in text                     # a function that no longer exists
    from mpc_muscle.codegen import cwriter
    for name in re.findall(r"`cwriter\.(\w+)", text):
        assert hasattr(cwriter, name), name


def test_gallery_output_boxes_wrap_long_lines():
    # before: a ReachWarning ran off the right edge of the tutorial's output box
    conf = _conf()
    css = [DOCS / d / f for d in conf.html_static_path for f in conf.html_css_files]
    assert css
    assert all(p.is_file() for p in css)
    text = "\n".join(p.read_text(encoding="utf-8") for p in css)
    rule = re.search(r"sphx-glr-script-out[^{]*\{([^}]*)\}", text)
    assert rule, text
    assert "white-space: pre-wrap" in rule.group(1), text


#: measured quantities (a time per step, a size in bytes, a state size) that only a benchmark's
#: JSON may put on a page: typed by hand they go stale (docs/codegen.md printed the AMPC state as
#: 872 bytes after it had become 888, and a C step of 0.04 us the benchmark measured as 0.2 us)
_MEASURED = re.compile(r"\b\d+(?:[.,]\d+)?\s?(?:us|µs|ns)\b|\b\d[\d,]*\s?(?:bytes|B)\b(?! \*)"
                       r"|\b\d+(?:\.\d+)?\s?-\s?\d+(?:\.\d+)?x\b|~\d+x\b")


def _hand_typed_measurements(text: str) -> list[str]:
    return [m.group(0) for m in _MEASURED.finditer(text)]


def test_no_measured_figure_is_typed_on_a_hand_written_page():
    generated = {"performance.md", "findings.md", "spec.md"}   # rendered, or the SPEC's copy
    found = {}
    for page in [*sorted(DOCS.glob("*.md")), ROOT / "README.md"]:
        if page.name in generated:
            continue
        hits = _hand_typed_measurements(page.read_text(encoding="utf-8"))
        if hits:
            found[page.name] = hits
    assert not found, found


def test_the_measured_figure_pattern_finds_the_old_codegen_table():
    old = ("| MPC Hp = Hu = 5 (box) | 0.04 / 0.40 | 7.4 | ~180x | 96 / 936 | <= 1 us |\n"
           "The C figures include ~20 ns of `clock_gettime`; state 872 bytes; 63-114x")
    assert _hand_typed_measurements(old) == ["~180x", "1 us", "20 ns", "872 bytes", "63-114x"]
    assert _hand_typed_measurements("tables > 64 KiB; Ts = 0.1 s; 1 ms substeps") == []


def test_hardware_page_documents_every_register_map_key():
    """Every key a register map accepts is named on docs/hardware.md (a new user's trial found
    the optional ones only in the shipped TOML and in the error messages)."""
    from mpc_muscle.realtime import modbus_map

    text = (DOCS / "hardware.md").read_text()
    keys = (*modbus_map._TOP_KEYS, *modbus_map._CHANNEL_KEYS, *modbus_map.INPUT_FIELDS,
            *modbus_map.OUTPUT_NAMES)
    missing = [k for k in keys if f"`{k}`" not in text and f"[[{k}]]" not in text]
    assert not missing, f"docs/hardware.md does not name the map keys {missing}"
