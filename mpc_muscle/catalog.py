"""The model catalogue: TOML files under ``models/`` (SPEC section 2).

Each file holds one model or a family as ``[[model]]`` tables with: ``name``, ``source``
(equation / table), ``Ts`` [s], ``input`` and ``output`` (name, unit), ``num`` / ``den`` (descending
powers of z) or ``theta`` with ``na``, ``nb``, ``nk``; optional ``[model.hysteresis]`` (``A``,
``alpha``, ``beta``, ``gamma``, ``n``, ``form``, ``class``), ``[model.operating_point]``
(``y_op``, ``u_op``), ``load_kg``, ``stable``, ``dc_gain``, ``hypothesis`` and ``notes``.

Loading validates every entry: the recorded ``stable`` flag must match the poles, a recorded
``dc_gain`` must match to 1 %, a recorded Bouc-Wen ``class`` must match Table 4.1. Unstable
models load with an :class:`~mpc_muscle.exceptions.UnstableModelWarning`.

Search path: the catalogue shipped with the package, then the folders in
``$MPC_MUSCLE_MODELS`` (``os.pathsep``-separated) and any folder passed to :func:`add_path`.
Only regular files of at most :data:`MAX_FILE_BYTES` are read (a FIFO would hang every
command, a symlink to ``/dev/zero`` exhaust the memory), each parsed once per process and again
only when its size or modification time changes. A file on the search path that cannot be read
as a catalogue (not a regular file, too large, not UTF-8, invalid TOML, nested deeper than
:data:`MAX_DEPTH`), a ``[[model]]`` entry that is malformed (wrong types, missing keys), or one
that defines a name an earlier file already defines, is skipped with a
:class:`~mpc_muscle.exceptions.CatalogWarning` naming the file (and the entry), so one broken
user file does not take the catalogue down; :func:`load_file` on that file raises. Every
catalogue error names its file.
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._io import read_regular
from ._validate import finite_float
from .dynamics.arx import ARX
from .dynamics.boucwen import BoucWen
from .dynamics.hybrid import HysteresisARX
from .exceptions import CatalogError, CatalogWarning, UnstableModelWarning

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "CatalogEntry",
    "add_path",
    "entries",
    "entry",
    "load",
    "load_file",
    "names",
    "package_models_dir",
    "search_path",
]

#: largest catalogue file read [bytes] (the shipped files are a few kB)
MAX_FILE_BYTES = 1 << 20
#: deepest nesting of tables and arrays in a catalogue file (an entry needs 3)
MAX_DEPTH = 16

_extra_paths: list[Path] = []
#: parsed files: path -> (identity (device, inode, size, times), entries, problems)
_parsed: dict[Path, tuple[tuple[int, ...], list[CatalogEntry], list[tuple[str, str]]]] = {}


@dataclass(frozen=True)
class CatalogEntry:
    """One catalogue record, as read from its TOML file."""

    name: str
    source: str
    Ts: float
    input: dict[str, str]
    output: dict[str, str]
    path: Path
    data: dict[str, Any] = field(repr=False)

    @property
    def load_kg(self) -> float:
        """Load the model was identified under [kg]."""
        return float(self.data.get("load_kg", 0.0))

    @property
    def notes(self) -> str:
        """Free-text ``notes`` of the entry ('' when it has none)."""
        return str(self.data.get("notes", ""))

    @property
    def hysteresis(self) -> dict[str, Any] | None:
        """The ``[model.hysteresis]`` Bouc-Wen table as a dict (``None`` for a linear model).

        Keys ``A``, ``alpha``, ``beta``, ``gamma``, ``n``, ``form``, ``class`` (module docs).
        """
        return self.data.get("hysteresis")

    @property
    def operating_point(self) -> dict[str, Any]:
        """The identification's operating point: ``y_op`` [output unit], ``u_op`` [input unit].

        With ``provenance`` (where the numbers come from; '' when the entry gives none). An
        entry without ``[model.operating_point]`` is read about ``y_op = u_op = 0``.
        """
        op = self.data.get("operating_point", {})
        return {"y_op": float(op.get("y_op", 0.0)), "u_op": float(op.get("u_op", 0.0)),
                "provenance": str(op.get("provenance", ""))}

    @property
    def hypothesis(self) -> bool:
        """True for entries that are a hypothesis (e.g. sign-corrected), not a thesis result."""
        return bool(self.data.get("hypothesis", False))


def package_models_dir() -> Path | None:
    """Return the catalogue folder shipped with the package (``None`` if it is missing).

    ``mpc_muscle/models`` in an installed wheel, the top-level ``models/`` in a source tree;
    it also holds the virtual rig's parameters (``virtual-rig.toml``).
    """
    here = Path(__file__).resolve().parent
    for cand in (here / "models", here.parent / "models"):  # wheel, then source tree
        if cand.is_dir():
            return cand
    return None


def search_path() -> list[Path]:
    """Folders searched for catalogue files, in order."""
    out: list[Path] = []
    pkg = package_models_dir()
    if pkg is not None:
        out.append(pkg)
    env = os.environ.get("MPC_MUSCLE_MODELS", "")
    out += [Path(p) for p in env.split(os.pathsep) if p]
    out += _extra_paths
    return out


def add_path(folder: str | os.PathLike[str]) -> None:
    """Add a folder of user catalogue files (same schema) to the search path."""
    p = Path(folder)
    if not p.is_dir():
        raise ValueError(f"folder must be an existing directory, got {str(p)!r}")
    if p not in _extra_paths:
        _extra_paths.append(p)


def _table(path: Path, rec: dict[str, Any], key: str) -> dict[str, str]:
    v = rec[key]
    if not isinstance(v, dict):
        raise CatalogError(f"{path}: [[model]] {key!r} must be a table such as "
                           f"{{ name = \"u\", unit = \"V\" }}, got {v!r}")
    return {str(k): str(x) for k, x in v.items()}


def _check_operating_point(path: Path, rec: dict[str, Any]) -> None:
    """``[model.operating_point]``: finite ``y_op``, ``u_op`` and a ``provenance`` string."""
    op = rec.get("operating_point")
    if op is None:
        return
    if not isinstance(op, dict):
        raise CatalogError(f"{path}: model {rec['name']!r}: operating_point must be a table "
                           f"{{ y_op, u_op, provenance }}, got {op!r}")
    unknown = sorted(set(op) - {"y_op", "u_op", "provenance"})
    if unknown:
        raise CatalogError(f"{path}: model {rec['name']!r}: unknown operating_point keys "
                           f"{unknown} (allowed: y_op, u_op, provenance)")
    for key in ("y_op", "u_op"):
        v = op.get(key, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise CatalogError(f"{path}: model {rec['name']!r}: operating_point.{key} must be "
                               f"a finite number, got {v!r}")
    if not isinstance(op.get("provenance", ""), str):
        raise CatalogError(f"{path}: model {rec['name']!r}: operating_point.provenance must "
                           f"be a string")


def _depth(doc: Any) -> int:
    """Return how deeply tables and arrays nest in ``doc`` (iteratively: no recursion limit)."""
    deepest, stack = 0, [(doc, 0)]
    while stack:
        node, d = stack.pop()
        if isinstance(node, (dict, list)):
            deepest = max(deepest, d + 1)
            if deepest > MAX_DEPTH:
                break
            stack.extend((v, d + 1) for v in (node.values() if isinstance(node, dict) else node))
    return deepest


def _parse(path: Path) -> dict[str, Any]:
    """Read and parse one file; :class:`CatalogError` naming it for anything unreadable."""
    try:
        raw = read_regular(path, MAX_FILE_BYTES)
    except ValueError as exc:
        raise CatalogError(f"{path}: {exc}") from None
    except OSError as exc:
        raise CatalogError(f"{path}: cannot be read: {exc}") from None
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise CatalogError(f"{path}: is not UTF-8 text as TOML must be ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise CatalogError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise CatalogError(f"{path}: tables or arrays nested too deeply to parse (a catalogue "
                           f"entry needs 3 levels, at most {MAX_DEPTH} are read)") from None
    if _depth(doc) > MAX_DEPTH:
        raise CatalogError(f"{path}: tables or arrays nested deeper than {MAX_DEPTH} levels "
                           "(a catalogue entry needs 3)")
    table: dict[str, Any] = doc    # Any or typed, by the version of the TOML reader
    return table


def _record(path: Path, i: int, rec: Any) -> CatalogEntry:
    """One ``[[model]]`` table as an entry; :class:`CatalogError` naming file and entry."""
    if not isinstance(rec, dict):
        raise CatalogError(f"{path}: [[model]] entry {i} must be a table, got {rec!r}")
    for key in ("name", "source", "Ts", "input", "output"):
        if key not in rec:
            raise CatalogError(f"{path}: [[model]] entry {i} lacks the required key {key!r}")
    if not isinstance(rec["name"], str) or not rec["name"]:
        raise CatalogError(f"{path}: [[model]] entry {i}: 'name' must be a non-empty string, "
                           f"got {rec['name']!r}")
    Ts = rec["Ts"]
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not (
            math.isfinite(Ts) and Ts > 0):
        raise CatalogError(f"{path}: model {rec['name']!r}: Ts must be a number > 0 [s], "
                           f"got {Ts!r}")
    _check_operating_point(path, rec)
    return CatalogEntry(name=rec["name"], source=str(rec["source"]), Ts=float(Ts),
                        input=_table(path, rec, "input"), output=_table(path, rec, "output"),
                        path=path, data=rec)


def _scan(path: Path) -> tuple[list[CatalogEntry], list[tuple[str, str]]]:
    """Return the good entries of one file and why the others (or the file) are skipped.

    Each reason is ``(what is skipped, message naming the file and the entry)``.

    Cached per process; a file is read again when its device, inode, size or modification
    time changes.
    """
    try:
        st = os.stat(path)
        ident: tuple[int, ...] = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns,
                                  st.st_ctime_ns)
    except OSError:
        ident = ()
    cached = _parsed.get(path)
    if cached is not None and ident and cached[0] == ident:
        return cached[1], cached[2]
    found: list[CatalogEntry] = []
    problems: list[tuple[str, str]] = []
    try:
        models = _parse(path).get("model", [])
        if not isinstance(models, list):
            raise CatalogError(f"{path}: 'model' must be an array of tables ([[model]]), "
                               f"got {type(models).__name__}")
    except CatalogError as exc:
        problems.append(("catalogue file", str(exc)))
    else:
        for i, rec in enumerate(models):
            try:
                found.append(_record(path, i, rec))
            except CatalogError as exc:
                problems.append(("an entry of", str(exc)))
    if ident:
        _parsed[path] = (ident, found, problems)
    return found, problems


def _read_file(path: Path) -> list[CatalogEntry]:
    """Entries of one file; :class:`CatalogError` naming the file for anything malformed."""
    found, problems = _scan(path)
    if problems:
        raise CatalogError(problems[0][1])
    return found


def entries() -> dict[str, CatalogEntry]:
    """All catalogue entries by name (files without ``[[model]]`` tables are skipped).

    Unreadable files, malformed entries and later definitions of a name already found are
    skipped with a :class:`~mpc_muscle.exceptions.CatalogWarning` naming the file.
    """
    found: dict[str, CatalogEntry] = {}
    for folder in search_path():
        for f in sorted(folder.glob("*.toml")):
            recs, problems = _scan(f)
            for what, message in problems:
                warnings.warn(f"skipping {what} {message}", CatalogWarning, stacklevel=3)
            for e in recs:
                if e.name in found and found[e.name].path != e.path:
                    warnings.warn(f"skipping model {e.name!r} of {e.path}: the name is already "
                                  f"defined by {found[e.name].path}", CatalogWarning,
                                  stacklevel=3)
                    continue
                found[e.name] = e
    return found


def names() -> list[str]:
    """Sorted names of every catalogue model."""
    return sorted(entries())


def entry(name: str) -> CatalogEntry:
    """Return the :class:`CatalogEntry` called ``name``.

    Raises ``ValueError`` (:class:`~mpc_muscle.exceptions.CatalogError`) listing the names if
    it is unknown.
    """
    all_ = entries()
    if name not in all_:
        raise CatalogError(f"name: unknown catalogue model {name!r}; known models: "
                           f"{', '.join(sorted(all_))}")
    return all_[name]


def _build(e: CatalogEntry, y_op: float | None = None,
           u_op: float | None = None) -> ARX | HysteresisARX:
    d = e.data
    kw: dict[str, Any] = {"name": e.name.replace("-", "_"),
                          "input_unit": e.input.get("unit", "V"),
                          "output_unit": e.output.get("unit", "mm")}
    op = e.operating_point
    kw["y_op"] = op["y_op"] if y_op is None else y_op
    kw["u_op"] = op["u_op"] if u_op is None else u_op
    try:
        if "num" in d and "den" in d:
            arx = ARX.from_tf(d["num"], d["den"], e.Ts, **kw)
        elif "theta" in d:
            arx = ARX.from_theta(d["theta"], d["na"], d["nb"], d["nk"], e.Ts, **kw)
        else:
            raise CatalogError(f"{e.path}: model {e.name!r} needs num/den or theta/na/nb/nk")
        model: ARX | HysteresisARX = arx
        hyst = d.get("hysteresis")
        if hyst is not None:
            bw = BoucWen(A=hyst["A"], beta=hyst["beta"], gamma=hyst["gamma"],
                         n=hyst.get("n", 1.0), form=hyst.get("form", "wen"), Ts=e.Ts)
            recorded = hyst.get("class")
            if recorded is not None and recorded != bw.bibo_class:
                raise CatalogError(f"{e.path}: model {e.name!r} records Bouc-Wen class "
                                   f"{recorded} but its parameters are class {bw.bibo_class}")
            model = HysteresisARX(arx, bw, alpha=hyst["alpha"], name=kw["name"])
    except CatalogError:
        raise
    except (ValueError, KeyError, TypeError) as exc:
        raise CatalogError(f"{e.path}: model {e.name!r} is invalid: {exc}") from exc
    # validation against what the file records
    stable = arx.is_stable
    if "stable" in d and bool(d["stable"]) != stable:
        raise CatalogError(f"{e.path}: model {e.name!r} records stable = {d['stable']} but its "
                           f"poles are {np.round(arx.poles, 4)}")
    if "dc_gain" in d and math.isfinite(arx.dc_gain):
        if not math.isclose(arx.dc_gain, float(d["dc_gain"]), rel_tol=1e-2):
            raise CatalogError(f"{e.path}: model {e.name!r} records dc_gain = {d['dc_gain']} "
                               f"but num/den give {arx.dc_gain:.4g}")
    if not stable:
        warnings.warn(f"catalogue model {e.name!r} ({e.source}) is unstable: poles "
                      f"{np.round(arx.poles, 4)}; it is refused as a simulation plant unless "
                      "allow_unstable=True", UnstableModelWarning, stacklevel=3)
    model.catalog_entry = e  # type: ignore[union-attr]
    return model


def load(name: str, y_op: float | None = None, u_op: float | None = None
         ) -> ARX | HysteresisARX:
    """Load and validate the catalogue model ``name``.

    Returns an :class:`~mpc_muscle.dynamics.arx.ARX`, or a
    :class:`~mpc_muscle.dynamics.hybrid.HysteresisARX` for entries with hysteresis; the entry is
    attached as ``model.catalog_entry``.

    Parameters
    ----------
    name : str
        Catalogue name (see :func:`names`).
    y_op : float, optional
        Operating point of the output [mm] (``y - y_op = G (u - u_op)``, SPEC section 2);
        default: the one the entry records for its identification
        (:attr:`CatalogEntry.operating_point`, e.g. 95 mm for the thesis's G2-G4; 0 when it
        records none). ``y_op=0`` gives the printed model read literally.
    u_op : float, optional
        Operating point of the input [unit of the model's input]; default: the entry's.

    Raises
    ------
    ValueError (CatalogError)
        Unknown name (the message lists the known names) or an entry that fails validation.
    """
    if not isinstance(name, str):
        raise CatalogError(f"name must be a catalogue model name (str), got {type(name).__name__}")
    yo = None if y_op is None else finite_float("y_op", y_op, "mm")
    uo = None if u_op is None else finite_float("u_op", u_op, "input unit")
    return _build(entry(name), yo, uo)


def load_file(path: str | os.PathLike[str]) -> dict[str, ARX | HysteresisARX]:
    """Load every model of one catalogue-format TOML file (e.g. written by ``identify``)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"path must be an existing TOML file, got {str(p)!r}")
    return {e.name: _build(e) for e in _read_file(p)}


def summary_rows() -> list[dict[str, Any]]:
    """One row per model: name, source, Ts, input -> output, poles, stable, DC gain, class."""
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnstableModelWarning)
        for n in names():
            e = entry(n)
            m = _build(e)
            arx = m.arx if isinstance(m, HysteresisARX) else m
            rows.append({
                "name": n, "source": e.source, "Ts": e.Ts,
                "io": f"{e.input.get('name', 'u')} [{e.input.get('unit', '')}] -> "
                      f"{e.output.get('name', 'y')} [{e.output.get('unit', '')}]",
                "poles": arx.poles, "stable": arx.is_stable, "dc_gain": arx.dc_gain,
                "hysteresis": (m.boucwen.bibo_class if isinstance(m, HysteresisARX) else "-"),
                "load_kg": e.load_kg, "hypothesis": e.hypothesis,
                "y_op": arx.y_op, "u_op": arx.u_op,
            })
    return rows
