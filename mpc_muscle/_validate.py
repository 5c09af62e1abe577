"""Small input-validation helpers shared by the public entry points.

Every message names the parameter, its unit and the allowed range, so that a control engineer
sees at once which argument is wrong.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

T = TypeVar("T")


def finite_float(name: str, value: Any, unit: str = "-", *, lo: float = -math.inf,
                 hi: float = math.inf, lo_open: bool = False, hi_open: bool = False) -> float:
    """Return ``value`` as a float, raising ``ValueError`` unless it is finite and in range.

    Parameters
    ----------
    name : str
        Parameter name used in the message.
    value : Any
        Value to check.
    unit : str
        Unit shown in the message, e.g. ``"s"`` or ``"mm"``.
    lo, hi : float
        Allowed range; ``lo_open`` / ``hi_open`` exclude the end points.
    """
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number [{unit}], got {value!r}") from None
    lo_ok = x > lo if lo_open else x >= lo
    hi_ok = x < hi if hi_open else x <= hi
    if not math.isfinite(x) or not (lo_ok and hi_ok):
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{name} must be finite and in {lb}{lo:g}, {hi:g}{rb} [{unit}], "
                         f"got {value!r}")
    return x


def within(name: str, value: Any, unit: str, lo: float, hi: float, why: str, *,
           slip: str | None = None) -> float:
    """Return ``value`` as a float in [lo, hi] [unit]; ``ValueError`` stating the range and why.

    The message reads ``"{name} [{unit}] must be within {lo} .. {hi} {unit} ({why}): got
    {value}"``;
    with ``slip`` (e.g. ``"grams"``), a value above the range that would fit it read in
    thousandths of ``unit`` adds ``" - grams?"``: the likely unit slip.
    """
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        x = math.nan
    if isinstance(value, bool) or not math.isfinite(x) or not lo <= x <= hi:
        shown = f"{x:g}" if math.isfinite(x) and not isinstance(value, bool) else repr(value)
        hint = (f" - {slip}?" if slip and math.isfinite(x) and x > hi
                and lo <= x / 1000.0 <= hi else "")
        raise ValueError(f"{name} [{unit}] must be within {lo:.4g} .. {hi:.4g} {unit} ({why}): got "
                         f"{shown}{hint}")
    return x


#: simulated time above which the command line warns [s]: more than an hour of simulated time
#: is most often a duration meant in milliseconds
LONG_DURATION = 3600.0


def long_duration(duration: float, Ts: float) -> str | None:
    """Return the warning for a ``duration`` [s] above :data:`LONG_DURATION` at ``Ts`` [s].

    None when it is an hour or less. The text names the duration, the number of steps it
    takes at ``Ts`` and the likely slip (milliseconds).
    """
    if not duration > LONG_DURATION:
        return None
    steps = round(duration / Ts)
    return (f"duration {duration:g} s is more than an hour of simulated time ({steps:,} steps "
            f"at Ts = {Ts:g} s) - milliseconds?")


#: the characters of a name that becomes a file name: ASCII letters and digits, then also
#: ``_``, ``-`` and ``.``; no separators (a name never leaves its folder), no spaces
_FILE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
#: the longest name [characters] (with a suffix such as ``-compare.png`` well within the
#: 255 bytes of a file name)
FILE_NAME_MAX = 100
#: names Windows reserves for devices, in any case and with any suffix
_RESERVED = frozenset({"con", "prn", "aux", "nul", *(f"com{i}" for i in range(1, 10)),
                       *(f"lpt{i}" for i in range(1, 10))})


def file_name(name: Any, what: str = "name") -> str:
    """Return ``name`` if it is safe as the stem of the files a command writes in its folder.

    The one rule of every verb that writes files named after the user (``identify --name``,
    ``simulate --name``, ``export --name`` under its C identifier rule): ASCII letters,
    digits, ``_``, ``-`` and ``.``, starting with a letter or digit, not ending with ``.``,
    at most :data:`FILE_NAME_MAX` characters, not a device name (``CON``, ``NUL`` ...). So a
    name never leaves the output folder (``../../x``, ``/x``), never hides (``.x``) and
    reads back from every file format (a non-ASCII name broke the catalogue's TOML).
    ``ValueError`` naming ``what`` otherwise.
    """
    ok = (isinstance(name, str) and len(name) <= FILE_NAME_MAX
          and _FILE_NAME.fullmatch(name) is not None and not name.endswith(".")
          and name.split(".", 1)[0].lower() not in _RESERVED)
    if not ok:
        shown = repr(name) if not isinstance(name, str) or len(name) <= 60 else \
            repr(name[:60]) + f"... ({len(name)} characters)"
        raise ValueError(f"{what} must be a file name of ASCII letters, digits, '_', '-' and "
                         f"'.', starting with a letter or digit, at most {FILE_NAME_MAX} "
                         f"characters (no folders: give those with --out), got {shown}")
    return cast("str", name)


def close_names(name: str, names: list[str], n: int = 3) -> list[str]:
    """Return up to ``n`` of ``names`` close to the unknown ``name`` (for "did you mean").

    :class:`difflib.SequenceMatcher` ratio >= 0.6, in any case, against each whole name and
    against its first ``len(name)`` characters (``tabel_5_2`` -> ``table_5_2_pi_vs_mpc``);
    the closest first.
    """
    import difflib

    key = name.lower()
    scored = []
    for cand in names:
        low = cand.lower()
        score = max(difflib.SequenceMatcher(None, key, low).ratio(),
                    difflib.SequenceMatcher(None, key, low[:len(key)]).ratio())
        if score >= 0.6:
            scored.append((-score, cand))
    return [c for _, c in sorted(scored)[:n]]


def one_of(name: str, value: Any, choices: Iterable[T], *,
           error: type[ValueError] = ValueError) -> T:
    """Return ``value`` if it is one of ``choices``; else ``error`` naming them all.

    The one "must be one of" check of the package: the message reads ``"{name} must be one
    of 'a', 'b', 'c', got 'x'"``, with ``"; did you mean 'b'?"`` for a string close to one of
    string ``choices`` (:func:`close_names`). ``error`` is a ``ValueError`` subclass where the
    caller's family wants its own (e.g. ``IdentificationError``).

    Parameters
    ----------
    name : str
        Parameter name used in the message (e.g. ``"method"``, ``"plant kind"``).
    value : Any
        Value to check (compared with ``==``).
    choices : iterable
        The allowed values, in the order the message lists them.
    """
    options = tuple(choices)
    try:
        for c in options:
            if isinstance(c, bool) is isinstance(value, bool) and bool(c == value):
                return c                  # True is not 1 here
    except (TypeError, ValueError):       # e.g. an array compared with a name
        pass
    near = (close_names(value, [c for c in options if isinstance(c, str)], 1)
            if isinstance(value, str) else [])
    hint = f"; did you mean {near[0]!r}?" if near else ""
    raise error(f"{name} must be one of {', '.join(repr(c) for c in options)}, got "
                f"{value!r}{hint}")


def input_bounds(u_min: Any, u_max: Any, unit: str = "V") -> tuple[float, float]:
    """Return finite command bounds ``(u_min, u_max)`` with ``u_min < u_max`` [unit]."""
    lo = finite_float("u_min", u_min, unit)
    hi = finite_float("u_max", u_max, unit)
    if not lo < hi:
        raise ValueError(f"u_min must be < u_max [{unit}], got u_min = {lo:g}, u_max = {hi:g}")
    return lo, hi


#: Physically possible command ranges for inputs that are not valve voltages [unit]: a
#: pressure-input model (thesis G1, Eq. 4.17) takes the gauge pressure of a tap-water supply of
#: at most ~0.3 MPa (1 MPa allowed). Bounds outside are in another unit (typically +-10 V).
PLAUSIBLE_INPUT_RANGE: dict[str, tuple[float, float]] = {"MPa": (-0.1, 1.0)}


def model_input_bounds(model: Any, u_min: Any, u_max: Any) -> tuple[float, float]:
    """:func:`input_bounds` in the unit of ``model``'s input, checked against that unit.

    A model whose input is a pressure [MPa] with the default +-10 bounds (valve voltages [V])
    would be controlled with 10 MPa commands; that is refused with the unit and range named.
    """
    unit: Any = getattr(model, "input_unit", None)   # a unit name such as "V" or "MPa"
    if unit is None:
        unit = getattr(getattr(model, "arx", None), "input_unit", "V")
    lo, hi = input_bounds(u_min, u_max, unit)
    rng = PLAUSIBLE_INPUT_RANGE.get(unit)
    if rng is not None and (lo < rng[0] or hi > rng[1]):
        raise ValueError(f"u_min, u_max must be in the model's input unit [{unit}], within "
                         f"[{rng[0]:g}, {rng[1]:g}] {unit}; got [{lo:g}, {hi:g}] (the default "
                         f"+-10 are valve voltages [V]; give e.g. u_min=0, u_max=0.3 for a "
                         f"pressure-input model)")
    return lo, hi


def positive_float(name: str, value: Any, unit: str = "-") -> float:
    """Return ``value`` as a float, requiring ``0 < value < inf``."""
    return finite_float(name, value, unit, lo=0.0, lo_open=True)


def positive_int(name: str, value: Any, *, minimum: int = 1, maximum: int | None = None) -> int:
    """Return ``value`` as an int, requiring ``minimum <= value (<= maximum)``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    v = int(value)
    if v < minimum or (maximum is not None and v > maximum):
        rng = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ValueError(f"{name} must be an integer {rng}, got {v}")
    return v


def finite_array(name: str, value: Any, unit: str = "-", *, ndim: int | None = 1,
                 min_len: int = 0) -> NDArray[np.float64]:
    """Return ``value`` as a float array; ``ValueError`` for non-finite entries or bad shape."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of real numbers [{unit}]") from None
    if ndim is not None and a.ndim != ndim:
        raise ValueError(f"{name} must be a {ndim}-D array [{unit}], got shape {a.shape}")
    if a.size < min_len:
        raise ValueError(f"{name} must have at least {min_len} entries [{unit}], got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must contain only finite values [{unit}]")
    return a


FloatOrArray = float | NDArray[np.float64]
"""What a vectorised function returns: a ``float`` for scalar inputs, else an array."""


def checked_array(name: str, value: Any, unit: str, lo: float = -math.inf,
                  hi: float = math.inf) -> NDArray[np.float64]:
    """Float array of ``value``; ``ValueError`` naming ``name`` unless finite and in [lo, hi]."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number or array [{unit}], got {value!r}") from None
    if not np.all(np.isfinite(a)) or np.any(a < lo) or np.any(a > hi):
        raise ValueError(
            f"{name} must be finite and in [{lo:g}, {hi:g}] [{unit}], got {value!r}")
    return a


def scalar_or_array(a: NDArray[np.float64]) -> FloatOrArray:
    """Return 0-d arrays as ``float`` and anything else unchanged."""
    return float(a) if np.ndim(a) == 0 else a


def same_Ts(name_a: str, Ts_a: float, name_b: str, Ts_b: float) -> None:
    """Raise ``ValueError`` when two sampling periods differ (relative tolerance 1e-9)."""
    if not math.isclose(Ts_a, Ts_b, rel_tol=1e-9, abs_tol=0.0):
        raise ValueError(
            f"sampling periods differ: {name_a}.Ts = {Ts_a:g} s but {name_b}.Ts = {Ts_b:g} s; "
            "combine only objects with the same Ts"
        )
