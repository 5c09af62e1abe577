"""Verbs that run closed loops: ``compare``, ``simulate`` and ``sweep``."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ..metrics import METRICS, metric_keys
from . import progress
from .commands import existing_file

__all__ = ["METRIC_UNITS", "SIM_KEYS", "aliased", "cmd_compare", "cmd_simulate", "cmd_sweep",
           "read_sim_toml", "reference_checks", "reported_warnings", "warn_long"]

#: the keys of a ``simulate --config`` TOML file and their types
SIM_KEYS = {"controller": str, "load": float, "duration": float, "reference": str,
            "offset": float, "amplitude": float, "frequency": float, "seed": int,
            "skip": float, "out": str, "name": str}
#: label, scale and shown unit of each metric of :meth:`mpc_muscle.sim.Run.metrics` as
#: ``simulate`` prints it (from the one table, :data:`mpc_muscle.metrics.METRICS`)
METRIC_UNITS = {m.key: (m.label, m.scale, m.shown_unit) for m in METRICS}


@contextmanager
def reported_warnings(every: bool = True) -> Iterator[None]:
    """Print each warning raised in the block once, as it is raised, on stderr.

    One line each: ``mpc-muscle: warning: Category: message``, no source line, once per
    distinct message. ``every``: show every warning category (the filters are set to
    ``"always"``); otherwise the filters in force decide (e.g. library ``DeprecationWarning``
    stays hidden), as :func:`mpc_muscle.cli.main` runs every verb.
    """
    seen: set[str] = set()

    def show(message: Warning | str, category: type[Warning], filename: str, lineno: int,
             file: Any = None, line: str | None = None) -> None:
        text = f"mpc-muscle: warning: {category.__name__}: {message}"
        if text not in seen:
            seen.add(text)
            sys.stderr.write(text + "\n")

    with warnings.catch_warnings():
        if every:
            warnings.simplefilter("always")
        warnings.showwarning = show
        yield


def warn_long(duration: float, Ts: float) -> None:
    """Warn (``MpcMuscleWarning``) on more than an hour of simulated time (milliseconds?)."""
    from .._validate import long_duration
    from ..exceptions import MpcMuscleWarning

    text = long_duration(duration, Ts)
    if text:
        warnings.warn(text, MpcMuscleWarning, stacklevel=2)


def cmd_compare(args: argparse.Namespace) -> int:
    """Thesis controllers on the virtual rig, no load and 3.5 kg (Tables 5.2 + 5.4)."""
    from ..configs import resolve
    from ..experiments import CONFIGURATIONS, compare

    names = list(dict.fromkeys(args.controllers)) if args.controllers else None
    n_runs = len(args.loads) * len(names if names is not None else CONFIGURATIONS)
    warn_long(args.duration, min(resolve(n).Ts for n in (names or CONFIGURATIONS)))
    with progress.counting(n_runs, "compare", "run", progress.enabled(args)) as bar:
        res = compare(args.duration, None if args.no_output else args.out, loads=args.loads,
                      controllers=names, seed=args.seed, figures=not args.no_figures,
                      error_scale=args.error_scale, progress=progress.run_ticker(bar))
    if args.json:
        print(json.dumps(res.to_dict(), indent=1))
        return 0
    print(f"thesis sine 0.2 Hz, 25 mm (offset 95 mm, 75 mm under load), {args.duration:g} s "
          f"per run, metrics from t = {min(5.0, args.duration / 2):g} s")
    print(res.table())
    rates = sorted({resolve(n).Ts for n in (names or CONFIGURATIONS)})
    if len(rates) > 1:
        print(f"rank rows only within one load and one Ts: the controllers run at Ts "
              f"{' and '.join(f'{t:g}' for t in rates)} s, and a faster loop sees the valves' "
              "lag less (report.html groups and ranks them so)")
    if res.warning_records:
        from ..report_notes import warning_expectation

        verdicts = [warning_expectation(*r) for r in res.warning_records]
        n_ok = sum(ok for ok, _ in verdicts)
        why = next((w for ok, w in verdicts if ok), "")
        print(f"warnings above: {len(verdicts)}, {n_ok} expected"
              + (f" ({why.split(':')[0]})" if n_ok else "")
              + ("; the others are not: read them" if n_ok < len(verdicts) else ""))
    if not args.no_output:
        print(f"wrote {len(res.files)} files to {args.out} (compare.csv, compare.json, runs/, "
              f"figures) in {res.wall_time:.1f} s")
        print(f"read first: {Path(args.out) / 'report.html'} (each table ranked within its load "
              "and Ts, what every column means, the warnings and whether they are expected)")
    return 0


def read_sim_toml(path: str) -> dict[str, object]:
    """Return the ``simulate`` options of TOML file ``path``, each converted to its type.

    The keys may sit under ``[simulate]``; a missing file (``--config: no such file ...``), an
    unknown key, a value of the wrong type or a file that is not TOML is a ``ValueError`` naming
    the file (units as for the flags: [kg], [s], [mm], [Hz]).
    """
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    try:
        with open(existing_file(path, "--config"), "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    data = data.get("simulate", data)
    opts: dict[str, object] = {}
    for k, v in data.items():
        if k not in SIM_KEYS:
            raise ValueError(f"{path}: unknown key {k!r}; allowed: "
                             f"{', '.join(SIM_KEYS)}")
        try:
            opts[k] = SIM_KEYS[k](v)
        except (TypeError, ValueError):
            raise ValueError(f"{path}: {k} = {v!r} is not a "
                             f"{SIM_KEYS[k].__name__}") from None
    return opts


def aliased(kind: str, frequency: float, Ts: float) -> bool:
    """Return whether a periodic reference (sine, rectangle) is at / above Nyquist ``1/(2 Ts)``.

    Sampled every ``Ts`` [s] it is then an alias (at the Nyquist frequency itself, a sine
    sampled at its zero crossings is constant), and tracking metrics say nothing of it.
    """
    return kind in ("sine", "rectangle") and frequency >= 1.0 / (2.0 * Ts)


def reference_checks(ref: Any, kind: str, frequency: float, Ts: float, duration: float,
                     load: float, valves: str) -> list[tuple[str, type[Warning]]]:
    """Return ``(message, category)`` of a reference beyond the rig's reach or above Nyquist.

    The rig's reach is its friction-free static displacement [mm] at 0 MPa and at the supply
    pressure under ``load`` [kg] (:func:`mpc_muscle.rig.load.static_displacement`); the
    Nyquist frequency is ``1 / (2 Ts)`` [Hz] of the controller's period (sine, rectangle).
    Categories: :class:`~mpc_muscle.exceptions.ReachWarning`, ``MpcMuscleWarning``.
    """
    import numpy as np

    from ..exceptions import MpcMuscleWarning, ReachWarning
    from ..rig import VirtualRig
    from ..rig.load import static_displacement

    out: list[tuple[str, type[Warning]]] = []
    nyquist = 1.0 / (2.0 * Ts)
    if aliased(kind, frequency, Ts):
        out.append((f"reference frequency {frequency:g} Hz is at or above the Nyquist frequency "
                   f"{nyquist:g} Hz of Ts = {Ts:g} s: the controller sees an alias, so the "
                    f"metrics do not measure tracking of the {frequency:g} Hz {kind} (they "
                    f"compare the sampled, aliased reference)", MpcMuscleWarning))
    rig = VirtualRig(load_kg=load, Ts=Ts, valves=valves, physics="python")
    try:
        lo = static_displacement(rig.params, load, 0.0)
        hi = static_displacement(rig.params, load, rig.supply_pressure)
    except ValueError as exc:
        return [*out, (f"the rig's reach is unknown under {load:g} kg ({exc})", ReachWarning)]
    r = ref(np.arange(round(duration / Ts) + 1) * Ts)
    r_lo, r_hi = float(np.min(r)), float(np.max(r))
    if r_lo < lo or r_hi > hi:
        out.append((f"reference {r_lo:.4g} .. {r_hi:.4g} mm leaves the rig's reach {lo:.4g} .. "
                   f"{hi:.4g} mm (static displacement at 0 and {rig.supply_pressure:g} MPa "
                   f"under {load:g} kg)", ReachWarning))
    return out


_TIMING = metric_keys("timing")


def _print_metrics(m: dict[str, float]) -> None:
    for k, v in m.items():
        label, scale, unit = METRIC_UNITS.get(k, (k, 1.0, ""))
        digits = 3 if k in _TIMING else 6  # a machine's timing: 3 figures
        value = f"{v * scale:.{digits}g}" if isinstance(v, float) else f"{v}"
        print(f"  {label:<18} {value:>10} {unit}".rstrip())


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run one configuration from flags or a TOML file (flags given explicitly win)."""
    from .._validate import file_name
    from ..experiments import configuration, file_key, run_configuration
    from ..plotting import plot_tracking
    from ..references import THESIS_AMPLITUDE, THESIS_FREQUENCY, shaped_reference, thesis_offset

    opts: dict[str, Any] = dict(read_sim_toml(args.config)) if args.config else {}
    for k in SIM_KEYS:
        v = getattr(args, k, None)
        if v is not None:
            opts[k] = v
    c = configuration(str(opts.get("controller", "PI")))
    load = float(opts.get("load", 0.0))
    if load < 0:
        raise ValueError(f"load must be >= 0 kg, got {load}")
    duration = float(opts.get("duration", 30.0))
    if not duration > 0:
        raise ValueError(f"duration must be > 0 s, got {duration:g}")
    off = float(opts.get("offset", thesis_offset(load)))
    amp = float(opts.get("amplitude", THESIS_AMPLITUDE))
    freq = float(opts.get("frequency", THESIS_FREQUENCY))
    kind = str(opts.get("reference", "sine"))
    ref = shaped_reference(kind, off, amp, freq)
    seed = int(opts.get("seed", 1))
    skip = float(opts.get("skip", min(5.0, duration / 2)))
    out = opts.get("out")   # the files' stem checked before the run (the one name rule)
    stem = None if not out else Path(str(out)) / file_name(
        str(opts.get("name", f"{c.name}_load{file_key(load)}")), "name")
    with reported_warnings():
        warn_long(duration, c.Ts)
        for text, category in reference_checks(ref, kind, freq, c.Ts, duration, load,
                                               c.valves):
            warnings.warn(text, category, stacklevel=1)
        run = run_configuration(c, load, duration, reference=ref, seed=seed)
    m = run.metrics(skip=skip)
    files: list[Path] = []
    if stem is not None:
        files.extend(run.save(stem))
        files.extend(plot_tracking({c.name: run}, stem, title=f"{c.label}, load {load:g} kg"))
    if args.json:
        print(json.dumps({k: m[k] for k in m}, indent=1))
        return 0
    print(f"{c.label}; load {load:g} kg; reference {kind} offset {off:g} mm, amplitude {amp:g} "
          f"mm, {freq:g} Hz; {duration:g} s, metrics from t = {skip:g} s"
          + (f"; ALIASED: {freq:g} Hz is at or above the Nyquist frequency {0.5 / c.Ts:g} Hz, "
             f"the metrics do not measure tracking of it" if aliased(kind, freq, c.Ts) else ""))
    _print_metrics(m)
    if files:
        print("wrote " + ", ".join(str(f) for f in files))
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run ``mpc-muscle sweep`` (:func:`mpc_muscle.sweep.run_from_args`), bar only on a TTY.

    Exit status 1 when any configuration failed (the CSV is written either way).
    """
    from .. import sweep

    args.no_progress = not progress.enabled(args)
    return int(sweep.run_from_args(args))
