"""The JSON every benchmark writes (``benchmarks/results/<name>.json``) and its schema.

Each script adds ``--json PATH`` (default ``benchmarks/results/<script>.json``) and ``--quick``
(tiny settings, for the tests) with :func:`add_arguments`, builds a :class:`Results` before it
measures and calls :meth:`Results.write` after: the machine (CPU model, cores, load average at
start and end, Python, platform), the library versions, the date, the command, the settings and
one entry per case (median and p99 of its samples, the number of samples, and where a contender
was measured in the same run its name and the ratio of the medians). ``docs/performance.md`` is
rendered from these files by ``benchmarks/render.py``, which refuses a file lacking a key of
:data:`REQUIRED` (:func:`validate`).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import shlex
import subprocess
import sys
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
SCHEMA = 1

#: the keys a results file must have, at the top, in ``machine`` and in each case
REQUIRED = ("schema", "benchmark", "quick", "interleaved", "date", "date_end", "command",
            "settings", "machine", "versions", "cases")
REQUIRED_MACHINE = ("cpu", "cores", "load_start", "load_end", "python", "platform")
REQUIRED_CASE = ("name", "unit", "median", "p99", "samples", "contender", "ratio")

#: distributions whose versions every file records (None when not installed)
LIBRARIES = ("mpc_muscle", "numpy", "scipy", "numba", "osqp", "daqp", "casadi")


def add_arguments(ap: argparse.ArgumentParser, name: str) -> None:
    """Add ``--json PATH`` (default ``benchmarks/results/<name>.json``) and ``--quick``."""
    ap.add_argument("--json", default=str(RESULTS / f"{name}.json"), metavar="PATH",
                    help=f"where the results go as JSON (default benchmarks/results/{name}.json)")
    ap.add_argument("--quick", action="store_true",
                    help="tiny settings (seconds): checks that the script runs, figures "
                         "meaningless")


def cpu_model() -> str:
    """The CPU model name (``/proc/cpuinfo``), else what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages, or None where the system has none."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def versions(extra: Iterable[str] = ()) -> dict[str, str | None]:
    """Installed versions of :data:`LIBRARIES` and ``extra`` (None: not installed)."""
    out: dict[str, str | None] = {}
    for dist in (*LIBRARIES, *extra):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def _commit() -> str | None:
    try:
        res = subprocess.run(["git", "rev-parse", "HEAD"], cwd=HERE, capture_output=True,
                             text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() or None


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


def _num(x: Any) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


class Results:
    """The results of one benchmark run, written as JSON by :meth:`write`.

    ``name`` is the script's name (``bench_rig``), ``args`` its parsed arguments (stored as
    the settings, without ``json``); ``interleaved`` says whether contenders were timed
    interleaved in one process; ``extra_versions`` adds distributions to the versions.
    """

    def __init__(self, name: str, args: argparse.Namespace, *, interleaved: bool,
                 extra_versions: Iterable[str] = (), note: str = "") -> None:
        settings = {k: v for k, v in vars(args).items() if k != "json"}
        self.path = Path(args.json)
        self.doc: dict[str, Any] = {
            "schema": SCHEMA, "benchmark": name, "quick": bool(getattr(args, "quick", False)),
            "interleaved": bool(interleaved), "note": note, "date": _now(), "date_end": None,
            "command": shlex.join(["python", f"benchmarks/{name}.py", *sys.argv[1:]]),
            "commit": _commit(), "settings": settings,
            "machine": {"cpu": cpu_model(), "cores": os.cpu_count(),
                        "load_start": load_average(), "load_end": None,
                        "python": platform.python_version(), "platform": platform.platform()},
            "versions": versions(extra_versions), "cases": [], "figures": {}}

    def case(self, name: str, samples: Any = None, *, unit: str = "us",
             median: float | None = None, p99: float | None = None,
             contender: str | None = None, **extra: Any) -> dict[str, Any]:
        """Record a case: ``samples`` in ``unit`` (median and p99 computed), or given values.

        ``contender`` names another case of this run; :meth:`write` adds the ratio of this
        case's median to the contender's. ``extra`` values (floats, ints, strings) are kept.
        """
        n = 0
        if samples is not None:
            s = np.asarray(samples, dtype=float).ravel()
            s = s[np.isfinite(s)]
            n = int(s.size)
            if n:
                median, p99 = float(np.median(s)), float(np.percentile(s, 99))
        entry = {"name": name, "unit": unit, "median": _num(median), "p99": _num(p99),
                 "samples": n, "contender": contender, "ratio": None}
        for k, v in extra.items():
            entry[k] = _num(v) if isinstance(v, (float, np.floating)) else \
                int(v) if isinstance(v, (np.integer, np.bool_)) else v
        self.doc["cases"].append(entry)
        return entry

    def figure(self, key: str, value: float | None, unit: str) -> None:
        """Record a derived figure (an overhead, a throughput) under ``key``."""
        self.doc["figures"][key] = {"value": _num(value), "unit": unit}

    def write(self) -> Path:
        """Fill the ratios, the end date and load; validate; write the JSON (atomically)."""
        by_name = {c["name"]: c for c in self.doc["cases"]}
        for c in self.doc["cases"]:
            other = by_name.get(c["contender"]) if c["contender"] else None
            if c["contender"] and other is None:
                raise ValueError(f"case {c['name']!r}: contender {c['contender']!r} is not a "
                                 f"case of this run")
            if other is not None and c["median"] is not None and other["median"]:
                c["ratio"] = c["median"] / other["median"]
        self.doc["date_end"] = _now()
        self.doc["machine"]["load_end"] = load_average()
        validate(self.doc, str(self.path))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps(self.doc, indent=1, sort_keys=False) + "\n", encoding="utf-8")
        os.replace(tmp, self.path)
        print(f"results: {self.path}")
        return self.path


def validate(doc: Any, where: str = "results") -> dict[str, Any]:
    """Return ``doc`` if it has every key of the schema; else raise ValueError naming them."""
    if not isinstance(doc, dict):
        raise ValueError(f"{where}: a results file holds a JSON object, not "
                         f"{type(doc).__name__}")
    missing = [k for k in REQUIRED if k not in doc]
    machine = doc.get("machine")
    if isinstance(machine, dict):
        missing += [f"machine.{k}" for k in REQUIRED_MACHINE if k not in machine]
    cases = doc.get("cases")
    if isinstance(cases, list):
        for i, c in enumerate(cases):
            if not isinstance(c, dict):
                missing.append(f"cases[{i}] (not an object)")
                continue
            missing += [f"cases[{i}].{k}" for k in REQUIRED_CASE if k not in c]
    if missing:
        raise ValueError(f"{where}: lacks the schema key(s) {', '.join(missing)}")
    if doc["schema"] != SCHEMA:
        raise ValueError(f"{where}: schema {doc['schema']!r}, this renderer reads {SCHEMA}")
    if not isinstance(cases, list) or not isinstance(machine, dict):
        raise ValueError(f"{where}: 'cases' must be a list and 'machine' an object")
    return doc
