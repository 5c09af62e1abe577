"""The sweep's results as one tidy CSV: one row per configuration, one column per variable.

Floats are written with ``repr`` (exact round trip), lists as JSON, ``None`` as blank; the file
is written atomically. While a sweep runs, each finished row is also appended to a JSON-lines
file beside it (``<out>.partial.jsonl``, flushed per row), so an interrupted sweep keeps what
it finished; :func:`read_partial` reads it.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .._io import atomic_write_text
from .config import METRIC_COLUMNS, SECTIONS, TOP_LEVEL, parse_literal

__all__ = ["PARTIAL_SUFFIX", "PartialRows", "cell", "columns", "read_csv", "read_partial",
           "to_csv_text", "write_csv"]


def columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """CSV column order: index, configuration columns by section, others, status and metrics."""
    head = ["index"]
    cfg_cols: list[str] = []
    other: list[str] = []
    tail = ["status", *METRIC_COLUMNS, "wall_time", "error"]
    for r in rows:
        for k in r:
            if k in head or k in tail or k in cfg_cols or k in other:
                continue
            (cfg_cols if ("." in k or k in TOP_LEVEL) else other).append(k)
    rank = {s: i for i, s in enumerate(SECTIONS)}
    cfg_cols.sort(key=lambda c: rank.get(c.split(".", 1)[0], len(SECTIONS)))  # stable
    present = {k for r in rows for k in r}
    return [c for c in head + cfg_cols + other + tail if c in present]


def cell(v: Any) -> str:
    """One CSV cell: blank for None, ``repr`` for floats (round trip), JSON for containers."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v)
    if hasattr(v, "item") and not isinstance(v, str):  # numpy scalars
        return cell(v.item())
    return str(v)


def _parse(s: str) -> Any:
    if s == "":
        return None
    if s in ("True", "False"):
        return s == "True"
    return parse_literal(s, "[{", strict=False)


def to_csv_text(rows: Sequence[Mapping[str, Any]]) -> str:
    """Rows as tidy CSV text: one row per configuration, the union of columns (blank = none).

    Floats are written with ``repr`` (exact round trip), lists as JSON, ``None`` as blank.
    """
    cols = columns(rows)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([cell(r.get(c)) for c in cols])
    return buf.getvalue()


def write_csv(path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write :func:`to_csv_text` to ``path`` atomically; returns the path."""
    return atomic_write_text(path, to_csv_text(rows))


def read_csv(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Rows of a CSV written by :func:`write_csv` (blank cells -> ``None``, numbers parsed)."""
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        head = next(reader)
        return [{k: _parse(v) for k, v in zip(head, line, strict=True)} for line in reader if line]


#: the partial file of a sweep writing ``out`` is ``<out>.partial.jsonl``
PARTIAL_SUFFIX = ".partial.jsonl"


class PartialRows:
    """Append finished rows to ``<out>.partial.jsonl`` as they come (one flushed line each).

    ``prior`` rows (those of a resumed sweep) are the file's first lines, written atomically
    before any new row (so a half-written line the killed sweep left is gone).
    """

    def __init__(self, out: str | os.PathLike[str] | None,
                 prior: Sequence[Mapping[str, Any]] = ()) -> None:
        self.path = None if out is None else Path(str(out) + PARTIAL_SUFFIX)
        self._fh: Any = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(self.path, "".join(_line(r) for r in prior))
            self._fh = open(self.path, "a", encoding="utf-8")

    def add(self, row: Mapping[str, Any]) -> None:
        """Record one finished row."""
        if self._fh is not None:
            self._fh.write(_line(row))
            self._fh.flush()

    def close(self, remove: bool) -> None:
        """Close the file; ``remove`` it once the full CSV is written."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
            if remove and self.path is not None:
                try:
                    self.path.unlink()
                except OSError:
                    pass


def _line(row: Mapping[str, Any]) -> str:
    return json.dumps(row, default=_jsonable) + "\n"


def _jsonable(v: Any) -> Any:
    if hasattr(v, "item"):
        return v.item()
    return repr(v)


def read_partial(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Rows of a ``.partial.jsonl`` file left by an interrupted sweep."""
    rows = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            line = line.strip()
            if line:
                try:
                    row = json.loads(line)
                except ValueError:   # the line being written when the sweep was killed
                    break
                if isinstance(row, dict):
                    rows.append(row)
    return rows
