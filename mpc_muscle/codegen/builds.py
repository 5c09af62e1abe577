"""``load(directory)``: a compiled export back as a controller, without exporting again.

``mpc-muscle export NAME --out DIR --compile`` (or :meth:`Export.compile
<mpc_muscle.codegen.export.Export.compile>`) leaves in ``DIR`` the sources, the library
``build/libNAME-DIGEST.so`` and its record ``build/NAME.build.json`` (:data:`BUILD_RECORD
<mpc_muscle.codegen.export.BUILD_RECORD>`: the library's file, the SHA-256 of each source, the
sampling period, bounds, preview and output). :func:`load` reads the record, refuses a build
whose sources changed since it was compiled (the library would not be the code beside it),
and returns the :class:`~mpc_muscle.codegen.compiled.CompiledController`.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from .._io import sha256_hex
from .compiled import CompiledController
from .cwriter import c_ident
from .export import BUILD_RECORD, Export

__all__ = ["load"]

_SUFFIX = BUILD_RECORD.format(name="")


def load(directory: str | os.PathLike[str], name: str | None = None) -> CompiledController:
    """Load the compiled controller ``name`` from ``directory`` (a build of ``export --compile``).

    Parameters
    ----------
    directory : path
        The ``--out`` folder of ``mpc-muscle export --compile``.
    name : str, optional
        The C prefix (``--name``); needed only when the folder holds several builds.

    Returns
    -------
    CompiledController
        ``step(y, r)`` / ``reset()`` like the exported controller (``export.controller`` is
        None: the Python controller is not rebuilt).

    Raises
    ------
    ValueError
        No build in ``directory`` (or none called ``name``), several and no ``name``, a record
        that cannot be read, a missing library or source, or sources changed since the build.
    """
    d = Path(directory).resolve()
    build = d / "build"
    if name is not None:
        c_ident(name)
    found = sorted(p.name[: -len(_SUFFIX)] for p in build.glob(f"*{_SUFFIX}")) \
        if build.is_dir() else []
    how = "write one with: mpc-muscle export NAME --out DIR --compile"
    if name is None:
        if not found:
            raise ValueError(f"directory: no compiled export in {d} (no build/*{_SUFFIX}); {how}")
        if len(found) > 1:
            raise ValueError(f"directory: {d} holds the builds {', '.join(found)}: give name")
        name = found[0]
    elif name not in found:
        raise ValueError(f"name: no build {name!r} in {d} (found: {', '.join(found) or 'none'}); "
                         f"{how}")
    record = _read_record(build / BUILD_RECORD.format(name=name))
    files = {}
    for fname, digest in record["sources"].items():
        p = d / fname
        if not p.is_file():
            raise ValueError(f"directory: {p.name}, a source of the build {name!r}, is missing "
                             f"from {d}")
        if sha256_hex(p.read_bytes()) != digest:
            raise ValueError(f"directory: {p.name} changed since the build {name!r} was "
                             f"compiled (the library is not this code): compile it again")
        files[fname] = p
    lib = build / record["library"]
    if not lib.is_file() or lib.parent != build:
        raise ValueError(f"directory: the library {record['library']} of the build {name!r} is "
                         f"missing from {build}")
    header = files.pop(f"{name}.h")
    exp = Export(name, d, header, tuple(files.values()), int(record["table_bytes"]),
                 int(record["preview"]), str(record["output"]), str(record["solver"]), None,
                 float(record["Ts"]), float(record["u_min"]), float(record["u_max"]))
    return CompiledController(exp, lib)


def _read_record(path: Path) -> dict[str, Any]:
    """Return the build record at ``path``, checked (ValueError naming what is wrong)."""
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"directory: the build record {path} cannot be read ({exc})") from None
    need = ("name", "library", "sources", "table_bytes", "preview", "output", "solver", "Ts",
            "u_min", "u_max")
    missing = [k for k in need if not isinstance(record, dict) or k not in record]
    if missing or record.get("format") != 1:
        raise ValueError(f"directory: {path} is not a build record of this version (format 1 "
                         f"with {', '.join(need)}; missing: {', '.join(missing) or 'none'})")
    name = path.name[: -len(_SUFFIX)]
    srcs = record["sources"]
    if (record["name"] != name or not isinstance(srcs, dict) or f"{name}.h" not in srcs
            or record["output"] not in ("voltage", "mode")
            or not math.isfinite(float(record["Ts"])) or float(record["Ts"]) <= 0
            or Path(str(record["library"])).name != record["library"]
            or any(Path(str(f)).name != f for f in srcs)):
        raise ValueError(f"directory: {path} is not a consistent build record (name, sources, "
                         f"output, Ts or library out of place)")
    return dict(record)
