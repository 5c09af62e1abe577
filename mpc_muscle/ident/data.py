"""Import of rig logs: project runs (in memory or their CSV), plain delimited text logs.

:func:`run_table` gives the columns of a :class:`~mpc_muscle.sim.Run` (duck-typed, so this
layer never imports the simulation) exactly as its saved CSV holds them.

:func:`read_csv_table` reads the columns of a text log: the delimiter is detected (tab,
``;``, ``,``, ``|``, else whitespace; a decimal comma with ``;`` or tab), units come from the
header (``t [ms];u [V];l [mm]``), lines starting with ``#`` or ``%`` are comments, and the rig
settings come from the run's ``.json`` beside the CSV when there is one. :func:`load_csv` gives
the input / output pair for identification; both go through
:meth:`~mpc_muscle.ident.logs.LogTable.to_log`, so units, gaps and NaN are handled as for every
log (:mod:`mpc_muscle.ident.logs`).
"""

from __future__ import annotations

import csv
import functools
import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._io import committed_csv, folder_lock, read_regular
from ..exceptions import IdentificationError
from .logs import ALIASES, CHANNELS, LogTable, read_table, split_header

__all__ = ["INPUT_NAMES", "OUTPUT_NAMES", "TIME_NAMES", "IdentData", "load_csv",
           "read_csv_table", "run_meta", "run_table"]

#: default input, output and time columns of :func:`load_csv`, in order of preference (a
#: voltage before a pressure: in a valve log the pressure is a measured state, not the input)
INPUT_NAMES = ("u", "voltage", "command", "p", "pressure")
OUTPUT_NAMES = ("l", "y", "displacement", "measured")
TIME_NAMES = ALIASES["t"]

_RUN_META = ("load_kg", "valves", "supply_pressure", "mode", "flowmeters")
_DELIMITERS = ("\t", ";", ",", "|")
_DECIMAL_COMMA = re.compile(r"^\s*[+-]?\d*,\d+(?:[eE][+-]?\d+)?\s*$")
_PROBE = 6  # lines (header and data) the delimiter must split alike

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
    return next(csv.reader([line], delimiter=delimiter, skipinitialspace=True))


def _splitter(p: Path, probe: list[str]) -> Callable[[str], list[str]]:
    """Return a splitter for the first delimiter that splits ``probe`` into equal rows > 1."""
    for d in _DELIMITERS:
        counts = {len(r) for r in csv.reader(probe, delimiter=d, skipinitialspace=True)}
        if len(counts) == 1 and counts.pop() > 1:
            return functools.partial(_split_csv, delimiter=d)
    if len({len(_split_ws(s)) for s in probe}) == 1 and len(_split_ws(probe[0])) > 1:
        return _split_ws
    raise IdentificationError(f"log {str(p)!r}: cannot detect the delimiter (tried tab ; , | "
                              "and whitespace on the first lines)")


def _is_numeric(cells: list[str]) -> bool:
    try:
        [float(c.replace(",", ".")) for c in cells if c.strip()]
    except ValueError:
        return False
    return True


def _lines(raw: bytes) -> tuple[list[tuple[int, str]], str | None]:
    """Return ``(data and header lines with their numbers, last comment line)``."""
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    lines: list[tuple[int, str]] = []
    comment: str | None = None
    for i, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith(("#", "%")):
            if not lines:
                comment = s.lstrip("#% ")
            continue
        lines.append((i, line))
    return lines, comment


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
    except FileNotFoundError:
        raise IdentificationError(f"log {str(p)!r}: no such file") from None
    except (OSError, ValueError) as exc:
        raise IdentificationError(f"log {str(p)!r}: cannot be read: {exc}") from None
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

    Raises
    ------
    IdentificationError
        No such file, no header, an undetectable delimiter, rows of unequal length, duplicate
        column names (the message names the file and the line).
    """
    p = Path(path)
    if not p.is_file():
        raise IdentificationError(f"log {str(p)!r}: no such file")
    raw, meta, Ts = _read_with_meta(p)
    lines, comment = _lines(raw)
    if not lines:
        raise IdentificationError(f"log {str(p)!r}: no data")
    split = _splitter(p, [s for _, s in lines[:_PROBE]])
    rows = [split(s) for _, s in lines]
    if _is_numeric(rows[0]) and comment is not None and len(split(comment)) == len(rows[0]):
        rows, lines = [split(comment), *rows], [(0, comment), *lines]  # '# t [s],u [V]' header
    header, body = rows[0], rows[1:]
    if _is_numeric(header):
        raise IdentificationError(f"log {str(p)!r}: line {lines[0][0]} holds no column names "
                                  "(needs a header such as 't [s],u [V],l [mm]')")
    for (no, _), r in zip(lines[1:], body):
        if len(r) != len(header):
            raise IdentificationError(f"log {str(p)!r}: line {no} has {len(r)} fields, the "
                                      f"header {len(header)}")
    comma = any(_DECIMAL_COMMA.match(c) for r in body[:_PROBE] for c in r)  # 0,01;1,5
    table = LogTable(str(p), {}, {}, lines=np.array([no for no, _ in lines[1:]], dtype=np.int64))
    for j, h in enumerate(header):
        name, unit = split_header(h)
        cells = [r[j].replace(",", ".") if comma else r[j] for r in body]
        if not name:
            if not any(c.strip() for c in cells):
                continue  # a trailing delimiter
            name = f"column{j + 1}"
        if table.find(name) is not None:
            raise IdentificationError(f"log {str(p)!r}: duplicate column {name!r}")
        table.headers[name], table.units[name] = h.strip(), unit
        table.values[name], bad = _parse(cells)
        if bad is not None:
            table.unusable[name] = f"is not numeric ({table.where(bad)}: {body[bad][j]!r})"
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
    if not p.is_file():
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
                     columns={n: table.unit_of(n, units) for n in table.headers})
