"""The "SPEC section N" that docstrings and pages cite resolves to a section of docs/spec.md.

Provenance: docstrings and CONTRIBUTING.md cited "SPEC section N" while the specification lived
outside the repository, so a reader of the package or its docs could not look one up.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "docs" / "spec.md"

#: "SPEC section 3", "SPEC sections 6, 11", "SPEC sections 11-13", "SPEC 7"; a citation may be
#: broken over lines (with a comment's "#" on the next one)
_CITE = re.compile(r"\bSPEC\s+(?:sections?\s+)?(\d+(?:\s*(?:,|-|\u2013|and|to)\s*\d+)*)")
_SECTION = re.compile(r"^## (\d+)\. ", re.M)


def _numbers(group: str) -> set[int]:
    out: set[int] = set()
    for part in re.split(r"\s*(?:,|and)\s*", group):
        ends = [int(x) for x in re.split(r"\s*(?:-|\u2013|to)\s*", part)]
        out.update(range(ends[0], ends[-1] + 1))
    return out


def _citations() -> list[tuple[str, int]]:
    files = [*sorted((ROOT / "mpc_muscle").rglob("*.py")), ROOT / "CONTRIBUTING.md",
             ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    found = []
    for f in files:
        if f == SPEC:
            continue
        text = re.sub(r"\s*\n\s*(?:#:?\s*)?", " ", f.read_text(encoding="utf-8"))
        for m in _CITE.finditer(text):
            found += [(str(f.relative_to(ROOT)), n) for n in _numbers(m.group(1))]
    return found


def test_the_citation_pattern_reads_every_form():
    text = "SPEC section 3; SPEC sections 6, 11; SPEC sections 11-13; (SPEC 7); SPECS[name]"
    got = [sorted(_numbers(m.group(1))) for m in _CITE.finditer(text)]
    assert got == [[3], [6, 11], [11, 12, 13], [7]]


def test_spec_ships_in_the_docs_and_says_what_it_is():
    first = SPEC.read_text(encoding="utf-8").splitlines()[0]
    assert "the project's specification" in first.lower()
    assert "SPEC section N" in first
    assert SPEC.read_text(encoding="utf-8").count("\n## ") >= 13


def test_every_cited_spec_section_exists_in_docs_spec_md():
    sections = {int(n) for n in _SECTION.findall(SPEC.read_text(encoding="utf-8"))}
    cites = _citations()
    assert len(cites) > 50                               # the package cites it throughout
    missing = sorted({(where, n) for where, n in cites if n not in sections})
    assert not missing, missing


def test_contributing_and_readme_point_to_docs_spec_md():
    for page in ("CONTRIBUTING.md", "README.md"):
        text = (ROOT / page).read_text(encoding="utf-8")
        assert "docs/spec.md" in text, page
    assert "spec" in (ROOT / "docs" / "index.md").read_text(encoding="utf-8").split()
