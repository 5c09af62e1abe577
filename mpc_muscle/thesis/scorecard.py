"""The thesis scorecard: every row measured on one rig, judged, as a table, JSON or a page.

:func:`scorecard` runs the rows (all, or some) in one :class:`~.context.Context` (or, with
``jobs > 1``, their groups in worker processes, each with its own cache) and judges them
(:func:`~.card.verdict`). :func:`measure` and :func:`evaluate` give the project values alone,
for a candidate :class:`~mpc_muscle.rig.RigParameters` (a calibration's inner loop: one context
per candidate, so the rows share its runs).
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from .._validate import positive_int
from ..rig import RigParameters
from .card import VERDICTS, Measured, Row
from .context import SEED, Context, params_digest
from .registry import row, rows

__all__ = ["SCHEMA", "Scorecard", "evaluate", "measure", "probe_cause", "scorecard"]

#: version of the JSON layout
SCHEMA = 1


@dataclass
class Scorecard:
    """The judged rows (SPEC section 13) and how they were measured.

    Attributes
    ----------
    rows : list of dict
        One per row: ``id``, ``source``, ``quantity``, ``unit``, ``thesis``, ``project``,
        ``ratio``, ``verdict``, ``protocol``, ``study``, and ``claim``, ``kind``, ``detail``;
        ``citations`` and ``side`` for conflicting rows; ``cause`` unless reproduced.
    quick : bool
        The quick protocol ran.
    rig : str
        Digest of the rig parameters (:func:`~.context.params_digest`).
    version : str
        Package version.
    wall_time : float
        Wall time of the evaluation [s] (not part of the page: it varies run to run).
    seed : int
        The context's seed.
    """

    rows: list[dict[str, Any]]
    quick: bool = True
    rig: str = ""
    version: str = ""
    wall_time: float = 0.0
    seed: int = SEED
    meta: dict[str, Any] = field(default_factory=dict)

    def counts(self, predicted_only: bool = False) -> dict[str, int]:
        """Rows per verdict: ``{"reproduced": n, "direction": n, "not reproduced": n, ...}``.

        ``predicted_only``: leave out the rows the rig was calibrated to (``calibrated``).
        """
        out = {v: 0 for v in VERDICTS}
        for r in self.rows:
            if not (predicted_only and r.get("calibrated")):
                out[r["verdict"]] += 1
        return out

    def row(self, row_id: str) -> dict[str, Any]:
        """Return the entry of row ``row_id``; ``KeyError`` if it was not evaluated."""
        for r in self.rows:
            if r["id"] == row_id:
                return r
        raise KeyError(f"row {row_id!r} is not in this scorecard")

    def to_dict(self) -> dict[str, Any]:
        """``{"rows": [...], "counts": {...}, "quick", "rig", "version", "seed", ...}``."""
        return {"schema": SCHEMA, "rows": self.rows, "counts": self.counts(),
                "quick": self.quick, "rig": self.rig, "version": self.version,
                "seed": self.seed, "wall_time": round(self.wall_time, 2), **self.meta}

    def to_json(self, indent: int | None = 1) -> str:
        """Return the JSON text of :meth:`to_dict` (non-finite values as null)."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scorecard:
        """Inverse of :meth:`to_dict`."""
        if not isinstance(data, dict) or not isinstance(data.get("rows"), list):
            raise ValueError("data must be a scorecard dict with a 'rows' list")
        known = {"schema", "rows", "counts", "quick", "rig", "version", "seed", "wall_time"}
        return cls(rows=list(data["rows"]), quick=bool(data.get("quick", True)),
                   rig=str(data.get("rig", "")), version=str(data.get("version", "")),
                   wall_time=float(data.get("wall_time", 0.0)),
                   seed=int(data.get("seed", SEED)),
                   meta={k: v for k, v in data.items() if k not in known})

    @classmethod
    def from_json(cls, text: str) -> Scorecard:
        """Inverse of :meth:`to_json`."""
        return cls.from_dict(json.loads(text))

    def table(self) -> str:
        """Fixed-width text table: id, thesis, project, ratio, verdict (and the counts)."""
        from .render import text_table

        return text_table(self)

    def markdown(self) -> str:
        """Return the findings page (docs/findings.md) of this scorecard."""
        from .render import findings_page

        return findings_page(self)


def _version() -> str:
    from .. import __version__

    return __version__


def probe_cause(r: Row, m: Measured, ctx: Context) -> str:
    """Return the measured cause of row ``r`` not being reproduced: its probes, one by one.

    Each :class:`~.card.Probe` changes one thing (a rig parameter: the row measured again on
    that rig; or a protocol assumption: measured in ``ctx``) and reports the row's value and
    verdict with the change. Only the full protocol runs them (the quick one says so).
    """
    from .render import fmt

    if not r.probes:
        return m.cause
    if ctx.quick:
        return m.cause or "probes run in the full scorecard (mpc-muscle thesis)"
    parts = []
    for p in r.probes:
        if p.rig is not None:
            try:
                changed = p.rig(ctx.params if ctx.params is not None else RigParameters.load())
            except (TypeError, ValueError, AttributeError) as exc:
                parts.append(f"{p.text}: not applicable to this rig ({exc})")
                continue
            vctx = Context(changed, quick=ctx.quick, seed=ctx.seed,
                           duration=ctx.duration if ctx.duration_override else None)
            out = r.measure(vctx)
        else:
            vctx = ctx
            out = p.measure(ctx)  # type: ignore[misc]
        v = float(out.value if isinstance(out, Measured) else out)
        if isinstance(out, Measured) and not math.isfinite(v) and out.cause:
            parts.append(f"{p.text}: {out.cause}")
            continue
        ratio, word = r.verdict_of(v, vctx)
        unit = "" if r.unit == "-" else f" {r.unit}"
        extra = f", ratio {fmt(ratio)}" if ratio is not None else ""
        parts.append(f"{p.text}: {fmt(v, 4)}{unit} ({word}{extra})")
    head = f"{m.cause}. " if m.cause else ""
    return head + "one change at a time, measured: " + "; ".join(parts)


def _measure_ids(ids: Sequence[str], params: RigParameters | None, quick: bool, seed: int,
                 duration: float | None) -> list[tuple[str, Measured, str]]:
    """Measure ``ids`` in one fresh context, with the causes (the body of a worker task)."""
    ctx = Context(params, quick=quick, seed=seed, duration=duration)
    return [(i, ctx.measured(i), _cause(i, ctx)) for i in ids]


def _cause(row_id: str, ctx: Context) -> str:
    """Return the measured cause of row ``row_id`` in ``ctx`` unless it is reproduced."""
    r, m = row(row_id), ctx.measured(row_id)
    _, word = r.verdict_of(m.value, ctx)
    return "" if word in ("reproduced", "conflicting") else probe_cause(r, m, ctx)


def _die_with_parent(parent: int) -> None:  # pragma: no cover - runs in a worker
    """Worker initializer: end the worker when the process that started it ends."""
    try:
        from .._lifeline import die_with_parent
    except ImportError:
        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(1)
        threading.Thread(target=watch, daemon=True).start()
    else:
        die_with_parent(parent)


def _parallel(groups: list[list[str]], ctx: Context, jobs: int, causes: dict[str, str]) -> None:
    """Measure each group in a worker process; store the results in ``ctx`` and ``causes``."""
    import concurrent.futures as cf
    import multiprocessing

    with cf.ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"),
                                initializer=_die_with_parent, initargs=(os.getpid(),)) as pool:
        futures = [pool.submit(_measure_ids, g, ctx.params, ctx.quick, ctx.seed,
                               ctx.duration if ctx.duration_override else None)
                   for g in groups]
        for f in cf.as_completed(futures):
            for rid, m, cause in f.result():
                ctx.store(rid, m)
                causes[rid] = cause


def _groups(ids: Sequence[str], jobs: int) -> list[list[str]]:
    """Rows by ``group``, the groups dealt to ``jobs`` bins, biggest first."""
    by: dict[str, list[str]] = {}
    for i in ids:
        by.setdefault(row(i).group, []).append(i)
    bins: list[list[str]] = [[] for _ in range(min(jobs, len(by)) or 1)]
    for g in sorted(by.values(), key=len, reverse=True):
        min(bins, key=len).extend(g)
    return [b for b in bins if b]


def scorecard(quick: bool = False, params: RigParameters | None = None,
              rows: Iterable[str] | None = None, jobs: int = 1, *,
              context: Context | None = None,
              progress: Callable[[str], None] | None = None) -> Scorecard:
    """Measure and judge the thesis scorecard on a rig (SPEC section 13).

    Parameters
    ----------
    quick : bool
        The quick protocol (20 s runs, fewer hysteresis cycles; <= 60 s on 2 cores).
    params : RigParameters, optional
        The rig (None: the shipped default rig).
    rows : iterable of str, optional
        Row ids to run (None: all, in the thesis's order).
    jobs : int
        Worker processes (1: in this process); groups of rows sharing runs stay together.
    context : Context, optional
        Evaluate in this context (its cache and runs are shared with the caller, e.g. a
        study); then ``quick`` and ``params`` are the context's.
    progress : callable, optional
        Called with each row id once it is judged.

    Returns
    -------
    Scorecard
    """
    t0 = time.perf_counter()
    ids = [r.id for r in _all_rows()] if rows is None else [row(i).id for i in rows]
    jobs = positive_int("jobs", jobs)
    ctx = Context(params, quick=quick) if context is None else context
    causes: dict[str, str] = {}
    if jobs > 1 and len(ids) > 1:
        _parallel(_groups(ids, jobs), ctx, jobs, causes)
    out = []
    targets = calibration_target_ids()
    for i in ids:
        cause = causes[i] if i in causes else _cause(i, ctx)
        entry = row(i).judge(ctx.measured(i), ctx, cause)
        # the default rig was calibrated to this row: it is a fit, not a prediction
        entry["calibrated"] = i in targets
        out.append(entry)
        if progress is not None:
            progress(i)
    return Scorecard(out, quick=ctx.quick, rig=ctx.digest, version=_version(),
                     wall_time=time.perf_counter() - t0, seed=ctx.seed,
                     meta={"protocol": ctx.describe()})


def _all_rows() -> list[Any]:
    return rows()


def calibration_target_ids() -> frozenset[str]:
    """Return the ids of the rows the default rig is calibrated to.

    :data:`~.calibration_targets.DEFAULT_TARGETS` of :func:`~.calibrate.calibrate_twin`: those
    rows are reproduced by fitting, not predicted.
    """
    from .calibration_targets import DEFAULT_TARGETS

    return frozenset(t.row for t in DEFAULT_TARGETS)


def measure(row_id: str, params: RigParameters | None = None, quick: bool = True) -> float:
    """Return the project value of row ``row_id`` on the rig ``params`` (None: the shipped rig).

    A fresh context: for several rows of one rig, :func:`evaluate` shares their runs.
    """
    return Context(params, quick=quick).value(row(row_id).id)


def evaluate(row_ids: Iterable[str], params: RigParameters | None = None, quick: bool = True,
             ) -> dict[str, float]:
    """Project values ``{id: value}`` of several rows on one rig, sharing their runs.

    The cheap inner loop of a calibration: one :class:`Context` per call, each simulation
    run once for all the rows that read it.
    """
    ctx = Context(params, quick=quick)
    return {r: ctx.value(row(r).id) for r in row_ids}


def digest(params: RigParameters | None = None) -> str:
    """Return the rig digest a scorecard records (:func:`~.context.params_digest`)."""
    return params_digest(params)
