"""Import of rig logs: CSV with named columns, units in the header (``l [mm]``) or given."""

from __future__ import annotations

import csv
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..exceptions import IdentificationError

_UNIT = re.compile(r"^\s*(?P<name>[^\[\(]+?)\s*(?:[\[\(](?P<unit>[^\]\)]*)[\]\)])?\s*$")
INPUT_NAMES = ("u", "p", "voltage", "pressure", "command")
OUTPUT_NAMES = ("l", "y", "displacement")
TIME_NAMES = ("t", "time")


@dataclass(frozen=True)
class IdentData:
    """An identification record: ``u`` [input unit] -> ``y`` [output unit] at ``Ts`` [s]."""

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


def _split(header: str) -> tuple[str, str]:
    m = _UNIT.match(header)
    if not m:
        return header.strip(), ""
    return m.group("name").strip(), (m.group("unit") or "").strip()


def _pick(requested: str | None, defaults: tuple[str, ...], what: str,
          names: tuple[str, ...], lower: list[str]) -> int | None:
    """Return the index of column ``requested`` (case-insensitive) or of the first default.

    ``IdentificationError`` when ``requested`` is not a column; None when no default is one.
    """
    if requested is not None:
        if requested.lower() not in lower:
            raise IdentificationError(f"{what}: column {requested!r} not in {list(names)}")
        return lower.index(requested.lower())
    for d in defaults:
        if d in lower:
            return lower.index(d)
    return None


def _numeric_rows(p: Path, rows: list[list[str]]) -> NDArray[np.float64]:
    """Return the non-empty data rows as a finite float array, shape ``(N, n_columns)``."""
    try:
        data = np.array([[float(v) for v in r] for r in rows if r], dtype=float)
    except ValueError as exc:
        raise IdentificationError(f"{p}: non-numeric value: {exc}") from None
    if not np.all(np.isfinite(data)):
        raise IdentificationError(f"{p}: non-finite values in the data")
    return data


def _time_step(p: Path, t: NDArray[np.float64], Ts: float | None) -> float:
    """Return the uniform step of the time stamps ``t`` [s], checked against a given ``Ts`` [s]."""
    dt = np.diff(t)
    Ts_data = float(f"{float(np.median(dt)):.12g}")  # 0.09999999999999964 -> 0.1
    if Ts_data <= 0 or np.max(np.abs(dt - Ts_data)) > 1e-6 * max(Ts_data, 1.0) + 1e-9:
        raise IdentificationError(f"{p}: time stamps are not uniformly spaced")
    if Ts is not None and abs(Ts - Ts_data) > 1e-9 * Ts:
        raise IdentificationError(f"Ts = {Ts} s disagrees with the time column "
                                  f"({Ts_data:g} s)")
    return Ts_data


def load_csv(path: str | os.PathLike[str], *, input: str | None = None,
             output: str | None = None, time: str | None = None, Ts: float | None = None,
             units: dict[str, str] | None = None) -> IdentData:
    """Read a rig log for identification.

    Parameters
    ----------
    path : path-like
        CSV file with a header row, e.g. ``t [s],u [V],l [mm]``.
    input, output, time : str, optional
        Column names (without the unit). Defaults: the first of ``u, p, voltage, pressure,
        command`` / ``l, y, displacement`` / ``t, time`` present.
    Ts : float, optional
        Sampling period [s]; required when there is no time column, otherwise checked
        against the (uniform) time stamps.
    units : dict, optional
        Units for columns whose header carries none.

    Raises
    ------
    IdentificationError
        Missing columns, non-numeric or non-finite values, non-uniform time stamps.
    """
    p = Path(path)
    if not p.is_file():
        raise IdentificationError(f"path: no such file {str(p)!r}")
    with open(p, newline="") as fh:
        rows = list(csv.reader(fh))
    if len(rows) < 3:
        raise IdentificationError(f"{p}: needs a header and at least 2 data rows")
    names, col_units = zip(*(_split(h) for h in rows[0]))
    lower = [n.lower() for n in names]
    given = dict(units or {})
    iu = _pick(input, INPUT_NAMES, "input", names, lower)
    iy = _pick(output, OUTPUT_NAMES, "output", names, lower)
    it = _pick(time, TIME_NAMES, "time", names, lower)
    if iu is None or iy is None:
        raise IdentificationError(f"{p}: cannot tell input and output columns apart in "
                                  f"{list(names)}; pass input= and output=")
    data = _numeric_rows(p, rows[1:])
    t = data[:, it] if it is not None else None
    if t is not None:
        Ts = _time_step(p, t, Ts)
    if Ts is None or not Ts > 0:
        raise IdentificationError("Ts: give the sampling period [s] (no time column)")

    def unit(i: int) -> str:
        return col_units[i] or given.get(names[i], "")

    return IdentData(u=data[:, iu].copy(), y=data[:, iy].copy(), Ts=float(Ts),
                     input_name=names[iu], output_name=names[iy], input_unit=unit(iu),
                     output_unit=unit(iy), t=t, source=str(p),
                     columns={n: u for n, u in zip(names, col_units)})
