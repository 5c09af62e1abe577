"""The metadata header of a text log: the rig settings in its leading comment lines.

A plain CSV log cannot carry the load it was taken under in its columns, so a text log may
state the rig's settings in comment lines before its column header::

    # load_kg = 3.5
    # Ts = 0.1
    # valves = proportional
    t [s],u [V],l [mm]
    0.0,0.0,4.12
    ...

Keys (:data:`HEADER_KEYS`): ``load_kg`` [kg] (>= 0), ``Ts`` [s] (> 0, checked against the
time column), ``supply_pressure`` [MPa] (> 0), ``valves`` (``proportional`` / ``onoff``),
``mode`` (``valve`` / ``pressure``), ``flowmeters``. Only ``#`` or ``%`` lines of the form
``key = value`` with one of these keys are read, up to the first line that is not a comment;
other comments are left alone. A key given twice, or a bad value, is an error naming the line.
:meth:`mpc_muscle.sim.Run.to_csv_text` and :func:`mpc_muscle.recording.record` write this
header; :func:`mpc_muscle.ident.read_log` reads it (into ``Log.meta`` and ``Log.Ts``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

from .._validate import one_of
from ..exceptions import IdentificationError

__all__ = ["HEADER_KEYS", "format_header", "merge_header", "parse_header"]

#: the keys of the header, with what each holds
HEADER_KEYS: dict[str, str] = {
    "load_kg": "load [kg], >= 0",
    "Ts": "sample period [s], > 0",
    "supply_pressure": "supply pressure [MPa], > 0",
    "valves": "'proportional' or 'onoff'",
    "mode": "'valve' or 'pressure'",
    "flowmeters": "flow meter model name",
}
_CHOICES = {"valves": ("proportional", "onoff"), "mode": ("valve", "pressure")}
_LINE = re.compile(r"^\s*[#%]+\s*(?P<key>[A-Za-z_]\w*)\s*=\s*(?P<value>.*?)\s*$")


def format_header(meta: Mapping[str, Any], Ts: float | None = None) -> str:
    """Return the header lines (``# key = value``, each ending in a newline) for ``meta``.

    Keys of ``meta`` that are not :data:`HEADER_KEYS`, or are None, are left out; numbers are
    written with ``repr`` (read back exactly).
    """
    items = dict(meta)
    if Ts is not None:
        items["Ts"] = Ts
    out = []
    for key in HEADER_KEYS:
        v = items.get(key)
        if v is None or isinstance(v, bool):
            continue
        out.append(f"# {key} = {repr(float(v)) if isinstance(v, (int, float)) else v}\n")
    return "".join(out)


def _value(key: str, text: str, where: str) -> Any:
    text = text.strip().strip("'\"")
    if key in _CHOICES or key == "flowmeters":
        if key in _CHOICES:
            one_of(f"{where}: {key}", text, _CHOICES[key], error=IdentificationError)
        if not text:
            raise IdentificationError(f"{where}: {key} has no value")
        return text
    try:
        v = float(text)
    except ValueError:
        raise IdentificationError(f"{where}: {key} must be a number ({HEADER_KEYS[key]}), "
                                  f"got {text!r}") from None
    ok = math.isfinite(v) and (v >= 0 if key == "load_kg" else v > 0)
    if not ok:
        raise IdentificationError(f"{where}: {key} must be {HEADER_KEYS[key]}, got {text!r}")
    return v


def parse_header(text: str, source: str = "") -> tuple[dict[str, Any], float | None]:
    """Return ``(rig settings, Ts [s] or None)`` stated in the leading comments of ``text``.

    Raises
    ------
    IdentificationError
        A key given twice or a bad value (the message names the log, the line and the rule).
    """
    meta: dict[str, Any] = {}
    lines: dict[str, int] = {}
    pos, no = 0, 0
    while pos < len(text):
        end = text.find("\n", pos)
        end = len(text) if end < 0 else end
        line, pos, no = text[pos:end].strip(), end + 1, no + 1
        if not line:
            continue
        if line[0] not in "#%":
            break                                   # the column header: the comments end
        m = _LINE.match(line)
        if m is None or m.group("key") not in HEADER_KEYS:
            continue
        key, where = m.group("key"), f"log {source!r}: line {no}"
        if key in meta:
            raise IdentificationError(f"{where}: {key} given twice (first on line "
                                      f"{lines[key]})")
        meta[key], lines[key] = _value(key, m.group("value"), where), no
    Ts = meta.pop("Ts", None)
    return meta, Ts


def merge_header(text: str, source: str, meta: dict[str, Any], Ts: float | None
                 ) -> tuple[dict[str, Any], float | None]:
    """Add the header's settings to ``meta`` / ``Ts`` (e.g. from a run's JSON beside the log).

    Raises
    ------
    IdentificationError
        The header states a setting other than the one ``meta`` (or ``Ts``) holds.
    """
    head, head_Ts = parse_header(text, source)
    both = {**head, "Ts": head_Ts}
    given = {**meta, "Ts": Ts}
    for key, v in both.items():
        w = given.get(key)
        if v is not None and w is not None and v != w:
            raise IdentificationError(f"log {source!r}: its header states {key} = {v!r}, the "
                                      f"run's JSON beside it {w!r}")
    return {**head, **meta}, Ts if Ts is not None else head_Ts
