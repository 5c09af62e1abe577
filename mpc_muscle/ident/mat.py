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
  sample period when there is no time vector.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import IdentificationError
from .logs import Log, LogTable, split_header

__all__ = ["load_mat", "read_mat_table"]

_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_TS_NAMES = ("ts", "dt")


def _is_hdf5(p: Path) -> bool:
    """Whether ``p`` is an HDF5 file (a v7.3 MAT file has a 512-byte user block first)."""
    with open(p, "rb") as fh:
        head = fh.read(2048)
    return any(head[o:o + 8] == _HDF5_SIGNATURE for o in (0, 512, 1024))


def _read_v5(p: Path) -> dict[str, Any]:
    import scipy.io

    try:
        return dict(scipy.io.loadmat(p, simplify_cells=True))
    except (ValueError, TypeError, NotImplementedError, OSError,
            scipy.io.matlab.MatReadError) as exc:
        raise IdentificationError(f"log {str(p)!r}: not a readable MAT file ({exc})") from None


def _is_ref(ds: Any) -> bool:
    import h5py

    return h5py.check_dtype(ref=ds.dtype) is h5py.Reference


def _h5_value(obj: Any, f: Any) -> Any:
    """Return an HDF5 object of a v7.3 MAT file as numpy / str / dict / list (transposed back)."""
    import h5py

    if isinstance(obj, h5py.Group):
        fields = {k: obj[k] for k in obj}
        if fields and all(isinstance(v, h5py.Dataset) and _is_ref(v)
                          and "MATLAB_class" not in v.attrs for v in fields.values()):
            # a struct array: each field holds one reference per element
            refs = {k: np.asarray(v[()]).T.ravel() for k, v in fields.items()}
            n = min(r.size for r in refs.values())
            return [{k: _h5_value(f[refs[k][i]], f) for k in refs} for i in range(n)]
        return {k: _h5_value(v, f) for k, v in fields.items()}
    cls = obj.attrs.get("MATLAB_class", b"")
    cls = cls.decode() if isinstance(cls, bytes) else str(cls)
    if obj.attrs.get("MATLAB_empty", 0):
        return "" if cls == "char" else np.zeros(0)
    data = obj[()]
    if _is_ref(obj):                                 # a cell array
        return [_h5_value(f[r], f) for r in np.asarray(data).T.ravel()]
    if cls == "char":
        return "".join(chr(int(c)) for c in np.asarray(data).T.ravel())
    a = np.asarray(data)
    if a.dtype.names:                                # complex (real, imag): not a signal
        return None
    return a.T


def _read_hdf5(p: Path) -> dict[str, Any]:
    try:
        import h5py
    except ImportError:  # pragma: no cover - h5py is a dependency
        raise IdentificationError(f"log {str(p)!r}: a v7.3 MAT file needs h5py "
                                  "(pip install h5py)") from None
    try:
        with h5py.File(p, "r") as f:
            return {k: _h5_value(v, f) for k, v in f.items() if not k.startswith("#")}
    except OSError as exc:
        raise IdentificationError(f"log {str(p)!r}: not a readable MAT file ({exc})") from None


def _vector(value: Any) -> np.ndarray | None:
    """``value`` as a real 1-D float vector of at least 2 samples, else None."""
    if isinstance(value, (str, bytes, dict, list)) or value is None:
        return None
    a = np.asarray(value)
    if a.dtype.kind not in "biuf" or a.size < 2 or a.ndim < 1 or a.size not in a.shape:
        return None
    return a.astype(float).ravel()


def _text(value: Any) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, np.ndarray) and value.dtype.kind == "U":
        return "".join(str(x) for x in value.ravel())
    return ""


class _Collector:
    """The columns found while walking a MAT file's variables."""

    def __init__(self) -> None:
        self.cols: list[tuple[str, str, str, np.ndarray]] = []   # name, header, unit, values
        self.Ts: float | None = None

    def walk(self, path: str, value: Any) -> None:
        if isinstance(value, list) and len(value) == 1:
            value = value[0]
        if isinstance(value, dict):
            if "X" in value and "Y" in value:
                self.dspace(path, value)
                return
            for k, v in value.items():
                self.walk(f"{path}.{k}", v)
            return
        a = _vector(value)
        if a is not None:
            leaf = path.rsplit(".", 1)[-1]
            self.cols.append((leaf, path, "", a))
        elif path.rsplit(".", 1)[-1].lower() in _TS_NAMES and self.Ts is None:
            try:
                self.Ts = float(np.asarray(value, dtype=float).ravel()[0])
            except (TypeError, ValueError, IndexError):
                pass

    def dspace(self, path: str, rec: dict[str, Any]) -> None:
        """Collect a ControlDesk recording: time ``X.Data``, signals ``Y(i).Name``, ``.Data``."""
        X = rec["X"][0] if isinstance(rec["X"], list) else rec["X"]
        t = _vector(X.get("Data") if isinstance(X, dict) else None)
        if t is not None:
            self.cols.append(("t", f"{path}.X.Data", "s", t))
        Y = rec["Y"] if isinstance(rec["Y"], list) else [rec["Y"]]
        for i, y in enumerate(Y):
            if not isinstance(y, dict):
                continue
            full = _text(y.get("Name")) or f"{path}.Y({i + 1})"
            name, unit = split_header(full.replace("\\", "/").rsplit("/", 1)[-1])
            a = _vector(y.get("Data"))
            if a is not None:
                self.cols.append((name, full, _text(y.get("Unit")) or unit, a))

    def table(self, source: str) -> LogTable:
        """Return the columns as a table: names made unique, other lengths unusable."""
        if not self.cols:
            raise IdentificationError(f"log {source!r}: no vector variable in the MAT file")
        tnames = [i for i, c in enumerate(self.cols) if c[0].lower() in ("t", "time")]
        lengths = [c[3].size for c in self.cols]
        n = lengths[tnames[0]] if tnames else max(set(lengths), key=lengths.count)
        leaves = [c[0].lower() for c in self.cols]
        table = LogTable(source, {}, {}, Ts=self.Ts)
        for (leaf, full, unit, a) in self.cols:
            name = leaf if leaves.count(leaf.lower()) == 1 else full
            if table.find(name) is not None:
                continue  # the same variable reached twice
            table.headers[name], table.units[name] = full, unit
            table.values[name] = a if a.size == n else np.full(n, np.nan)
            if a.size != n:
                table.unusable[name] = f"has {a.size} samples, the log {n}"
        return table


def read_mat_table(path: str | os.PathLike[str]) -> LogTable:
    """Read the vector variables of a MAT file as columns (module docstring).

    Raises
    ------
    IdentificationError
        No such file, not a MAT file, no vector variable in it.
    """
    p = Path(path)
    if not p.is_file():
        raise IdentificationError(f"log {str(p)!r}: no such file")
    tree = _read_hdf5(p) if _is_hdf5(p) else _read_v5(p)
    c = _Collector()
    for k, v in tree.items():
        if not k.startswith("__"):
            c.walk(k, v)
    return c.table(str(p))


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
