"""The version comes from git tags (hatch-vcs) and survives an sdist: ``mm.__version__`` is the
installed distribution's, a tag ``vX.Y.Z`` gives X.Y.Z, no tag a development version, and a
wheel built from the sdist (no .git) keeps the sdist's version."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tarfile
import zipfile
from importlib.metadata import version
from pathlib import Path

import pytest
from conftest import REPO
from packaging.version import Version

import mpc_muscle as mm

pytest.importorskip("build")
pytest.importorskip("hatch_vcs")

PACKAGING_FILES = ("pyproject.toml", "LICENSE", "CHANGELOG.md", "CONTRIBUTING.md", "README.md")


def test_version_is_the_installed_distributions():
    assert mm.__version__ == version("mpc-muscle")
    Version(mm.__version__)                               # PEP 440


def _build(src: Path, out: Path, kind: str) -> Path:
    res = subprocess.run([sys.executable, "-m", "build", f"--{kind}", "--no-isolation",
                          "--outdir", str(out), str(src)], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    (f,) = out.glob("*.tar.gz" if kind == "sdist" else "*.whl")
    return f


def _clone(tmp_path: Path) -> Path:
    git = shutil.which("git")
    if git is None or not (REPO / ".git").exists():
        pytest.skip("needs git and a git checkout")
    dst = tmp_path / "clone"
    subprocess.run([git, "clone", "-q", "--no-tags", str(REPO), str(dst)], check=True)
    for k, v in (("user.email", "ci@example.invalid"), ("user.name", "ci")):
        subprocess.run([git, "-C", str(dst), "config", k, v], check=True)
    # the packaging files as they are in this tree (committed or not) decide the build
    for name in PACKAGING_FILES:
        shutil.copy2(REPO / name, dst / name)
    subprocess.run([git, "-C", str(dst), "add", *PACKAGING_FILES], check=True)
    subprocess.run([git, "-C", str(dst), "commit", "-q", "--allow-empty", "-m", "this tree's"],
                   check=True)
    return dst


def _sdist_version(sdist: Path) -> str:
    return sdist.name.removeprefix("mpc_muscle-").removesuffix(".tar.gz")


@pytest.mark.slow   # three builds, ~30 s
def test_a_tag_names_the_release_and_the_sdist_keeps_it_without_git(tmp_path):
    clone = _clone(tmp_path)
    untagged = _sdist_version(_build(clone, tmp_path / "untagged", "sdist"))
    assert Version(untagged).is_devrelease, untagged          # 0.0.1.devN+g<hash> with no tag
    subprocess.run(["git", "-C", str(clone), "tag", "-a", "v9.8.7", "-m", "test"], check=True)
    sdist = _build(clone, tmp_path / "tagged", "sdist")
    assert _sdist_version(sdist) == "9.8.7"
    with tarfile.open(sdist) as t:
        names = t.getnames()
        assert "mpc_muscle-9.8.7/LICENSE" in names
        assert "mpc_muscle-9.8.7/CHANGELOG.md" in names
        assert not any("/.git/" in n for n in names)
        t.extractall(tmp_path / "unpacked")
    wheel = _build(tmp_path / "unpacked" / "mpc_muscle-9.8.7", tmp_path / "wheel", "wheel")
    assert wheel.name.startswith("mpc_muscle-9.8.7-")
    meta = zipfile.ZipFile(wheel).read("mpc_muscle-9.8.7.dist-info/METADATA").decode()
    assert "\nVersion: 9.8.7\n" in meta
    assert "License: MIT" in meta
