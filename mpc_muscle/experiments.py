"""The thesis controller comparisons as data, and ``compare`` (Tables 5.2 + 5.4 on the rig).

Each configuration (:class:`~mpc_muscle.configs.ControllerConfig`, :data:`CONFIGURATIONS`)
names one controller with the thesis settings (chapter 5), the sampling period and the valves
it needs; :func:`run_configuration` runs it on the virtual rig
against the thesis sine (0.2 Hz, 25 mm amplitude, offset 95 mm; 75 mm under load, section
5.6.4) and :func:`compare` runs all of them for each load, writes one tidy CSV, every run
(``Run.save``) and the figures, and returns the table.

Operating point of the nominal models. The catalogue entries are the printed transfer
functions with the operating point of their identification as data
(``[model.operating_point]``). Read literally (``y_op = 0``), their finite DC gains cap the
displacement they can predict (G3: 8.29 mm/V, i.e. 83 mm at 10 V; G4: 4.17 mm/V, 42 mm) below
the 95 mm offset the thesis tracked with them, so they must have been identified in deviation
variables: the catalogue records ``y_op`` = 95 mm (``NOMINAL_Y_OP``, the no-load operating
point; the same value under load, the model stays the no-load one) with that provenance, and
everything loads them with ``mm.catalog.load(name)``; ``nominal(name, y_op=0.0)`` gives the
literal model (see ``docs/findings.md``).
"""

from __future__ import annotations

import csv
import io
import json
import time
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ._io import atomic_write_text
from ._validate import one_of
from .configs import NOMINAL_Y_OP, RELAY_BAND, THESIS, ControllerConfig, nominal, resolve
from .metrics import metric, metric_keys
from .references import (
    THESIS_AMPLITUDE,
    THESIS_FREQUENCY,
    THESIS_OFFSET_LOADED,
    THESIS_OFFSET_NO_LOAD,
    thesis_offset,
    thesis_sine,
)
from .rig import VirtualRig
from .sim import STARTUP_SKIP, Run, simulate

__all__ = ["CONFIGURATIONS", "METRIC_KEYS", "NOMINAL_Y_OP", "RELAY_BAND", "SKIP",
           "THESIS_AMPLITUDE", "THESIS_FREQUENCY", "Comparison", "Configuration", "compare",
           "configuration", "file_key", "format_table", "nominal", "run_configuration",
           "thesis_offset", "thesis_sine", "tidy_csv"]

#: reference offset [mm] per load [kg] (sections 5.2 and 5.6.4)
THESIS_OFFSET = {0.0: THESIS_OFFSET_NO_LOAD, 3.5: THESIS_OFFSET_LOADED}
#: seconds left out of the metrics at the start (the start-up from rest at 0 mm)
SKIP = STARTUP_SKIP
#: the metrics of the compare tables (Tables 5.2 + 5.4 and the machine's step times; not the
#: solver diagnostics), from the one table :data:`mpc_muscle.metrics.METRICS`
METRIC_KEYS = metric_keys("error", "valve", "timing")


#: the configurations ``compare`` runs (every thesis configuration of :mod:`~mpc_muscle.configs`
#: but MRAC, which the thesis did not include in Tables 5.2 / 5.4)
CONFIGURATIONS: dict[str, ControllerConfig] = {k: v for k, v in THESIS.items() if k != "MRAC"}
#: old name of :class:`~mpc_muscle.configs.ControllerConfig`
Configuration = ControllerConfig


def configuration(name: str | ControllerConfig) -> ControllerConfig:
    """Return the configuration called ``name`` (see :func:`mpc_muscle.configs.resolve`)."""
    return resolve(name)


def run_configuration(config: Configuration | str, load_kg: float = 0.0,
                      duration: float = 30.0, *, reference: Any = None, seed: int = 1,
                      y_op: float | None = None, **rig_kwargs: Any) -> Run:
    """Run one configuration on ``VirtualRig(load_kg, Ts, valves)`` for ``duration`` [s].

    ``reference`` defaults to :func:`thesis_sine` for the load; ``seed`` seeds the rig noise;
    ``y_op`` [mm] overrides the catalogue operating point of the nominal model.
    """
    c = resolve(config)
    rig = VirtualRig(load_kg=load_kg, Ts=c.Ts, valves=c.valves, seed=seed, **rig_kwargs)
    ref = thesis_sine(load_kg) if reference is None else reference
    ctrl = c.build(y_op)
    model = getattr(ctrl, "model", None)
    used = getattr(getattr(model, "arx", model), "y_op", None)
    return simulate(rig, ctrl, ref, duration, seed=seed,
                    config={"configuration": c.name, "label": c.label, "source": c.source,
                            "nominal_y_op": used})


def _load_key(load: float) -> str:
    return f"{float(load):g}"


def file_key(load: float) -> str:
    """Load [kg] as a file-name part without dots (``3.5`` -> ``3p5``)."""
    return _load_key(load).replace(".", "p")


@dataclass
class Comparison:
    """Result of :func:`compare`: ``rows`` (one dict per controller and load), the runs, files.

    ``rows`` entries: ``controller``, ``label``, ``load_kg``, the :data:`METRIC_KEYS`.
    ``warnings``: each warning raised by a run, as ``"<configuration>, load <kg> kg:
    <Category>: <message>"`` (also emitted as a Python warning, and listed in the report).
    """

    rows: list[dict[str, Any]]
    runs: dict[tuple[str, float], Run]
    files: list[Path] = field(default_factory=list)
    wall_time: float = 0.0
    warnings: list[str] = field(default_factory=list)
    #: the warnings as ``(configuration, load [kg], "<Category>: <message>")``
    warning_records: list[tuple[str, float, str]] = field(default_factory=list)

    def to_dict(self) -> dict[str, dict[str, dict[str, float]]]:
        """Return ``{controller: {load [kg] as str: {metric: value}}}`` (the ``--json`` object)."""
        out: dict[str, dict[str, dict[str, float]]] = {}
        for r in self.rows:
            out.setdefault(r["controller"], {})[_load_key(r["load_kg"])] = {
                k: r[k] for k in METRIC_KEYS}
        return out

    def table(self) -> str:
        """Text table like Tables 5.2 + 5.4 (errors [mm], Supply time [s], step times [ms])."""
        return format_table(self.rows)


def format_table(rows: Iterable[Mapping[str, Any]]) -> str:
    """Rows of :class:`Comparison` as a fixed-width text table.

    Each row names its controller's sampling period ``Ts`` [s]: the configurations run at
    different rates (PI, PI-retuned and MPC-1pt at 0.01 s, the others, PI-Ts0.1 among them,
    at 0.1 s), and a faster loop's errors are not comparable with a slower one's.
    """
    head = (f"{'controller':<14} {'load':>5} {'Ts':>5} {'mean':>7} {'max':>7} {'RMS':>7} "
            f"{'Supply':>7} {'switch':>6} {'med':>7} {'p99':>7}")
    units = (f"{'':<14} {'[kg]':>5} {'[s]':>5} {'[mm]':>7} {'[mm]':>7} {'[mm]':>7} {'[s]':>7} "
             f"{'':>6} {'[ms]':>7} {'[ms]':>7}")
    lines = [head, units, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['controller']:<14} {r['load_kg']:>5g} {r['Ts']:>5g} "
                     f"{r['mean_abs_error']:>7.2f} "
                     f"{r['max_abs_error']:>7.2f} {r['rms_error']:>7.2f} "
                     f"{r['supply_time']:>7.1f} {r['switches']:>6d} "
                     f"{r['step_time_median'] * 1e3:>7.3f} {r['step_time_p99'] * 1e3:>7.3f}")
    return "\n".join(lines)


def tidy_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """Rows as CSV text with units in the header."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    shown = [metric(k) for k in METRIC_KEYS]
    w.writerow(["controller", "label", "load [kg]", "Ts [s]"]
               + [f"{m.key} [{m.unit}]" if m.unit else m.key for m in shown])
    for r in rows:
        w.writerow([r["controller"], r["label"], r["load_kg"], r["Ts"]]
                   + [int(r[m.key]) if m.fmt == "d" else repr(float(r[m.key])) for m in shown])
    return buf.getvalue()


def _write_outputs(res: Comparison, outp: Path, confs: Sequence[ControllerConfig],
                   loads: Sequence[float], *, figures: bool, report: bool,
                   settings: Mapping[str, Any], error_scale: str = "load") -> None:
    """Write the tables, runs, figures and report of ``res`` to ``outp`` as one unit.

    Everything is computed in memory first; each file is written atomically; the report,
    which records the digests of the tables, comes last.
    """
    csv_text = tidy_csv(res.rows)
    json_text = json.dumps(res.to_dict(), indent=1)
    page = None
    if report:
        from . import report as rp

        page = rp.build_report(
            res.rows, res.runs, confs, loads=loads, skip=float(settings["skip"]),
            settings=rp.settings_summary(float(settings["duration"]), int(settings["seed"]),
                                         loads, float(settings["skip"]), settings["y_op"]),
            figures=figures, warnings=res.warning_records, error_scale=error_scale,
            files=["runs/<controller>_load<kg>.csv + .json"]
            + ([f"compare_{g}_load{file_key(x)}.png + .pdf" for x in loads
                for g in ("proportional", "onoff") if any(c.valves == g for c in confs)]
               if figures else []),
            digests={"compare.csv": rp.sha256_text(csv_text),
                     "compare.json": rp.sha256_text(json_text)})
    res.files.append(atomic_write_text(outp / "compare.csv", csv_text))
    res.files.append(atomic_write_text(outp / "compare.json", json_text))
    for (name, load), run in res.runs.items():
        res.files.extend(run.save(outp / "runs" / f"{name}_load{file_key(load)}"))
    if figures:
        from .plotting import plot_tracking
        for load in loads:
            for group in ("proportional", "onoff"):
                chosen = {c.name: res.runs[(c.name, float(load))] for c in confs
                          if c.valves == group}
                if chosen:
                    res.files.extend(plot_tracking(
                        chosen, outp / f"compare_{group}_load{file_key(load)}",
                        title=f"thesis controllers on the virtual rig, load {load:g} kg"))
    if page is not None:
        res.files.append(atomic_write_text(outp / "report.html", page))


def _run_recording(c: ControllerConfig, load: float, duration: float, seed: int,
                   y_op: float | None, records: list[tuple[str, float, str]]) -> Run:
    """Run ``c`` at ``load`` [kg]; append its warnings to ``records`` and emit each once.

    The warnings are caught while the run lasts (each distinct one recorded as
    ``(configuration, load [kg], "<Category>: <message>")``) and emitted again afterwards for
    the caller of :func:`compare` as ``"<configuration>, load <kg> kg: <message>"``, so the
    filters in force there apply as usual.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run = run_configuration(c, load, duration, seed=seed, y_op=y_op)
    seen: dict[str, tuple[str, type[Warning]]] = {}
    for w in caught:
        seen.setdefault(f"{w.category.__name__}: {w.message}", (str(w.message), w.category))
    for text, (message, category) in seen.items():
        records.append((c.name, load, text))
        # at the caller of compare, naming the run it came from
        warnings.warn(f"{c.name}, load {load:g} kg: {message}", category, stacklevel=3)
    return run


def compare(duration: float = 30.0, out: str | Path | None = "out/compare",
            loads: Sequence[float] = (0.0, 3.5), controllers: Sequence[str] | None = None, *,
            seed: int = 1, skip: float = SKIP, y_op: float | None = None,
            figures: bool = True, report: bool = True, error_scale: str = "load",
            progress: Callable[[str, float], None] | None = None) -> Comparison:
    """Run the thesis controllers on the rig for each load (Tables 5.2 + 5.4).

    Parameters
    ----------
    duration : float
        Length of each run [s] (default 30 s).
    out : path or None
        Folder for ``compare.csv`` (tidy), ``compare.json``, each run's CSV + JSON, the
        figures (PNG + PDF) and ``report.html`` (:mod:`mpc_muscle.report`); None writes
        nothing.
    loads : sequence of float
        Loads [kg].
    controllers : sequence of str, optional
        Names from :data:`CONFIGURATIONS` (default all).
    seed : int
        Rig noise seed.
    skip : float
        Start-up left out of the metrics [s] (``min(skip, duration / 2)``).
    y_op : float, optional
        Operating point of the nominal models [mm] (default: each catalogue entry's).
    figures : bool
        Write the figures (and embed them in the report).
    report : bool
        Write ``report.html``: built before any file is written (a failing report writes
        nothing), written last with the SHA-256 of ``compare.csv`` and ``compare.json``
        (:func:`mpc_muscle.report.check_report`).
    error_scale : str
        Scale of the report's error panels: ``"load"`` (default) one scale for the panels of
        a load, ``"all"`` one for every load, ``"panel"`` each its own.
    progress : callable, optional
        Called as ``progress(name, load_kg)`` after each run (e.g. to tick a progress bar).
    """
    t0 = time.perf_counter()
    names = list(CONFIGURATIONS) if controllers is None else list(controllers)
    confs = [resolve(n) for n in names]
    if not loads:
        raise ValueError("loads must name at least one load [kg]")
    from .report_figures import ERROR_SCALES

    one_of("error_scale", error_scale, ERROR_SCALES)
    sk = min(float(skip), float(duration) / 2.0)
    rows: list[dict[str, Any]] = []
    runs: dict[tuple[str, float], Run] = {}
    records: list[tuple[str, float, str]] = []
    for load in loads:
        for c in confs:
            run = _run_recording(c, float(load), duration, seed, y_op, records)
            run.config["metrics_skip"] = sk
            runs[(c.name, float(load))] = run
            m = run.metrics(skip=sk)
            rows.append({"controller": c.name, "label": c.label, "load_kg": float(load),
                         "Ts": c.Ts, **{k: m[k] for k in METRIC_KEYS}})
            if progress is not None:
                progress(c.name, float(load))
    res = Comparison(rows, runs, warnings=[f"{n}, load {x:g} kg: {w}" for n, x, w in records],
                     warning_records=records)
    if out is not None:
        _write_outputs(res, Path(out), confs, loads, figures=figures, report=report,
                       settings={"duration": duration, "seed": seed, "skip": sk, "y_op": y_op},
                       error_scale=error_scale)
    res.wall_time = time.perf_counter() - t0
    return res
