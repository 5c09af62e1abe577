"""MATLAB and dSPACE recordings as logs: MAT v4-v7 by scipy.io.loadmat, v7.3 by h5py.

The variables of a file become the columns of a :class:`~mpc_muscle.ident.logs.LogTable` and
are then mapped onto channels like every log (:mod:`mpc_muscle.ident.logs`):

* vectors (``1 x N`` or ``N x 1``) at the top level or inside structs are columns named by
  their variable or field name (the dotted path ``rec.u`` when a name repeats);
* a dSPACE ControlDesk recording, a struct with ``X.Data`` (time) and ``Y(i).Name`` /
  ``Y(i).Data`` (and ``Y(i).Unit`` when recorded), gives the time column ``t`` and a column
  per signal, named by the last part of its block path (``"Model Root/Plant/l [mm]"`` ->
  ``l`` in mm); the full name matches too;
* MAT variables carry no units: a column's unit is the dSPACE ``Unit``, else a ``[unit]`` in
  the signal name, else ``units=``, else the canonical one; a scalar ``Ts`` (or ``dt``) is the
  sample period when there is no time vector;
* complex, text and matrix variables are columns that cannot be channels: mapping a channel
  onto one is an error naming it.

Resources: before anything is decoded, the sizes a file declares are checked against the file:
every element of a v4 / v5 file must fit in the file (or in its decompressed element), an array
cannot hold more elements than its element has bytes, and the whole file may inflate to at most
:func:`decoded_limit` bytes (v5 compression, HDF5 datasets of a v7.3 file, checked before each
read); cells and structs nest at most :data:`MAX_DEPTH` deep (a v7.3 cell can refer to itself).
"""

from __future__ import annotations

import os
import struct
import zlib
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._io import read_regular, regular_size
from ..exceptions import IdentificationError
from .table import Log, LogTable, file_error, split_header

__all__ = ["MAX_DEPTH", "decoded_limit", "load_mat", "read_mat_table"]

_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_TS_NAMES = ("ts", "dt")
#: deepest nesting of cells and structs read
MAX_DEPTH = 32
_MI_MATRIX, _MI_COMPRESSED, _MX_SPARSE = 14, 15, 5


def decoded_limit(file_size: int) -> int:
    """Return the most bytes a MAT file of ``file_size`` bytes may decode to.

    16 MiB + 32 x the file: recorded signals compress far less than 32:1 overall, a zlib or
    HDF5 "bomb" (zeros, or a declared shape with no data written) far more.
    """
    return (16 << 20) + 32 * file_size


class _Refused(Exception):
    """A structural reason to refuse a MAT file (turned into an IdentificationError)."""


def _check_v4(raw: bytes) -> None:
    """Each v4 matrix (20-byte header, name, data) must fit in the file."""
    pos = 0
    while pos + 20 <= len(raw):
        for end in ("<", ">"):
            mopt, mrows, ncols, imagf, namlen = struct.unpack(end + "5i", raw[pos:pos + 20])
            if 0 <= mopt < 5000 and mrows >= 0 and ncols >= 0 and namlen > 0:
                break
        else:
            return                                  # not v4 after all: scipy will say so
        itemsize = {0: 8, 1: 4, 2: 4, 3: 2, 4: 2, 5: 1}.get(mopt % 100 // 10, 8)
        need = mrows * ncols * itemsize * (2 if imagf else 1)
        pos += 20 + namlen
        if need > len(raw) - pos:
            raise _Refused(f"declares a {mrows} x {ncols} matrix ({need} bytes) but "
                           f"{len(raw) - pos} bytes remain in the file")
        pos += need


def _check_elements(buf: bytes, start: int, end: int, depth: int, budget: list[int]) -> None:
    """Check the v5 data elements in ``buf[start:end]`` (recursing into arrays)."""
    if depth > MAX_DEPTH:
        raise _Refused(f"cells or structs nested deeper than {MAX_DEPTH} levels")
    pos = start
    while end - pos >= 8:
        mtype, nbytes = struct.unpack("<II", buf[pos:pos + 8])
        if mtype >> 16:                               # small element: data in the tag
            pos += 8
            continue
        if nbytes > end - pos - 8:
            raise _Refused(f"an element declares {nbytes} bytes but {end - pos - 8} remain")
        if mtype == _MI_COMPRESSED:
            sub = _inflate(buf[pos + 8:pos + 8 + nbytes], budget)
            _check_elements(sub, 0, len(sub), depth, budget)
        elif mtype == _MI_MATRIX:
            _check_matrix(buf, pos + 8, pos + 8 + nbytes, depth, budget)
        pos += 8 + nbytes
        pos += -pos % 8 if depth else 0             # sub-elements are 8-byte aligned


def _check_matrix(buf: bytes, start: int, end: int, depth: int, budget: list[int]) -> None:
    """Check an array: its dimensions may not promise more elements than it has bytes."""
    if end - start >= 24 and struct.unpack("<I", buf[start + 4:start + 8])[0] == 8:
        cls = buf[start + 8]
        dtag, dbytes = struct.unpack("<II", buf[start + 16:start + 24])
        if not dtag >> 16 and dbytes <= end - start - 24:
            dims = np.frombuffer(buf, dtype="<i4", count=dbytes // 4, offset=start + 24)
            n = int(np.prod(dims.astype(np.float64)))
            if cls != _MX_SPARSE and ((dims < 0).any() or n > end - start):
                raise _Refused(f"an array declares dimensions {dims.tolist()} ({n} elements) "
                               f"in {end - start} bytes")
    _check_elements(buf, start, end, depth + 1, budget)


def _inflate(data: bytes, budget: list[int]) -> bytes:
    """Decompress a v5 element within what is left of ``budget`` (bytes, updated)."""
    d = zlib.decompressobj()
    try:
        out = d.decompress(data, budget[0] + 1)
    except zlib.error as exc:
        raise _Refused(f"a compressed element is corrupt ({exc})") from None
    if len(out) > budget[0] or d.unconsumed_tail:
        raise _Refused(f"its compressed data inflate beyond the limit of {budget[1]} bytes "
                       "(16 MiB + 32 x the file's size)")
    budget[0] -= len(out)
    return out


def _check_v5_or_v4(p: Path, size: int) -> None:
    """Refuse a v4 / v5 file whose declared sizes do not fit (module docstring)."""
    try:
        raw = read_regular(p)
    except (OSError, ValueError) as exc:
        raise file_error(p, exc) from None
    try:
        if 0 in raw[:4]:                             # v4, as scipy tells them apart
            _check_v4(raw)
        elif raw[126:128] == b"IM":                  # little-endian v5 (big-endian: rare,
            limit = decoded_limit(size)              # scipy's own checks apply)
            _check_elements(raw, 128, len(raw), 0, [limit, limit])
    except _Refused as exc:
        raise IdentificationError(f"log {str(p)!r}: not read: {exc}") from None


def _is_hdf5(p: Path) -> bool:
    """Whether ``p`` is an HDF5 file (a v7.3 MAT file has a 512-byte user block first)."""
    with open(p, "rb") as fh:
        head = fh.read(2048)
    return any(head[o:o + 8] == _HDF5_SIGNATURE for o in (0, 512, 1024))


def _read_v5(p: Path, size: int) -> dict[str, Any]:
    import scipy.io

    _check_v5_or_v4(p, size)
    try:
        return dict(scipy.io.loadmat(p, simplify_cells=True))
    except (ValueError, TypeError, NotImplementedError, OSError, MemoryError, RecursionError,
            scipy.io.matlab.MatReadError) as exc:
        raise IdentificationError(f"log {str(p)!r}: not a readable MAT file "
                                  f"({type(exc).__name__}: {exc})") from None


def _is_ref(ds: Any) -> bool:
    import h5py

    return h5py.check_dtype(ref=ds.dtype) is h5py.Reference


class _Odd:
    """A variable that is not a real signal (complex, text): a column no channel may use."""

    def __init__(self, what: str) -> None:
        self.what = what


class _H5:
    """Reads the objects of a v7.3 MAT file as numpy / str / dict / list (transposed back).

    Every dataset's declared size is charged against the decode budget before it is read,
    and references nest at most :data:`MAX_DEPTH` deep (a cell may refer to itself).
    """

    def __init__(self, f: Any, budget: int) -> None:
        self.f, self.left, self.limit = f, budget, budget
        self.var = ""

    def read(self, ds: Any) -> Any:
        need = int(ds.size) * int(ds.dtype.itemsize)
        if need > self.left:
            raise _Refused(f"variable {self.var!r} declares {ds.shape} of {ds.dtype} "
                           f"({need} bytes, {need / 2 ** 30:.3g} GiB) but the file may decode "
                           f"to {self.limit} bytes (16 MiB + 32 x its size)")
        self.left -= need
        return ds[()]

    def value(self, obj: Any, depth: int = 0) -> Any:
        import h5py

        if depth > MAX_DEPTH:
            raise _Refused(f"variable {self.var!r}: cells or structs nested deeper than "
                           f"{MAX_DEPTH} levels (a cell that refers to itself?)")
        if isinstance(obj, h5py.Group):
            fields = {k: obj[k] for k in obj}
            if fields and all(isinstance(v, h5py.Dataset) and _is_ref(v)
                              and "MATLAB_class" not in v.attrs for v in fields.values()):
                # a struct array: each field holds one reference per element
                refs = {k: np.asarray(self.read(v)).T.ravel() for k, v in fields.items()}
                n = min(r.size for r in refs.values())
                return [{k: self.value(self.f[refs[k][i]], depth + 1) for k in refs}
                        for i in range(n)]
            return {k: self.value(v, depth + 1) for k, v in fields.items()}
        cls = obj.attrs.get("MATLAB_class", b"")
        cls = cls.decode() if isinstance(cls, bytes) else str(cls)
        if obj.attrs.get("MATLAB_empty", 0):
            return "" if cls == "char" else np.zeros(0)
        data = self.read(obj)
        if _is_ref(obj):                                 # a cell array
            return [self.value(self.f[r], depth + 1) for r in np.asarray(data).T.ravel()]
        if cls == "char":
            return "".join(chr(int(c)) for c in np.asarray(data).T.ravel())
        a = np.asarray(data)
        if a.dtype.names:                                # complex (real, imag)
            return _Odd("complex")
        return a.T


def _read_hdf5(p: Path, size: int) -> dict[str, Any]:
    try:
        import h5py
    except ImportError:  # pragma: no cover - h5py is a dependency
        raise IdentificationError(f"log {str(p)!r}: a v7.3 MAT file needs h5py "
                                  "(pip install h5py)") from None
    try:
        with h5py.File(p, "r") as f:
            reader = _H5(f, decoded_limit(size))
            out = {}
            for k, v in f.items():
                if not k.startswith("#"):
                    reader.var = k
                    out[k] = reader.value(v)
            return out
    except _Refused as exc:
        raise IdentificationError(f"log {str(p)!r}: not read: {exc}") from None
    except (OSError, ValueError, TypeError, KeyError, RecursionError) as exc:
        raise IdentificationError(f"log {str(p)!r}: not a readable MAT file "
                                  f"({type(exc).__name__}: {exc})") from None


def _vector(value: Any) -> NDArray[np.float64] | None:
    """``value`` as a real 1-D float vector of at least 2 samples, else None."""
    if isinstance(value, (str, bytes, dict, list, _Odd)) or value is None:
        return None
    a = np.asarray(value)
    if a.dtype.kind not in "biuf" or a.size < 2 or a.ndim < 1 or a.size not in a.shape:
        return None
    return a.astype(float).ravel()


def _odd(value: Any) -> str | None:
    """Why ``value`` (not a real vector) cannot be a signal; None for scalars and containers."""
    if isinstance(value, _Odd):
        return value.what
    if isinstance(value, str) or (isinstance(value, np.ndarray) and value.dtype.kind in "US"):
        text = _text(value) if not isinstance(value, np.ndarray) or value.dtype.kind == "U" \
            else ""
        return f"text ({text[:24]!r})" if text else "text"
    if not isinstance(value, np.ndarray) or value.size < 2:
        return None
    if value.dtype.kind == "c":
        return "complex"
    if value.dtype.kind in "biuf" and value.size not in value.shape:
        return f"a {' x '.join(map(str, value.shape))} matrix, not a vector"
    return None


def _text(value: Any) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, np.ndarray) and value.dtype.kind == "U":
        return "".join(str(x) for x in value.ravel())
    return ""


class _Collector:
    """The columns found while walking a MAT file's variables."""

    def __init__(self, source: str) -> None:
        self.source = source
        # name, header, unit, values (None: not a real signal), why not
        self.cols: list[tuple[str, str, str, NDArray[np.float64] | None, str]] = []
        self.Ts: float | None = None

    def walk(self, path: str, value: Any, depth: int = 0) -> None:
        if depth > MAX_DEPTH:
            raise IdentificationError(f"log {self.source!r}: variable {path.split('.')[0]!r}: "
                                      f"structs nested deeper than {MAX_DEPTH} levels")
        if isinstance(value, list) and len(value) == 1:
            value = value[0]
        if isinstance(value, dict):
            if "X" in value and "Y" in value:
                self.dspace(path, value)
                return
            for k, v in value.items():
                self.walk(f"{path}.{k}", v, depth + 1)
            return
        a = _vector(value)
        leaf = path.rsplit(".", 1)[-1]
        if a is not None:
            self.cols.append((leaf, path, "", a, ""))
        elif leaf.lower() in _TS_NAMES and self.Ts is None:
            try:
                self.Ts = float(np.asarray(value, dtype=float).ravel()[0])
            except (TypeError, ValueError, IndexError):
                pass
        elif (why := _odd(value)) is not None:
            self.cols.append((leaf, path, "", None, why))

    def dspace(self, path: str, rec: dict[str, Any]) -> None:
        """Collect a ControlDesk recording: time ``X.Data``, signals ``Y(i).Name``, ``.Data``."""
        X = rec["X"][0] if isinstance(rec["X"], list) else rec["X"]
        t = _vector(X.get("Data") if isinstance(X, dict) else None)
        if t is not None:
            self.cols.append(("t", f"{path}.X.Data", "s", t, ""))
        Y = rec["Y"] if isinstance(rec["Y"], list) else [rec["Y"]]
        for i, y in enumerate(Y):
            if not isinstance(y, dict):
                continue
            full = _text(y.get("Name")) or f"{path}.Y({i + 1})"
            name, unit = split_header(full.replace("\\", "/").rsplit("/", 1)[-1])
            a = _vector(y.get("Data"))
            why = _odd(y.get("Data")) if a is None else ""
            if a is not None or why:
                self.cols.append((name, full, _text(y.get("Unit")) or unit, a, why or ""))

    def table(self) -> LogTable:
        """Return the columns as a table: names made unique, other lengths unusable."""
        real = [c for c in self.cols if c[3] is not None]
        if not real:
            odd = ", ".join(f"{c[1]}: {c[4]}" for c in self.cols)
            raise IdentificationError(f"log {self.source!r}: no real vector variable in the "
                                      f"MAT file{f' ({odd})' if odd else ''}")
        lengths = [c[3].size for c in real if c[3] is not None]
        tnames = [c[3].size for c in real if c[0].lower() in ("t", "time") and c[3] is not None]
        n = tnames[0] if tnames else max(set(lengths), key=lengths.count)
        leaves = Counter(c[0].lower() for c in self.cols)
        table = LogTable(self.source, {}, {}, Ts=self.Ts)
        seen: set[str] = set()
        for (leaf, full, unit, a, why) in self.cols:
            name = leaf if leaves[leaf.lower()] == 1 else full
            if name.lower() in seen or full.strip().lower() in seen:
                continue  # the same variable reached twice
            seen.update((name.lower(), full.strip().lower()))
            table.headers[name], table.units[name] = full, unit
            table.values[name] = a if a is not None and a.size == n else np.full(n, np.nan)
            if a is None:
                table.unusable[name] = f"is {why}, not a real signal"
            elif a.size != n:
                table.unusable[name] = f"has {a.size} samples, the log {n}"
        return table


def read_mat_table(path: str | os.PathLike[str]) -> LogTable:
    """Read the vector variables of a MAT file as columns (module docstring).

    Raises
    ------
    IdentificationError
        No such file, not a regular file, not a MAT file, sizes that do not fit the file or
        inflate beyond :func:`decoded_limit`, no real vector variable in it.
    """
    p = Path(path)
    try:
        size = regular_size(p)
    except (OSError, ValueError) as exc:            # missing, unreadable, not a regular file
        raise file_error(p, exc) from None
    tree = _read_hdf5(p, size) if _is_hdf5(p) else _read_v5(p, size)
    c = _Collector(str(p))
    for k, v in tree.items():
        if not k.startswith("__"):
            c.walk(k, v)
    return c.table()


def load_mat(path: str | os.PathLike[str], channels: dict[str, str | None] | None = None,
             Ts: float | None = None, *, units: dict[str, str] | None = None) -> Log:
    """Read a MATLAB / dSPACE recording as a :class:`~mpc_muscle.ident.logs.Log`.

    Parameters
    ----------
    path : path-like
        MAT file, v4 to v7 (``scipy.io.loadmat``) or v7.3 (HDF5, read with ``h5py``).
    channels : dict, optional
        Channel (or ``"t"``) -> variable / field / dSPACE signal name; None leaves a channel
        out. The others take the first variable named like one of
        :data:`~mpc_muscle.ident.logs.ALIASES` (``t``, ``u``, ``l``, ``p``, ``q_in`` ...).
    Ts : float, optional
        Sample period [s] when the file has no time vector (checked against one otherwise).
    units : dict, optional
        Units of the variables (MAT variables carry none): e.g. ``{"t": "ms", "p": "kPa"}``.

    Returns
    -------
    Log
        Canonical channels in s, V, mm, MPa, L/min.

    Raises
    ------
    IdentificationError
        (a ``ValueError``) Unreadable file, unknown unit, gaps, non-uniform time, NaN, too few
        samples (the message names the file and the variable).
    """
    return read_mat_table(path).to_log(channels, Ts, units)
