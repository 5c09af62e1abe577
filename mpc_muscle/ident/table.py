"""The shared types of the log readers: channels, units, :class:`LogTable` and :class:`Log`.

Below every reader (the CSV reader and the run table in :mod:`~mpc_muscle.ident.data`, the MAT
reader in :mod:`~mpc_muscle.ident.mat`) and :func:`~mpc_muscle.ident.logs.read_log` above them,
so that the readers import this module and never the module that dispatches to them. The rules
a :class:`LogTable` applies when it becomes a :class:`Log` are those of
:mod:`mpc_muscle.ident.logs` (its module docstring); ``mpc_muscle.ident.logs`` re-exports
every public name here.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import IdentificationError

__all__ = ["ALIASES", "CHANNELS", "UNITS", "Log", "LogTable", "file_error", "split_header",
           "unit_factor"]

#: Canonical channel names and their units.
CHANNELS: dict[str, str] = {
    "command": "V",
    "displacement": "mm",
    "pressure": "MPa",
    "reference": "mm",
    "flow_in": "L/min",
    "flow_out": "L/min",
}

#: Column names (case-insensitive, without unit) read as the time ``t`` and as each channel,
#: in order of preference.
ALIASES: dict[str, tuple[str, ...]] = {
    "t": ("t", "time"),
    "command": ("u", "voltage", "command", "cmd"),
    "displacement": ("l", "y", "displacement", "measured", "disp"),
    "pressure": ("p", "pressure"),
    "reference": ("r", "reference", "ref"),
    "flow_in": ("q_in", "flow_in", "fm1", "qin"),
    "flow_out": ("q_out", "flow_out", "fm2", "qout"),
}

#: Factor from each accepted unit to the canonical one, by canonical unit. Keys are lower case
#: without spaces, micro written ``u`` (``µs``, ``μm`` are accepted too).
UNITS: dict[str, dict[str, float]] = {
    "s": {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0, "h": 3600.0},
    "mm": {"mm": 1.0, "m": 1e3, "cm": 10.0, "um": 1e-3},
    "MPa": {"mpa": 1.0, "kpa": 1e-3, "hpa": 1e-4, "mbar": 1e-4, "bar": 0.1, "pa": 1e-6,
            "psi": 6.894757293168361e-3},
    "L/min": {"l/min": 1.0, "lpm": 1.0, "ml/min": 1e-3, "ml/s": 0.06, "l/s": 60.0,
              "l/h": 1.0 / 60.0, "m^3/s": 6e4, "m3/s": 6e4},
    "V": {"v": 1.0, "mv": 1e-3},
}

#: Canonical units a channel may come in (the first when the log gives none): a command is a
#: valve voltage, or a pressure for the chapter-4 models (p -> l).
_DIMENSIONS: dict[str, tuple[str, ...]] = {"t": ("s",), "command": ("V", "MPa"),
                                           "pressure": ("MPa",), "flow_in": ("L/min",),
                                           "flow_out": ("L/min",)}

_HEADER = re.compile(r"^(?P<name>.*?)\s*[\[(](?P<unit>[^\])]*)[\])]$")

Array = NDArray[np.float64]


def split_header(header: str) -> tuple[str, str]:
    """Return ``(name, unit)`` of a column header: ``"t [ms]"`` -> ``("t", "ms")``.

    The unit is written in ``[]`` or ``()``; ``""`` when there is none. Quotes are dropped.
    """
    h = header.strip().strip("'\"").strip()
    m = _HEADER.match(h)
    if not m or not m.group("name"):
        return h, ""
    return m.group("name").strip(), m.group("unit").strip()


def _dimensions(channel: str) -> tuple[str, ...]:
    return _DIMENSIONS.get(channel) or (CHANNELS[channel],)


def unit_factor(unit: str, channel: str) -> tuple[str, float] | None:
    """Return ``(canonical unit, factor)`` of ``unit`` for ``channel``, None if it is not one.

    ``channel`` is ``"t"`` or a key of :data:`CHANNELS`; an empty ``unit`` is the canonical one.
    """
    dims = _dimensions(channel)
    key = unit.replace(" ", "").replace("µ", "u").replace("μ", "u").replace("³", "^3").lower()
    if not key:
        return dims[0], 1.0
    for dim in dims:
        if key in UNITS[dim]:
            return dim, UNITS[dim][key]
    return None


def _uniform_tolerance(t: Array, Ts: float) -> float:
    """Return the allowed deviation of a time step from ``Ts`` [s] (1e-6 Ts + rounding)."""
    return 1e-6 * Ts + 16.0 * float(np.finfo(float).eps) * float(np.max(np.abs(t), initial=0.0))


def file_error(p: Path, exc: OSError | ValueError) -> IdentificationError:
    """Return the error for a log file that cannot be read, naming the file and the reason."""
    reason = ("no such file" if isinstance(exc, FileNotFoundError) else
              f"cannot be read ({exc})" if isinstance(exc, OSError) else str(exc))
    return IdentificationError(f"log {str(p)!r}: {reason}")


def _some(items: list[str], n: int = 12) -> str:
    """``items`` for a message: the first ``n`` and how many more."""
    more = f" and {len(items) - n} more" if len(items) > n else ""
    return f"{items[:n]}{more}"


def _first_nonfinite(a: Array) -> int | None:
    """Index of the first NaN / inf of a channel that holds values; None if finite or empty."""
    bad = ~np.isfinite(a)
    if not bad.any() or bad.all():
        return None
    return int(np.argmax(bad))


@dataclass(frozen=True)
class Log:
    """A uniformly sampled rig log.

    Attributes
    ----------
    t : ndarray
        Time stamps [s], uniform, ``t[k] = t[0] + k Ts``.
    Ts : float
        Sample period [s].
    channels : dict of str to ndarray
        Signals by canonical name (:data:`CHANNELS`: ``command`` [V], ``displacement`` [mm],
        ``pressure`` [MPa], ``reference`` [mm], ``flow_in`` / ``flow_out`` [L/min]), each the
        length of ``t``; NaN entries are allowed only where a channel was not measured at all.
    units : dict of str to str
        Unit of each channel (the canonical ones after conversion).
    meta : dict
        Rig settings when known: ``load_kg`` [kg], ``valves`` (``"proportional"`` /
        ``"onoff"``), ``supply_pressure`` [MPa], ``mode`` (``"valve"`` / ``"pressure"``),
        ``flowmeters``.
    source : str
        Where the log came from (a path or ``"Run"``), used in error messages.
    columns : dict of str to str
        The column (header, variable) each channel and ``t`` were read from, for messages.
    """

    t: Array
    Ts: float
    channels: dict[str, Array]
    units: dict[str, str] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    columns: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        object.__setattr__(self, "t", t)
        n = t.size
        if n < 2:
            raise IdentificationError(f"log {self.source!r}: needs at least 2 samples, got {n}")
        if not (isinstance(self.Ts, (int, float)) and math.isfinite(self.Ts) and self.Ts > 0):
            raise IdentificationError(f"log {self.source!r}: Ts must be a positive sample "
                                      f"period [s], got {self.Ts!r}")
        dt = np.diff(t)
        off = ~np.isfinite(dt) | (np.abs(dt - self.Ts) > _uniform_tolerance(t, self.Ts))
        if off.any():
            k = int(np.argmax(off))
            raise IdentificationError(
                f"log {self.source!r}: column {self.columns.get('t', 't [s]')!r} is not uniform "
                f"with Ts = {self.Ts:g} s (step {k}: {t[k]!r} -> {t[k + 1]!r}; a gap or "
                "non-uniform time)")
        chans: dict[str, Array] = {}
        for name, values in self.channels.items():
            a = np.asarray(values, dtype=float)
            if a.shape != (n,):
                raise IdentificationError(f"log {self.source!r}: channel {name!r} has shape "
                                          f"{a.shape}, expected ({n},) like t")
            kb = _first_nonfinite(a)
            if kb is not None:
                raise IdentificationError(
                    f"log {self.source!r}: column {self.columns.get(name, name)!r} is not "
                    f"finite at sample {kb} (t = {t[kb]:g} s): {a[kb]!r}")
            chans[name] = a
        object.__setattr__(self, "channels", chans)

    def __len__(self) -> int:
        """Return the number of samples."""
        return int(self.t.size)

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` [s]."""
        return float(self.t[-1] - self.t[0])

    def channel(self, name: str) -> Array:
        """Return channel ``name``, checked finite.

        Raises
        ------
        ValueError
            The log has no such channel, or it holds NaN / inf (the message names both).
        """
        if name not in self.channels:
            raise IdentificationError(f"log {self.source!r}: no channel {name!r} (has "
                                      f"{sorted(self.channels)})")
        a = self.channels[name]
        bad = ~np.isfinite(a)
        if bad.any():
            k = int(np.argmax(bad))
            raise IdentificationError(
                f"log {self.source!r}: column {self.columns.get(name, name)!r} "
                f"[{self.units.get(name, '')}] is not finite at sample {k} (t = {self.t[k]:g} s)")
        return a

    def require(self, n_min: int, purpose: str) -> None:
        """Raise unless the log has at least ``n_min`` samples, naming the log and ``purpose``.

        Raises
        ------
        IdentificationError
            ``len(self) < n_min`` (e.g. too short for the model orders asked).
        """
        if len(self) < n_min:
            raise IdentificationError(f"log {self.source!r}: too short for {purpose}: "
                                      f"{len(self)} samples, needs at least {n_min}")


@dataclass
class LogTable:
    """The named columns of a log before they are mapped onto channels.

    Attributes
    ----------
    source : str
        Where the columns come from (a path), used in error messages.
    headers : dict of str to str
        Column name (without unit) -> the header as written, for every column, in order.
    values : dict of str to ndarray
        The numeric columns, all of one length ``N`` (NaN where a cell is empty).
    units : dict of str to str
        Unit written beside each column (``""`` when none).
    unusable : dict of str to str
        Columns that cannot be channels, with the reason (``"is not numeric (line 5: 'x')"``).
    meta : dict
        Rig settings recorded beside the data (see :attr:`Log.meta`).
    Ts : float or None
        Sample period recorded beside the data [s] (a run's JSON, a MAT variable ``Ts``).
    lines : ndarray of int or None
        File line of each sample (text files), for error messages.
    """

    source: str
    headers: dict[str, str]
    values: dict[str, Array]
    units: dict[str, str] = field(default_factory=dict)
    unusable: dict[str, str] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    Ts: float | None = None
    lines: NDArray[np.int64] | None = None

    def _err(self, message: str) -> IdentificationError:
        return IdentificationError(f"log {self.source!r}: {message}")

    def where(self, k: int) -> str:
        """Describe sample ``k`` for a message: its file line, else its index."""
        return f"line {int(self.lines[k])}" if self.lines is not None else f"sample {k}"

    def find(self, column: str) -> str | None:
        """Return the name of ``column`` (a name or a full header, case-insensitive), or None."""
        key = column.strip().lower()
        for name, header in self.headers.items():
            if key in (name.lower(), header.strip().lower()):
                return name
        return None

    def _usable(self, name: str) -> str:
        if name in self.unusable:
            raise self._err(f"column {self.headers[name]!r} {self.unusable[name]}")
        return name

    def resolve(self, channels: dict[str, str | None] | None = None) -> dict[str, str]:
        """Map ``t`` and the channels onto column names.

        ``channels`` gives a column for a channel (or None: do not read it); the others take
        the first column named like one of their :data:`ALIASES`.
        """
        given = dict(channels or {})
        unknown = sorted(set(given) - set(ALIASES))
        if unknown:
            raise self._err(f"channels: unknown channel(s) {unknown}; choose from "
                            f"{list(ALIASES)}")
        out: dict[str, str] = {}
        for ch, col in given.items():
            if col is None:
                continue
            name = self.find(col)
            if name is None:
                raise self._err(f"no column {col!r} for channel {ch!r} (columns: "
                                f"{list(self.headers.values())})")
            out[ch] = self._usable(name)
        for ch, aliases in ALIASES.items():
            if ch in given:
                continue
            for alias in aliases:
                name = self.find(alias)
                if name is not None and name not in out.values():
                    out[ch] = self._usable(name)
                    break
        return out

    def unit_of(self, name: str, units: dict[str, str] | None = None) -> str:
        """Return the unit of ``name``: as written beside it, else from ``units``, else ``""``."""
        given = {k.lower(): v for k, v in (units or {}).items()}
        return self.units.get(name, "") or given.get(name.lower(), "")

    def column(self, name: str, channel: str,
               units: dict[str, str] | None = None) -> tuple[Array, str]:
        """Return column ``name`` in the canonical unit of ``channel``: ``(values, unit)``.

        Raises
        ------
        IdentificationError
            The column's unit is not one of :data:`UNITS` for the channel.
        """
        unit = self.unit_of(name, units)
        conv = unit_factor(unit, channel)
        if conv is None:
            known = sorted({u for d in _dimensions(channel) for u in UNITS[d]})
            raise self._err(f"column {self.headers[name]!r}: unknown unit {unit!r} for "
                            f"{channel} (known: {', '.join(known)})")
        return self.values[name] * conv[1], conv[0]

    def _time(self, name: str | None, Ts: float | None,
              units: dict[str, str] | None) -> tuple[Array, float]:
        """Return ``(t [s], Ts [s])`` from column ``name`` (uniform) or from ``Ts``."""
        n = len(next(iter(self.values.values()))) if self.values else 0
        if n < 2:
            raise self._err(f"needs at least 2 samples, got {n}")
        hint = Ts if Ts is not None else self.Ts
        if hint is not None and not (isinstance(hint, (int, float)) and hint > 0
                                     and math.isfinite(hint)):
            raise self._err(f"Ts must be a positive sample period [s], got {hint!r}")
        if name is None:
            if hint is None:
                raise self._err("no time column (t, time): give Ts= [s]")
            return np.asarray(np.arange(n) * float(hint), dtype=np.float64), float(hint)
        t, header = self.column(name, "t", units)[0], self.headers[name]
        bad = ~np.isfinite(t)
        if bad.any():
            raise self._err(f"column {header!r} is empty or not finite at "
                            f"{self.where(int(np.argmax(bad)))} (a gap in the time stamps)")
        dt = np.diff(t)
        Ts_data = float(f"{float(np.median(dt)):.12g}")  # 0.09999999999999964 -> 0.1
        if not Ts_data > 0:
            raise self._err(f"column {header!r}: time does not increase")
        off = np.abs(dt - Ts_data) > _uniform_tolerance(t, Ts_data)
        if off.any():
            k = int(np.argmax(off))
            m = dt[k] / Ts_data
            what = (f"a gap ({round(m) - 1} missing sample(s))"
                    if m > 1.5 and abs(m - round(m)) < 0.05 else "non-uniform time")
            raise self._err(f"column {header!r}: {what} between {self.where(k)} and "
                            f"{self.where(k + 1)} ({t[k]:.9g} s -> {t[k + 1]:.9g} s, Ts = "
                            f"{Ts_data:g} s)")
        Ts_data = float(f"{(t[-1] - t[0]) / (t.size - 1):.12g}")  # uniform: the mean step
        if hint is not None and abs(hint - Ts_data) > 1e-6 * Ts_data:
            src = "Ts" if Ts is not None else "the recorded Ts"
            raise self._err(f"{src} = {hint:g} s disagrees with column {header!r} "
                            f"({Ts_data:g} s)")
        return t, float(hint) if hint is not None else Ts_data

    def to_log(self, channels: dict[str, str | None] | None = None, Ts: float | None = None,
               units: dict[str, str] | None = None) -> Log:
        """Map, convert and check the columns (module rules); return the :class:`Log`.

        Parameters
        ----------
        channels : dict, optional
            Channel (or ``"t"``) -> column name; None leaves a channel out.
        Ts : float, optional
            Sample period [s]: required without a time column, checked against one.
        units : dict, optional
            Column name -> unit, for columns whose header carries none.
        """
        cols = self.resolve(channels)
        columns = {ch: self.headers[n] for ch, n in cols.items()}
        t, Ts_ = self._time(cols.pop("t", None), Ts, units)
        chans: dict[str, Array] = {}
        chan_units: dict[str, str] = {}
        for ch, name in cols.items():
            a, unit = self.column(name, ch, units)
            if not np.isfinite(a).any():
                if channels and channels.get(ch):
                    raise self._err(f"column {self.headers[name]!r} holds no value")
                continue  # not measured in this log
            k = _first_nonfinite(a)
            if k is not None:
                raise self._err(f"column {self.headers[name]!r} is empty or not finite at "
                                f"{self.where(k)} (t = {t[k]:g} s): {a[k]!r}")
            chans[ch], chan_units[ch] = a, unit
        if not chans and channels is None:    # nothing asked for and nothing found
            raise self._err(f"no channel: no column with values is named like one "
                            f"({', '.join(a[0] for a in list(ALIASES.values())[1:])} ...) in "
                            f"{_some(list(self.headers.values()))}; name them with channels=")
        return Log(t=t, Ts=Ts_, channels=chans, units=chan_units, meta=dict(self.meta),
                   source=self.source,
                   columns={k: v for k, v in columns.items() if k == "t" or k in chans})
