"""Import of rig logs: project runs (in memory or their CSV), plain delimited text logs.

:func:`run_table` gives the columns of a :class:`~mpc_muscle.sim.Run` (duck-typed, so this
layer never imports the simulation) exactly as its saved CSV holds them.

:func:`read_csv_table` reads the columns of a text log: the delimiter is detected (tab,
``;``, ``,``, ``|``, else whitespace; a decimal comma with ``;`` or tab), units come from the
header (``t [ms];u [V];l [mm]``), lines starting with ``#`` or ``%`` are comments, and the rig
settings come from the leading ``# load_kg = 3.5`` lines (:mod:`~mpc_muscle.ident.header`) and
from the run's ``.json`` beside the CSV when there is one (the CSV read is the
one that JSON commits, see :func:`mpc_muscle._io.save_pair`). The text may be UTF-8, Latin-1,
UTF-16 or UTF-32 (Excel's "Unicode text"); only regular files are read (a FIFO or a device is
refused, never waited on), in time and memory linear in the file's size. :func:`load_csv` gives
the input / output pair for identification; both go through
:meth:`~mpc_muscle.ident.logs.LogTable.to_log`, so units, gaps and NaN are handled as for every
log (:mod:`mpc_muscle.ident.logs`).
"""

from __future__ import annotations

import csv
import functools
import itertools
import json
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._io import committed_csv, folder_lock, read_regular
from ..exceptions import IdentificationError
from .header import merge_header
from .table import ALIASES, CHANNELS, LogTable, file_error, split_header

__all__ = ["INPUT_NAMES", "OUTPUT_NAMES", "TIME_NAMES", "IdentData", "load_csv",
           "read_csv_table", "read_table", "run_meta", "run_table"]

#: default input, output and time columns of :func:`load_csv`, in order of preference (a
#: voltage before a pressure: in a valve log the pressure is a measured state, not the input)
INPUT_NAMES = ("u", "voltage", "command", "p", "pressure")
OUTPUT_NAMES = ("l", "y", "displacement", "measured")
TIME_NAMES = ALIASES["t"]

_RUN_META = ("load_kg", "valves", "supply_pressure", "mode", "flowmeters")
_DELIMITERS = ("\t", ";", ",", "|")
_DECIMAL_COMMA = re.compile(r"^\s*[+-]?\d*,\d+(?:[eE][+-]?\d+)?\s*$")
_PROBE = 6  # lines (header and data) the delimiter must split alike
_BLOCK = 4096  # rows converted to floats at a time

Array = NDArray[np.float64]


@dataclass(frozen=True)
class IdentData:
    """An identification record: ``u`` [input unit] -> ``y`` [output unit] at ``Ts`` [s].

    ``t`` is the time column in seconds (None when the log has none); ``columns`` holds every
    column of the file with its unit as written; the units of ``u`` and ``y`` are the canonical
    ones after conversion (``V`` or ``MPa``, ``mm``).
    """

    u: NDArray[np.float64]
    y: NDArray[np.float64]
    Ts: float
    input_name: str
    output_name: str
    input_unit: str
    output_unit: str
    t: NDArray[np.float64] | None = None
    source: str = ""
    columns: dict[str, str] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)   # rig settings, as Log.meta


def _split_ws(line: str) -> list[str]:
    """Split on whitespace, keeping a unit token with its name (``t [s] u [V]``)."""
    out: list[str] = []
    for tok in line.split():
        if out and tok[0] in "[(" and not out[-1].endswith(("]", ")")):
            out[-1] += " " + tok
        else:
            out.append(tok)
    return out


def _split_csv(line: str, delimiter: str) -> list[str]:
    if '"' not in line:   # what csv.reader gives without quotes, several times faster
        cells = line.split(delimiter)
        return [c.lstrip(" ") for c in cells] if " " in line else cells
    return next(csv.reader([line], delimiter=delimiter, skipinitialspace=True))


def _splitter(p: Path, probe: list[tuple[int, str]]) -> Callable[[str], list[str]]:
    """Return a splitter for the first delimiter that splits ``probe`` into equal rows > 1."""
    lines = [s for _, s in probe]
    for d in _DELIMITERS:
        counts = {len(_split(p, no, s, functools.partial(_split_csv, delimiter=d)))
                  for no, s in probe}
        if len(counts) == 1 and counts.pop() > 1:
            return functools.partial(_split_csv, delimiter=d)
    if len({len(_split_ws(s)) for s in lines}) == 1 and len(_split_ws(lines[0])) > 1:
        return _split_ws
    raise IdentificationError(f"log {str(p)!r}: cannot detect the delimiter (tried tab ; , | "
                              "and whitespace on the first lines)")


def _split(p: Path, no: int, line: str, split: Callable[[str], list[str]]) -> list[str]:
    """``split(line)``; a ``csv.Error`` (a quoted field above csv's limit) names file and line."""
    try:
        return split(line)
    except csv.Error as exc:
        raise IdentificationError(f"log {str(p)!r}: line {no}: cannot split its fields ({exc}; "
                                  f"csv reads fields of up to {csv.field_size_limit()} "
                                  "characters)") from None


def _is_numeric(cells: list[str]) -> bool:
    try:
        [float(c.replace(",", ".")) for c in cells if c.strip()]
    except ValueError:
        return False
    return True


#: byte-order marks and the codec that reads them (UTF-32 before UTF-16: FF FE 00 00)
_BOMS = ((b"\xff\xfe\x00\x00", "utf-32"), (b"\x00\x00\xfe\xff", "utf-32"),
         (b"\xef\xbb\xbf", "utf-8-sig"), (b"\xff\xfe", "utf-16"), (b"\xfe\xff", "utf-16"))


def _decode(p: Path, raw: bytes) -> str:
    """Return the text of a log file.

    UTF-8, UTF-16 / UTF-32 (by their BOM, or UTF-16 by its NUL bytes), else Latin-1; a file
    with other NUL bytes is refused as not text.
    """
    enc = next((e for bom, e in _BOMS if raw.startswith(bom)), None)
    head = raw[:4096]
    if enc is None and b"\x00" in head:
        half = max(len(head) // 2, 1)
        odd, even = head[1::2].count(0) / half, head[0::2].count(0) / half
        if odd > 0.3 and even < 0.02:           # ASCII in UTF-16: every second byte is 0
            enc = "utf-16-le"
        elif even > 0.3 and odd < 0.02:
            enc = "utf-16-be"
        else:
            raise IdentificationError(f"log {str(p)!r}: is not a text log (NUL bytes: binary "
                                      "data, e.g. an image or a spreadsheet)")
    try:
        return raw.decode(enc or "utf-8")
    except UnicodeDecodeError as exc:
        if enc is not None:
            raise IdentificationError(f"log {str(p)!r}: is not valid {enc} text ({exc})") \
                from None
        return raw.decode("latin-1")


def _numbered(text: str) -> Iterator[tuple[int, str]]:
    """Yield ``(line number, line)`` of ``text`` one at a time (no list of every line)."""
    sep = "\n" if "\n" in text or "\r" not in text else "\r"   # old Mac files: CR only
    pos, no, n = 0, 0, len(text)
    while pos < n:
        end = text.find(sep, pos)
        end = n if end < 0 else end
        no += 1
        yield no, text[pos:end].rstrip("\r")
        pos = end + 1


def _content(text: str) -> tuple[list[tuple[int, str]], str | None, Iterator[tuple[int, str]]]:
    """Return the first content lines, the comment line before them and the rest (lazily).

    Content lines are those neither blank nor comments (``#``, ``%``); the first
    ``_PROBE + 1`` are returned as a list, the others come from the iterator.
    """
    lines = _numbered(text)
    rest = ((no, s) for no, s in lines if (st := s.lstrip()) and st[0] not in "#%")
    head: list[tuple[int, str]] = []
    comment: str | None = None
    for no, line in lines:
        st = line.strip()
        if not st:
            continue
        if st.startswith(("#", "%")):
            comment = st.lstrip("#% ") if not head else comment
            continue
        head.append((no, line))
        if len(head) > _PROBE:
            break
    return head, comment, rest


def _parse(cells: list[str]) -> tuple[Array, int | None]:
    """Return the cells as floats (NaN where empty) and the index of the first non-number."""
    try:
        return np.array(cells, dtype=float), None
    except ValueError:
        pass
    out = np.full(len(cells), np.nan)
    first: int | None = None
    for k, c in enumerate(cells):
        if c.strip():
            try:
                out[k] = float(c)
            except ValueError:
                first = k if first is None else first
    return out, first


class _Columns:
    """The numeric columns of a text log, filled a block of rows at a time.

    Memory: one float per cell (the strings of at most ``_BLOCK`` rows alive at once) and a
    line number per row; no list of every line or cell.
    """

    def __init__(self, n_cols: int, capacity: int, comma: bool) -> None:
        self.comma = comma                              # decimal comma: 0,01 -> 0.01
        self.values = np.empty((n_cols, capacity))
        self.lines = np.empty(capacity, dtype=np.int64)
        self.n = 0
        self.bad: dict[int, tuple[int, str]] = {}      # column -> (row, cell) first non-number
        self.filled = np.zeros(n_cols, dtype=bool)     # column has a non-blank cell
        self.block: list[list[str]] = []

    def add(self, no: int, cells: list[str]) -> None:
        self.lines[self.n + len(self.block)] = no
        self.block.append(cells)
        if len(self.block) == _BLOCK:
            self.flush()

    def flush(self) -> None:
        rows, k0 = self.block, self.n
        k1 = k0 + len(rows)
        for j in range(self.values.shape[0]):
            if j in self.bad:                 # not numeric: its values are never used
                self.values[j, k0:k1] = np.nan
                continue
            col = [r[j].replace(",", ".") for r in rows] if self.comma else [r[j] for r in rows]
            self.values[j, k0:k1], bad = _parse(col)
            if bad is not None:
                self.bad[j] = (k0 + bad, rows[bad][j])
            if not self.filled[j]:
                self.filled[j] = any(c.strip() for c in col)
        self.n = k1
        self.block = []


def _read_with_meta(p: Path) -> tuple[bytes, dict[str, object], float | None]:
    """Return the bytes of ``p`` and the rig settings and Ts of the run JSON beside it.

    With a run's JSON beside ``p``, the CSV read is the one that JSON commits (``_io``: a save
    killed after its commit point left it under its staged name); a CSV that is not it is
    refused.
    """
    j = p.with_suffix(".json")
    try:
        with folder_lock(p.parent, exclusive=False):
            if not j.is_file():
                return read_regular(p), {}, None
            try:
                meta = json.loads(j.read_bytes())
            except (OSError, ValueError) as exc:
                raise IdentificationError(f"log {str(p)!r}: {j.name} beside it is not JSON "
                                          f"({exc})") from None
            if not isinstance(meta, dict):
                return read_regular(p), {}, None
            digest = meta.get("csv_sha256")
            raw = committed_csv(p, digest if isinstance(digest, str) else None)
    except IdentificationError:
        raise
    except (OSError, ValueError) as exc:        # missing, unreadable, not a regular file
        raise file_error(p, exc) from None
    if raw is None:
        raise IdentificationError(f"log {str(p)!r} is not the CSV {j.name} was written with "
                                  f"(run {meta.get('run_id', '?')}): files of different runs "
                                  "or a CSV changed after the save")
    return (raw, *run_meta(meta.get("config", meta)))


def run_meta(config: Any) -> tuple[dict[str, Any], float | None]:
    """Return ``(rig settings, Ts [s])`` of a run's ``config`` (``config["plant"]``)."""
    config = config if isinstance(config, dict) else {}
    plant = config.get("plant")
    plant = plant if isinstance(plant, dict) else config
    Ts = config.get("Ts")
    return ({k: plant[k] for k in _RUN_META if k in plant},
            float(Ts) if isinstance(Ts, (int, float)) and not isinstance(Ts, bool) else None)


def run_table(run: Any) -> LogTable:
    """Return the columns of a project run (duck-typed: ``t``, ``command``, ``measured``).

    The attributes ``t``, ``reference``, ``measured``, ``command`` and ``pressure`` become
    the columns a saved run's CSV has (same names and units), ``config`` the meta and Ts.
    """
    names = [("t", "t [s]", "s"), ("reference", "reference [mm]", "mm"),
             ("measured", "measured [mm]", "mm"), ("command", "command [V]", "V"),
             ("pressure", "pressure [MPa]", "MPa")]
    values: dict[str, Array] = {}
    for attr, _, _ in names:
        v = getattr(run, attr, None)
        if v is not None:
            values[attr] = np.asarray(v, dtype=float).ravel()
    sizes = {a.size for a in values.values()}
    if len(sizes) > 1:
        raise IdentificationError(f"log 'Run': signals of different lengths {sorted(sizes)}")
    meta, Ts = run_meta(getattr(run, "config", None))
    return LogTable("Run", {n: h for n, h, _ in names if n in values}, values,
                    units={n: u for n, _, u in names if n in values}, meta=meta, Ts=Ts)


def read_csv_table(path: str | os.PathLike[str]) -> LogTable:
    """Read the columns of a delimited text log (module docstring).

    Time and memory are linear in the file's size: one float per cell and a line number per
    row are kept, never every line or cell as a string.

    Raises
    ------
    IdentificationError
        No such file, not a regular file, not text, no header, an undetectable delimiter, a
        field csv cannot split, rows of unequal length, duplicate column names (the message
        names the file and the line).
    """
    p = Path(path)
    raw, meta, Ts = _read_with_meta(p)
    text = _decode(p, raw)
    del raw                                      # the text is all that is needed now
    meta, Ts = merge_header(text, str(p), meta, Ts)   # '# load_kg = 3.5' (ident.header)
    head, comment, rest = _content(text)
    if not head:
        raise IdentificationError(f"log {str(p)!r}: no data")
    split = _splitter(p, head[:_PROBE])
    first = _split(p, head[0][0], head[0][1], split)
    if _is_numeric(first) and comment is not None and len(split(comment)) == len(first):
        header, body_head = split(comment), head           # '# t [s],u [V]' header
    else:
        header, body_head = first, head[1:]
        if _is_numeric(header):
            raise IdentificationError(f"log {str(p)!r}: line {head[0][0]} holds no column names "
                                      "(needs a header such as 't [s],u [V],l [mm]')")
    probe = [_split(p, no, s, split) for no, s in body_head[:_PROBE]]
    comma = any(_DECIMAL_COMMA.match(c) for r in probe for c in r)  # 0,01;1,5
    # rows <= lines, and each row holds at least len(header) characters
    cap = min(text.count("\n") + text.count("\r") + 1, len(text) // len(header) + 1)
    cols, width, no = _Columns(len(header), cap, comma), len(header), 0
    try:
        for no, line in itertools.chain(body_head, rest):
            r = split(line)
            if len(r) != width:
                raise IdentificationError(f"log {str(p)!r}: line {no} has {len(r)} fields, "
                                          f"the header {width}")
            cols.add(no, r)
    except csv.Error:
        _split(p, no, line, split)            # raises, naming the line
    cols.flush()
    del text
    table = LogTable(str(p), {}, {}, lines=cols.lines[:cols.n])
    seen: set[str] = set()                      # names and headers, lower case: O(1) lookups
    for j, h in enumerate(header):
        name, unit = split_header(h)
        if not name:
            if not cols.filled[j]:
                continue  # a trailing delimiter
            name = f"column{j + 1}"
        if name.lower() in seen:
            raise IdentificationError(f"log {str(p)!r}: duplicate column {name!r}")
        seen.update((name.lower(), h.strip().lower()))
        table.headers[name], table.units[name] = h.strip(), unit
        table.values[name] = cols.values[j, :cols.n]
        if j in cols.bad:
            k, cell = cols.bad[j]
            table.unusable[name] = f"is not numeric ({table.where(k)}: {cell!r})"
    table.meta, table.Ts = meta, Ts
    return table


def _pick(table: LogTable, requested: str | None, defaults: tuple[str, ...],
          what: str) -> str | None:
    """Return column ``requested`` (case-insensitive), or the first default present."""
    if requested is not None:
        name = table.find(requested)
        if name is None:
            raise IdentificationError(f"{what}: column {requested!r} not in "
                                      f"{list(table.headers)} of log {table.source!r}")
        return name
    for d in defaults:
        name = table.find(d)
        if name is not None:
            return name
    return None


def read_table(source: str | os.PathLike[str]) -> LogTable:
    """Read the columns of a log file (no mapping onto channels yet).

    ``.mat`` files go to :func:`mpc_muscle.ident.mat.read_mat_table`; anything else is read as
    a delimited text file by :func:`read_csv_table` (a project run's
    CSV, with the rig settings of its ``.json`` beside it; a run's stem or ``.json`` name the
    CSV too).
    """
    from .mat import read_mat_table  # h5py and the MAT parser load for a .mat file only

    p = Path(source)
    if p.suffix.lower() == ".mat":
        return read_mat_table(p)
    if p.suffix == ".json":
        p = p.with_suffix(".csv")
    elif not p.exists() and (p.with_name(p.name + ".csv").is_file()
                             or p.with_name(p.name + ".json").is_file()):
        p = p.with_name(p.name + ".csv")      # a run's stem, as Run.save takes it
    return read_csv_table(p)


def load_csv(path: str | os.PathLike[str], *, input: str | None = None,
             output: str | None = None, time: str | None = None, Ts: float | None = None,
             units: dict[str, str] | None = None) -> IdentData:
    """Read a rig log for identification.

    Parameters
    ----------
    path : path-like
        Text log with a header row, e.g. ``t [s],u [V],l [mm]`` or ``t [ms];u [V];l [mm]``,
        a project run's CSV (input ``command``, output ``measured``), or a MAT file
        (:func:`~mpc_muscle.ident.mat.load_mat`). Columns other than time, input and output
        are ignored, numeric or not.
    input, output, time : str, optional
        Column names (without the unit). Defaults: the first of ``u, voltage, command, p,
        pressure`` / ``l, y, displacement, measured`` / ``t, time`` present.
    Ts : float, optional
        Sampling period [s]; required when there is no time column, otherwise checked
        against the (uniform) time stamps.
    units : dict, optional
        Units for columns whose header carries none (default: V or MPa, mm, s).

    Returns
    -------
    IdentData
        ``u`` in V (MPa for a pressure input), ``y`` in mm, ``t`` in s: the header's units
        are converted (``t [ms]``, ``l [m]``, ``p [kPa]``).

    Raises
    ------
    IdentificationError
        Missing columns, unknown units, non-numeric or non-finite values, gaps or non-uniform
        time stamps (the message names the log and the column).
    """
    p = Path(path)
    if not p.exists():
        raise IdentificationError(f"path: no such file {str(p)!r}")
    table = read_table(p)
    iu = _pick(table, input, INPUT_NAMES, "input")
    iy = _pick(table, output, OUTPUT_NAMES, "output")
    if iu is None or iy is None or iu == iy:
        raise IdentificationError(f"log {table.source!r}: cannot tell input and output "
                                  f"columns apart in {list(table.headers)}; pass input= and "
                                  "output=")
    if time is not None:
        _pick(table, time, TIME_NAMES, "time")
    in_ch = "pressure" if iu.lower() in ALIASES["pressure"] else "command"
    chans: dict[str, str | None] = {ch: None for ch in CHANNELS}
    chans.update({in_ch: iu, "displacement": iy})
    if time is not None:
        chans["t"] = time
    log = table.to_log(chans, Ts, units)
    return IdentData(u=log.channels[in_ch].copy(), y=log.channels["displacement"].copy(),
                     Ts=float(log.Ts), input_name=iu, output_name=iy,
                     input_unit=log.units[in_ch], output_unit=log.units["displacement"],
                     t=log.t if "t" in log.columns else None, source=table.source,
                     columns={n: table.unit_of(n, units) for n in table.headers},
                     meta=dict(log.meta))
