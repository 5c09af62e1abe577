"""docs/findings.md from the scorecard, regenerated when what it depends on changes.

The page is :meth:`Scorecard.markdown` of the full scorecard on the shipped rig; beside it,
``docs/findings.json`` holds that scorecard and the key it was made under: :func:`cache_key`,
a digest of the rig parameters, the catalogue files, every source file of
the package and the numpy / scipy versions. The docs build (``docs/conf.py``) calls
:func:`ensure_page`: the page is rendered from the JSON when the key matches, else the
scorecard runs again (a few minutes) and both files are rewritten. ``mpc-muscle thesis
--findings`` forces it.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from .._io import atomic_write_text
from ..catalog import package_models_dir
from .context import params_digest
from .scorecard import Scorecard, scorecard

__all__ = ["PAGE", "cache_key", "ensure_page"]

#: the page and its scorecard, relative to the docs folder
PAGE = ("findings.md", "findings.json")


def cache_key(versions: bool = True) -> str:
    """Digest of what the page depends on (module docstring).

    ``versions=False`` leaves the numerical libraries' versions out: the part of the key a
    commit decides (tests/test_thesis_scorecard.py holds the committed page to it).
    """
    import numpy
    import scipy

    h = hashlib.sha256()
    h.update(params_digest(None).encode())
    # not the package version: it comes from git (a tag, or the commits since one) and changes
    # with every commit; the sources below are what decides the numbers
    # every source of the package (the rig's physics, the controllers, the identification ...
    # all shape the numbers), the catalogue, and the numerical libraries' versions
    package = Path(__file__).resolve().parents[1]
    files = [*sorted(package.rglob("*.py")), *sorted((package_models_dir() or package)
                                                     .glob("*.toml"))]
    for f in files:
        h.update(str(f.relative_to(f.parents[1])).encode())
        h.update(f.read_bytes())
    if versions:
        h.update(f"numpy {numpy.__version__} scipy {scipy.__version__}".encode())
    return h.hexdigest()[:16]


def ensure_page(docs: str | Path, *, force: bool = False, jobs: int = 1) -> tuple[Path, bool]:
    """Write ``docs/findings.md`` (and ``findings.json``) if stale; return (page, regenerated).

    Parameters
    ----------
    docs : path
        The docs folder.
    force : bool
        Run the scorecard even when the key matches.
    jobs : int
        Worker processes for the scorecard.
    """
    folder = Path(docs)
    page, data = folder / PAGE[0], folder / PAGE[1]
    key = cache_key()
    card = None
    if not force and data.is_file():
        try:
            stored = json.loads(data.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            stored = {}
        if isinstance(stored, dict) and stored.get("key") == key:
            card = Scorecard.from_dict(stored)
    fresh = card is None
    if card is None:
        card = scorecard(quick=False, jobs=jobs)
        card.meta["key"] = key
        card.meta["source_key"] = cache_key(versions=False)
        card.wall_time = 0.0     # the file is reproducible: no run-to-run numbers
        atomic_write_text(data, card.to_json() + "\n")
    text = card.markdown()
    if not page.is_file() or page.read_text(encoding="utf-8") != text:
        atomic_write_text(page, text)
    return page, fresh
