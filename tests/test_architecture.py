"""Architecture rules that keep the package legible (issue "architecture", items 6-9).

* ``import mpc_muscle`` imports no matplotlib and leaves the backend alone;
* every module stays within 500 lines;
* layers depend one way (docs/architecture.md): a module imports nothing from a higher layer;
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
                "matplotlib": "0.4-0.6 s", "qpsolvers": "0.26 s", "h5py": "file reading only"}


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
