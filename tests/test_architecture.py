"""Architecture rules that keep the package legible (issue "architecture", items 6-9).

* ``import mpc_muscle`` imports no matplotlib and leaves the backend alone;
* every module stays within 500 lines;
* layers depend one way (docs/architecture.md): a module imports nothing from a higher layer,
  between top-level modules (:data:`LAYERS`) and between the modules of a sub-package
  (:data:`SUBLAYERS`), function-level (lazy) imports included;
* no import cycle between any two modules, lazy imports included (a lazy import hides a cycle
  from Python, not from the design: issue 25 item 7);
* no module imports another module's private names.
"""

from __future__ import annotations

import ast
import subprocess
import sys

import pytest
from conftest import REPO

PKG = REPO / "mpc_muscle"
#: layer of each top-level module / subpackage (docs/architecture.md)
LAYERS = {
    "exceptions": 0, "_validate": 0, "_io": 0, "_jit": 0, "valve_mode": 0, "metrics": 0,
    "dynamics": 1, "muscle": 1, "qp": 1,
    "catalog": 2, "ident": 2, "estimation": 2, "rig": 2,
    "controllers": 3, "realtime": 3,
    "references": 2, "sim": 4, "configs": 4, "experiments": 4, "plotting": 4, "sweep": 4,
    "campaign": 4, "codegen": 4, "report": 4, "run_views": 4, "thesis": 4, "cli": 5, "__init__": 5, "__main__": 5,
}
#: imports allowed against the layering, with the reason
EXCEPTIONS = {
    # the loop checks measurements with the controllers' own rule, and campaigns of layer 4
    ("realtime", "controllers"): "same layer",
}


def _modules():
    for f in sorted(PKG.rglob("*.py")):
        rel = f.relative_to(PKG)
        yield f, rel.parts[0].removesuffix(".py")


def test_import_mpc_muscle_imports_no_matplotlib_and_keeps_the_backend():
    code = ("import os, sys\n"
            "import mpc_muscle as mm\n"
            "assert 'matplotlib' not in sys.modules, 'matplotlib imported by mpc_muscle'\n"
            "fig = mm.plotting._subplots(1, 1, figsize=(2, 2))[0]\n"
            "import matplotlib\n"
            "print(matplotlib.get_backend())\n")
    env = {"PATH": "/usr/bin:/bin", "MPLBACKEND": "svg", "PYTHONPATH": str(REPO)}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         cwd=REPO)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "svg"


#: heavy imports that ``import mpc_muscle`` must not pay (measured cost of each alone):
#: each loads where it is used, so the CLI starts in ~0.28 s and sweep workers start fast
LAZY_IMPORTS = {"scipy": "scipy.linalg 0.22 s, scipy.signal 0.66 s",
                "osqp": "0.21 s (jinja2 for its code generation)", "numba": "0.22 s",
                "matplotlib": "0.4-0.6 s", "qpsolvers": "0.26 s", "h5py": "file reading only",
                "casadi": "0.03-0.1 s", "daqp": "the QP backend", "numpy": "0.06-0.15 s",
                "importlib.metadata": "0.02-0.05 s (the version, read when asked)"}


def _loaded_by(code: str) -> list[str]:
    """The modules a fresh interpreter has after ``code`` that the bare one does not."""
    show = "import sys\nprint(' '.join(sorted(sys.modules)))\n"
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO)}
    runs = [subprocess.run([sys.executable, "-c", c + show], capture_output=True, text=True,
                           cwd=REPO, env=env) for c in ("", code + "\n")]
    for res in runs:
        assert res.returncode == 0, res.stderr
    return sorted(set(runs[1].stdout.split()) - set(runs[0].stdout.split()))


def test_import_mpc_muscle_loads_only_the_package_module_issue_27_item_6():
    # before: campaign, experiments, rig.calibration, numpy, casadi and daqp (0.35 s beyond
    # the interpreter); now every public name loads on first use (module __getattr__)
    new = _loaded_by("import mpc_muscle")
    assert [m for m in new if m.startswith("mpc_muscle")] == ["mpc_muscle"], new
    assert not [m for m in new if m.split(".")[0] in LAZY_IMPORTS or m in LAZY_IMPORTS], new


def test_help_loads_no_verb_and_no_numpy():
    new = _loaded_by("import mpc_muscle.cli, contextlib, io\n"
                     "with contextlib.redirect_stdout(io.StringIO()):\n"
                     "    try:\n        mpc_muscle.cli.main(['--help'])\n"
                     "    except SystemExit:\n        pass")
    assert [m for m in new if m.startswith("mpc_muscle")] == [
        "mpc_muscle", "mpc_muscle.cli", "mpc_muscle.cli.args", "mpc_muscle.cli.thesis_cmd"], new
    assert not [m for m in new if m.split(".")[0] in LAZY_IMPORTS or m in LAZY_IMPORTS], new


def test_every_public_name_loads_on_first_use():
    code = ("import mpc_muscle as mm\n"
            "missing = [n for n in mm.__all__ if getattr(mm, n, None) is None]\n"
            "assert not missing, missing\n"
            "assert set(mm.__all__) <= set(dir(mm))\n"
            "assert mm.rig.RigParameters and mm.controllers.base.StepInfo is mm.StepInfo\n"
            "from mpc_muscle import *  # noqa\n"
            "assert isinstance(mm.__version__, str)\n"
            "from mpc_muscle.cli import study_names\n"
            "assert callable(study_names)\n"
            "try:\n    mm.no_such_name\nexcept AttributeError as e:\n    print(e)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO)})
    assert res.returncode == 0, res.stderr
    assert "has no attribute 'no_such_name'" in res.stdout


def test_import_mpc_muscle_loads_no_heavy_dependency():
    code = ("import sys\nimport mpc_muscle, mpc_muscle.cli\n"
            f"print([m for m in {sorted(LAZY_IMPORTS)!r} if m in sys.modules])\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO)})
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]", res.stdout


@pytest.mark.parametrize("path", [f for f, _ in _modules()], ids=lambda p: str(p.name))
def test_modules_stay_within_500_lines(path):
    n = len(path.read_text().splitlines())
    assert n <= 500, f"{path.relative_to(REPO)} has {n} lines: split it by idea"


def _imports(tree: ast.AST, pkg_parts: tuple[str, ...]):
    """(target top-level module, imported names, full target) of package-internal imports."""
    for node in ast.walk(tree):
        if not (isinstance(node, ast.ImportFrom) and node.level):
            continue
        base = list(pkg_parts[: len(pkg_parts) - (node.level - 1)])
        target = base + (node.module.split(".") if node.module else [])
        names = [a.name for a in node.names]
        if target:
            yield target[0], names, target
        else:                                   # from . import a, b: the names are modules
            for n in names:
                yield n, [], [n]


def test_layers_depend_one_way_and_private_names_stay_home():
    bad = []
    for f, top in _modules():
        rel = f.relative_to(PKG).with_suffix("")
        parts = tuple(rel.parts[:-1])          # the package the module is in
        tree = ast.parse(f.read_text())
        for target, names, full in _imports(tree, parts):
            # private names stay in their module, also between modules of one package
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if private:
                bad.append(f"{rel}: imports private {private} from {'.'.join(full)}")
            if target not in LAYERS or top not in LAYERS or target == top:
                continue
            if (top, target) in EXCEPTIONS:
                continue
            if LAYERS[target] > LAYERS[top]:
                bad.append(f"{rel}: imports {'.'.join(full)} (layer {LAYERS[target]} > "
                           f"{LAYERS[top]})")
    assert not bad, "\n".join(bad)


# -- module-level import graph (issue 25 item 7) -------------------------------------------------
#: order inside sub-packages (and among top-level modules of one layer): a listed module imports
#: nothing, lazily or not, from a listed module of a higher number. Unlisted modules are held
#: only by the cycle test.
SUBLAYERS = {
    # backends import the problem, the solution and their shared dense data; the factory
    # imports the backends; the certified solver builds on the factory
    "qp": {"problem": 0, "solution": 0, "dense": 1, "box_active_set": 2, "exact_backend": 2,
           "osqp_backend": 2, "qpsolvers_backend": 2, "backend": 3, "certified": 4},
    # the readers import the shared types; read_log dispatches to the readers
    "ident": {"table": 0, "mat": 1, "data": 2, "logs": 3},
    # a run's text is below the figures, the figures below the notebook views
    "": {"run_text": 0, "plotting": 1, "run_views": 2},
    "thesis": {"context": 0, "rig_runs": 0, "twin_models": 1, "protocols": 2},
}


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """ids of the nodes under ``if TYPE_CHECKING:`` (annotations only, never run)."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and (
                (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING")
                or (isinstance(node.test, ast.Attribute) and node.test.attr == "TYPE_CHECKING")):
            for child in node.body:
                skip.update(id(n) for n in ast.walk(child))
    return skip


def _package_sources() -> dict[str, tuple[str, bool]]:
    """Dotted module name (``""`` for the package) -> (source, is a package ``__init__``)."""
    out = {}
    for f in sorted(PKG.rglob("*.py")):
        parts = f.relative_to(PKG).with_suffix("").parts
        init = parts[-1] == "__init__"
        out[".".join(parts[:-1] if init else parts)] = (f.read_text(), init)
    return out


def import_graph(sources: dict[str, tuple[str, bool]]) -> dict[str, set[str]]:
    """Module -> the package modules it imports, at any depth (functions too), relative or
    absolute (``mpc_muscle.x``), without the ``TYPE_CHECKING`` ones. ``from . import x``
    points at module ``x`` when there is one, else at the package."""
    graph: dict[str, set[str]] = {}
    for name, (text, init) in sources.items():
        tree = ast.parse(text)
        skip = _type_checking_nodes(tree)
        here = name.split(".") if name else []
        pkg = here if init else here[:-1]
        out = graph.setdefault(name, set())
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg[: len(pkg) - (node.level - 1)]
                elif node.module and node.module.split(".")[0] == "mpc_muscle":
                    base = []
                else:
                    continue
                mod = node.module or ""
                parts = mod.split(".")[1:] if not node.level else mod.split(".") if mod else []
                target = ".".join(base + parts)
                for a in node.names:
                    sub = f"{target}.{a.name}" if target else a.name
                    out.add(sub if sub in sources else target)
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] == "mpc_muscle":
                        target = ".".join(a.name.split(".")[1:])
                        while target not in sources:
                            target = target.rpartition(".")[0]
                        out.add(target)
        out.discard(name)
        out &= set(sources)
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(cycles)


def sublayer_violations(graph: dict[str, set[str]]) -> list[str]:
    """Imports from a listed module of a sub-package to a listed module of a higher number."""
    bad = []
    for pkg, order in SUBLAYERS.items():
        def key(mod: str, pkg: str = pkg) -> str | None:
            head, _, tail = mod.rpartition(".")
            return tail if head == pkg else None
        for mod, targets in graph.items():
            a = key(mod)
            if a not in order:
                continue
            for t in sorted(targets):
                b = key(t)
                if b in order and order[b] > order[a]:
                    bad.append(f"{mod} (sub-layer {order[a]}) imports {t} (sub-layer {order[b]})")
    return bad


def test_no_import_cycles_lazy_imports_included():
    cycles = import_cycles(import_graph(_package_sources()))
    assert not cycles, "import cycles (lazy imports included): " + "; ".join(
        " <-> ".join(c) for c in cycles)


def test_sub_packages_depend_one_way():
    sources = _package_sources()
    for pkg, order in SUBLAYERS.items():       # a listed module that is gone: update the table
        missing = [m for m in order if (f"{pkg}.{m}" if pkg else m) not in sources]
        assert not missing, f"SUBLAYERS[{pkg!r}] lists modules that do not exist: {missing}"
    bad = sublayer_violations(import_graph(sources))
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize(("module", "lazy_import", "cycle"), [
    # the three cycles of issue 25 item 7, each put back as a function-level import
    ("qp.exact_backend", "from .backend import check_same_shape", {"qp.backend",
                                                                    "qp.exact_backend"}),
    ("ident.table", "from .logs import read_table", {"ident.table", "ident.logs"}),
    ("run_text", "from .plotting import plot_tracking", {"run_text", "plotting"}),
    ("qp.problem", "import mpc_muscle.qp.backend", {"qp.problem", "qp.backend"}),
])
def test_a_reintroduced_lazy_cycle_is_found(module, lazy_import, cycle):
    sources = _package_sources()
    text, init = sources[module]
    sources[module] = (text + f"\n\ndef _lazy():\n    {lazy_import}\n", init)
    graph = import_graph(sources)
    found = [set(c) for c in import_cycles(graph)]
    assert any(cycle <= c for c in found), found
    if module != "qp.problem":                  # the sub-layers see the arrow too
        assert sublayer_violations(graph)


def test_type_checking_imports_are_not_arrows():
    sources = {"": ("", True), "a": ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                     "    from .b import B\n", False),
               "b": ("from .a import A\n", False)}
    graph = import_graph(sources)
    assert graph["a"] == set()
    assert graph["b"] == {"a"}
    assert import_cycles(graph) == []
    sources["a"] = ("def f():\n    from . import b\n", False)
    assert import_cycles(import_graph(sources)) == [["a", "b"]]
