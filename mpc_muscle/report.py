"""The compare report: one self-contained HTML page (``report.html``) of a ``compare`` run.

:func:`build_report` returns the page as text: a "read this first" note (sampling periods, the
printed G2, where the findings are), the results table (units in the headers, a Ts column,
every column defined), the best controller per load and metric (ties at the displayed
precision name every tied controller; Supply time and switches ranked only among controllers
whose mean |e| is within :data:`ERROR_FACTOR` of the load's best), the warnings the runs
raised, a tracking-error panel per controller, a valve-mode strip per On/Off controller, the
tracking overview, the settings (each configuration's parameters, duration, seed, loads) and
the package versions. A metric without a value (NaN: the run faulted, no step was timed, no
valve mode was recorded) is shown as "n/a" with a numbered note giving the reason, and is never
ranked. Figures are
embedded as base64 PNG and the CSS is inline; a Content-Security-Policy forbids any network
access, and the page holds no script. The page records the SHA-256 of the ``compare.csv`` and
``compare.json`` it was written with (``<meta name="mpc-muscle:...">``), which
:func:`check_report` compares with the files beside it: ``compare`` writes the report last, so
a run interrupted before it leaves a report that is refused against the new tables.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import html
import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._validate import one_of
from .metrics import METRICS, metric_keys
from .report_figures import ERROR_SCALES, figure_data_uri, figures_html
from .report_notes import read_first, warning_expectation, warnings_table, warnings_title
from .run_views import describe_reference
from .sim import versions
from .valve_mode import ValveMode

if TYPE_CHECKING:
    from .configs import ControllerConfig
    from .sim import Run

__all__ = ["COLUMNS", "ERROR_FACTOR", "ERROR_SCALES", "NA", "REPORT_NAME", "VALVE_METRICS",
           "best_per_group", "best_per_load", "build_report", "check_report", "figure_data_uri",
           "settings_summary", "sha256_text", "warning_expectation"]

REPORT_NAME = "report.html"
#: files of a compare folder whose digest the report records
DIGESTED = ("compare.csv", "compare.json")

#: results-table columns: (row key, header, unit, scale, format, definition), from the one
#: metric table (:data:`mpc_muscle.metrics.METRICS`; its diagnostics left out)
COLUMNS: tuple[tuple[str, str, str, float, str, str], ...] = tuple(
    (m.key, m.label, m.shown_unit or "-", m.scale, m.fmt, m.description) for m in METRICS
    if m.group != "diagnostic")

#: metrics ranked only among controllers with a small error: a short Supply time or few
#: switches mean nothing when the displacement does not follow the reference
VALVE_METRICS = metric_keys("valve")
#: ... small error: mean |e| at most this factor times the best of its (load, Ts) group
ERROR_FACTOR = 2.0
#: what the report shows for a metric without a value (NaN / inf)
NA = "n/a"
_ERROR_METRICS = metric_keys("error")

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:1.5em auto;
max-width:1250px;padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.5em;margin-bottom:.2em}h2{font-size:1.2em;border-bottom:1px solid #ccc;
margin-top:1.6em}h3{font-size:1.02em}
table{border-collapse:collapse;margin:.6em 0;font-size:.88em}
th,td{border:1px solid #ccc;padding:.25em .55em;text-align:right;vertical-align:top}
th{background:#f0f0f0}td.name,th.name{text-align:left}
td.best{background:#d9f2d9;font-weight:bold}tr.unexpected td{background:#fdecea}
td.warning{overflow-wrap:anywhere;font-size:.92em}
tbody.load-start tr.group th{border-top:3px solid #888}
tr.group th{background:#e8eef7;font-weight:normal;font-style:italic}
caption{caption-side:top;text-align:left;font-size:.92em;padding:.3em 0}
td.ts{font-weight:bold}tr.ts-fast td.ts{color:#8a4b00}
.meta{color:#555;font-size:.9em}dl{font-size:.88em}dt{font-weight:bold;margin-top:.3em}
dd{margin-left:1.5em}figure{margin:1em 0}figure img{max-width:100%;height:auto;
border:1px solid #eee}figcaption{font-size:.85em;color:#444}
code{font-size:.9em;background:#f6f6f6;padding:0 .2em}nav a{margin-right:1em}
"""


def sha256_text(text: str) -> str:
    """Return the SHA-256 (hex) of ``text`` encoded as UTF-8, as the files are written."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _key(load: float) -> str:
    return f"{float(load):g}"


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _fmt(value: Any, scale: float, fmt: str) -> str:
    if not _finite(value):
        return NA
    return format(int(value), "d") if fmt == "d" else format(float(value) * scale, fmt)


def _na_reason(key: str, header: str, run: Run | None, skip: float) -> str:
    """Why metric ``key`` of ``run`` has no value (over t >= ``skip`` [s]), for a note."""
    if run is None:
        return f"{header}: no run was recorded"
    sel = np.asarray(run.t) >= skip
    if key in _ERROR_METRICS:
        for what, a in (("true displacement", run.true), ("reference", run.reference)):
            bad = sel & ~np.isfinite(np.asarray(a, dtype=float))
            if bad.any():
                return (f"the run faulted: its {what} is not finite from "
                        f"t = {float(run.t[int(np.argmax(bad))]):g} s")
    if key.startswith("step_time"):
        bad = sel & ~np.isfinite(np.asarray(run.step_time, dtype=float))
        if bad.any():
            return ("no step time was recorded (the controller's steps were not timed)"
                    if bad[sel].all() else "no step time was recorded from "
                    f"t = {float(run.t[int(np.argmax(bad))]):g} s")
    if key in VALVE_METRICS and not any(_is_mode(m) for m in run.mode):
        return "no valve mode was recorded, so there are no valve switches to count"
    return f"{header} is undefined for this run"


def _is_mode(m: Any) -> bool:
    try:
        ValveMode.coerce(m)
    except ValueError:
        return False
    return True


def _ts(row: Mapping[str, Any]) -> str:
    return f"{float(row['Ts']):g}"


def _ranked(sel: Sequence[Mapping[str, Any]]) -> dict[str, tuple[list[str], float]]:
    """Return the best (lowest) controllers and value of each metric among ``sel``."""
    errors = [float(r["mean_abs_error"]) for r in sel if _finite(r["mean_abs_error"])]
    good = min(errors) * ERROR_FACTOR if errors else math.nan
    out: dict[str, tuple[list[str], float]] = {}
    for key, _, _, scale, fmt, _ in COLUMNS:
        pool = [r for r in sel if _finite(r[key]) and (
            key not in VALVE_METRICS or float(r["mean_abs_error"]) <= good)]
        if not pool:
            out[key] = ([], math.nan)
            continue
        shown = [float(_fmt(r[key], scale, fmt)) for r in pool]
        tied = [r for r, v in zip(pool, shown, strict=True) if v == min(shown)]
        out[key] = ([str(r["controller"]) for r in tied], min(float(r[key]) for r in tied))
    return out


def best_per_load(rows: Sequence[Mapping[str, Any]]
                  ) -> dict[str, dict[str, tuple[list[str], float]]]:
    """Return ``{load [kg] as str: {metric: ([best controllers], value)}}`` (lowest wins).

    Every metric of :data:`COLUMNS` is better when smaller. Values are compared as the report
    shows them (the column's unit and precision), so values equal at that precision are ties,
    and ties name every controller; the value is the lowest unrounded one. The
    :data:`VALVE_METRICS` (Supply time, switches) rank only the controllers whose mean |e| is
    at most :data:`ERROR_FACTOR` times the pool's best mean |e|. Values that are not finite
    (shown as :data:`NA`) are never ranked; a metric no controller has a value for gives
    ``([], nan)``. Every sampling period in one pool: the report ranks by
    :func:`best_per_group`.
    """
    return {load: _ranked([r for r in rows if _key(r["load_kg"]) == load])
            for load in dict.fromkeys(_key(r["load_kg"]) for r in rows)}


def _groups(rows: Sequence[Mapping[str, Any]]) -> list[tuple[str, str]]:
    """``(load, Ts)`` keys in table order: loads as given, the slower Ts first within each."""
    keys = list(dict.fromkeys((_key(r["load_kg"]), _ts(r)) for r in rows))
    loads = list(dict.fromkeys(k[0] for k in keys))
    return sorted(keys, key=lambda k: (loads.index(k[0]), -float(k[1])))


def best_per_group(rows: Sequence[Mapping[str, Any]]
                   ) -> dict[tuple[str, str], dict[str, tuple[list[str], float]]]:
    """Return ``{(load [kg], Ts [s]) as str: {metric: ([best controllers], value)}}``.

    As :func:`best_per_load`, with one pool per load and sampling period: a loop sampled 10x
    faster tracks a sine more closely and counts over 10x the samples, so it is ranked only
    against loops of its own Ts (the report's green cells and best table).
    """
    return {g: _ranked([r for r in rows if (_key(r["load_kg"]), _ts(r)) == g])
            for g in _groups(rows)}


def _group_note(rows: Sequence[Mapping[str, Any]], group: tuple[str, str]) -> str:
    """Return the header of one ``(load, Ts)`` group of the results table."""
    load, ts = group
    names = [str(r["controller"]) for r in rows if (_key(r["load_kg"]), _ts(r)) == group]
    rates = sorted({_ts(r) for r in rows}, key=float)
    text = f"load {load} kg, Ts = {ts} s: {', '.join(names)}"
    if len(rates) > 1:
        slow = rates[-1]
        if ts == slow:
            text += ", the slowest rate here: ranked against each other"
        else:
            slow_names = {str(r["controller"]) for r in rows
                          if (_key(r["load_kg"]), _ts(r)) == (load, slow)}
            pi = sorted(n for n in slow_names if n.startswith("PI"))
            text += (f": sampled {float(slow) / float(ts):.3g}x faster than the Ts = {slow} s "
                     "rows (as in the thesis), and a faster loop tracks more closely, so they "
                     "are ranked only against each other"
                     + (f"; {', '.join(pi)} is the PI at {slow} s (Fig. 5.3)" if pi else ""))
    return text


def _results_table(rows: Sequence[Mapping[str, Any]],
                   runs: Mapping[tuple[str, float], Run], skip: float) -> str:
    best = best_per_group(rows)
    notes: dict[str, int] = {}                 # reason -> note number, in order of use
    head = ['<th class="name">controller</th>', "<th>load [kg]</th>", "<th>Ts [s]</th>"]
    head += [f"<th>{_e(h)} [{_e(u)}]</th>" for _, h, u, *_ in COLUMNS]
    bodies: list[str] = []
    last = None
    for group in best:
        fast = float(group[1]) < max(float(_ts(r)) for r in rows)
        tr = f'<tr class="ts-{"fast" if fast else "slow"}">'
        body = [f'<tr class="group"><th class="name" colspan="{len(head)}">'
                f"{_e(_group_note(rows, group))}</th></tr>"]
        for r in rows:
            if (_key(r["load_kg"]), _ts(r)) != group:
                continue
            cells = [f'<td class="name" title="{_e(r.get("label", ""))}">'
                     f'{_e(r["controller"])}</td>', f"<td>{_e(group[0])}</td>",
                     f'<td class="ts">{_e(group[1])}</td>']
            for key, h, _, scale, fmt, _ in COLUMNS:
                if not _finite(r[key]):
                    why = _na_reason(key, h, runs.get((str(r["controller"]),
                                                       float(r["load_kg"]))), skip)
                    i = notes.setdefault(why, len(notes) + 1)
                    cells.append(f'<td class="na">{NA}<sup><a href="#na-{i}">{i}</a></sup>'
                                 "</td>")
                    continue
                cls = ' class="best"' if str(r["controller"]) in best[group][key][0] else ""
                cells.append(f"<td{cls}>{_fmt(r[key], scale, fmt)}</td>")
            body.append(tr + "".join(cells) + "</tr>")
        start = ' class="load-start"' if bodies and group[0] != last else ""
        last = group[0]
        bodies.append(f"<tbody{start}>{''.join(body)}</tbody>")
    caption = ("Rows grouped by load and sampling period Ts (a header above each group); "
               "green: the best value of its column within its group."
               + (" Loops of different Ts are not ranked against each other: a loop sampled "
                  "faster tracks the sine more closely, counts its switches and step times "
                  "over more samples."
                  if len({_ts(r) for r in rows}) > 1 else ""))
    out = (f'<table id="results-table"><caption>{_e(caption)}</caption><thead><tr>'
           f'{"".join(head)}</tr></thead>{"".join(bodies)}</table>')
    if notes:
        out += (f'<p class="meta">{NA}: the metric has no value for that run, for the reason '
                'in its note; such values are never ranked.</p><ol id="na-notes" class="meta">'
                + "".join(f'<li id="na-{i}">{_e(why)}</li>' for why, i in notes.items())
                + "</ol>")
    return out


def _definitions(skip: float, configs: Sequence[ControllerConfig]) -> str:
    rates: dict[str, list[str]] = {}
    for c in configs:
        rates.setdefault(f"{c.Ts:g}", []).append(c.name)
    items = [("controller", "configuration name; its settings are listed under Settings"),
             ("load [kg]", "mass hanging from the muscle"),
             ("Ts [s]", "sampling period of controller and rig, as in the thesis: "
              + "; ".join(f"{ts} s for {', '.join(n)}" for ts, n in
                          sorted(rates.items(), key=lambda kv: float(kv[0])))
              + " (rows are grouped and ranked by it)")]
    items += [(f"{h} [{u}]", d) for _, h, u, _, _, d in COLUMNS]
    items.append(("skip", f"metrics leave out the start-up from rest, t < {skip:g} s"))
    dl = "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in items)
    return (f'<dl id="definitions">{dl}</dl><p class="meta">A green cell is the best (lowest) '
            "value of its column for that load and Ts at the precision shown (equal values "
            f"are all green); {_VALVE_RULE}</p>")


_VALVE_RULE = ("Supply time and switches are ranked only among the controllers whose mean |e| "
               f"is within {ERROR_FACTOR:g}x of the group's best mean |e| (a controller that "
               "saves water or switches by not tracking is not crowned).")


def _best_table(rows: Sequence[Mapping[str, Any]]) -> str:
    best = best_per_group(rows)
    groups = list(best)
    head = '<th class="name">metric</th>' + "".join(f"<th>load {_e(x)} kg, Ts {_e(t)} s</th>"
                                                    for x, t in groups)
    body = []
    pools = "; ".join(f"load {x} kg, Ts {t} s: " + (", ".join(
        str(r["controller"]) for r in rows if (_key(r["load_kg"]), _ts(r)) == (x, t)
        and _finite(r["mean_abs_error"])
        and float(r["mean_abs_error"]) <= ERROR_FACTOR * best[(x, t)]["mean_abs_error"][1])
        or "none") for x, t in groups)
    for key, h, u, scale, fmt, _ in COLUMNS:
        unit = "" if u == "-" else f" {u}"
        none = (f"{NA} (no controller has a value" + (
            f" among those within {ERROR_FACTOR:g}x of the best mean |e|)"
            if key in VALVE_METRICS else ")"))
        cells = "".join(f'<td class="name">{_e(", ".join(best[g][key][0]))} '
                        f"({_fmt(best[g][key][1], scale, fmt)}{_e(unit)})</td>"
                        if best[g][key][0] else f'<td class="name">{_e(none)}</td>'
                        for g in groups)
        head_unit = "" if u == "-" else f" [{u}]"
        body.append(f'<tr><td class="name">{_e(h + head_unit)}</td>{cells}</tr>')
    return (f'<table id="best-table"><thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(body)}</tbody></table><p class=\"meta\">The lowest value of "
            "each metric per load and sampling period (a controller is ranked only against "
            "those sampled at its own Ts), compared at the precision shown: equal values are "
            f"ties and name every tied controller. {_e(_VALVE_RULE)} Ranked for Supply time "
            f"and switches: {_e(pools)}. Step times depend on the machine.</p>")


def _kv_table(pairs: Sequence[tuple[str, Any]], table_id: str) -> str:
    body = "".join(f'<tr><td class="name">{_e(k)}</td><td class="name">{_e(v)}</td></tr>'
                   for k, v in pairs)
    return f'<table id="{table_id}"><tbody>{body}</tbody></table>'


def _configs_table(configs: Sequence[ControllerConfig]) -> str:
    head = "".join(f'<th class="name">{h}</th>' for h in
                   ("name", "kind", "Ts [s]", "valves", "model", "parameters", "label",
                    "thesis source"))
    body = []
    for c in configs:
        params = ", ".join(f"{k} = Hp" if k == "Hu" and v is None else f"{k} = {v!r}"
                           for k, v in c.params) or "(kind defaults)"
        cells = [c.name, c.kind, f"{c.Ts:g}", c.valves, c.model or "-", params, c.label,
                 c.source]
        body.append("<tr>" + "".join(f'<td class="name">{_e(x)}</td>' for x in cells)
                    + "</tr>")
    return (f'<table id="configurations"><thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(body)}</tbody></table>")


def _settings(runs: Mapping[tuple[str, float], Run], settings: Mapping[str, Any],
              loads: Sequence[float]) -> list[tuple[str, Any]]:
    pairs: list[tuple[str, Any]] = [(k, v) for k, v in settings.items()]
    for load in loads:
        run = next(r for (_, ld), r in runs.items() if ld == float(load))
        pairs.append((f"reference, load {load:g} kg",
                      describe_reference(run.config.get("reference"))))
    return pairs


def build_report(rows: Sequence[Mapping[str, Any]], runs: Mapping[tuple[str, float], Run],
                 configs: Sequence[ControllerConfig], *, settings: Mapping[str, Any],
                 loads: Sequence[float], skip: float, figures: bool = True,
                 digests: Mapping[str, str] | None = None, files: Sequence[str] = (),
                 warnings: Sequence[tuple[str, float, str]] = (),
                 error_scale: str = "load") -> str:
    """Return the compare report as one self-contained HTML page (text).

    Parameters
    ----------
    rows, runs : the ``Comparison`` rows (one per controller and load) and its runs, keyed by
        ``(configuration name, load [kg])``.
    configs : the configurations run, in table order.
    settings : run settings shown as given (duration [s], seed, loads [kg], skip [s], ...).
    loads : loads [kg], in order.
    skip : start-up [s] left out of the metrics (shaded in the error panels).
    figures : embed the figures (error panels, valve modes, tracking); else the tables only.
    digests : ``{file name: SHA-256}`` of the outputs written with the report.
    files : names of the other outputs, listed at the end.
    warnings : the warnings the runs raised, as ``(configuration, load [kg], text)``
        (``Comparison.warning_records``), listed in a section of their own, each with
        whether it is expected (:func:`warning_expectation`).
    error_scale : the error panels' scale, one of :data:`ERROR_SCALES`: ``"load"`` (default)
        one scale for the panels of a load, ``"all"`` one for every load, ``"panel"`` each
        its own.
    """
    one_of("error_scale", error_scale, ERROR_SCALES)
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    vers = versions()
    metas = "".join(f'<meta name="mpc-muscle:{_e(k)}-sha256" content="{_e(v)}">'
                    for k, v in (digests or {}).items())
    figs = figures_html(runs, configs, loads, skip, error_scale) if figures else None
    none = '<p class="meta">Figures skipped (compare with figures=False / --no-figures).</p>'
    sections = [
        ("read-first-note", "Read this first", read_first(configs)),
        ("results", "Results", _results_table(rows, runs, skip) + "<h3>Column definitions</h3>"
         + _definitions(skip, configs)),
        ("best", "Best controller per load and metric", _best_table(rows)),
        ("warnings", warnings_title(warnings), warnings_table(warnings)),
        ("errors", "Tracking error per controller", figs["errors"] if figs else none),
        ("modes", "Valve modes of the On/Off controllers",
         (figs["modes"] or '<p class="meta">No On/Off controller was run.</p>') if figs
         else none),
        ("tracking", "Tracking overview", figs["tracking"] if figs else none),
        ("settings", "Settings", _kv_table(_settings(runs, settings, loads), "run-settings")
         + "<h3>Configurations</h3>" + _configs_table(configs)),
        ("versions", "Versions", _kv_table(list(vers.items()), "versions")),
        ("files", "Outputs", _kv_table([(k, f"SHA-256 {v}") for k, v in
                                        (digests or {}).items()]
                                       + [(f, "") for f in files], "outputs")),
    ]
    nav = "".join(f'<a href="#{sid}">{_e(title)}</a>' for sid, title, _ in sections)
    body = "".join(f'<section id="{sid}"><h2>{_e(title)}</h2>{content}</section>'
                   for sid, title, content in sections)
    ctrl = ", ".join(c.name for c in configs)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; "
            "img-src data:; style-src 'unsafe-inline'\">"
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f'<meta name="generator" content="mpc-muscle {_e(vers.get("mpc-muscle", "?"))}">'
            f"{metas}<title>mpc-muscle compare: thesis controllers on the virtual rig</title>"
            f"<style>{_CSS}</style></head><body>"
            "<h1>Thesis controllers on the virtual rig (Tables 5.2 + 5.4)</h1>"
            f'<p class="meta">{_e(now)}; controllers {_e(ctrl)}; loads '
            f"{_e(', '.join(f'{x:g}' for x in loads))} kg; metrics from t = {skip:g} s. "
            f"Settings and versions at the end.</p><nav>{nav}</nav>{body}</body></html>\n")


_META = re.compile(r'<meta name="mpc-muscle:(?P<name>[^"]+)-sha256" content="(?P<d>[0-9a-f]+)">')


def check_report(folder: str | Path) -> dict[str, bool]:
    """Return ``{file: matches}`` for each output whose digest ``folder/report.html`` records.

    ``True`` where the file beside the report has the SHA-256 the report was written with;
    ``False`` where it differs or is missing (the report belongs to another compare run).
    """
    f = Path(folder)
    text = (f / REPORT_NAME).read_text(encoding="utf-8")
    out = {}
    for m in _META.finditer(text):
        p = f / html.unescape(m["name"])
        out[m["name"]] = p.is_file() and hashlib.sha256(p.read_bytes()).hexdigest() == m["d"]
    return out


def settings_summary(duration: float, seed: int, loads: Sequence[float], skip: float,
                     y_op: float | None) -> dict[str, Any]:
    """Return the run settings of a compare as the report lists them (units in the keys)."""
    return {"duration [s]": f"{duration:g}", "seed": seed,
            "loads [kg]": ", ".join(f"{x:g}" for x in loads),
            "metrics from (skip) [s]": f"{skip:g}",
            "nominal model operating point y_op [mm]": "catalogue entry's" if y_op is None
            else f"{y_op:g}", "rig": "VirtualRig(load_kg, Ts, valves, seed)",
            "settings (JSON)": json.dumps({"duration": duration, "seed": seed,
                                           "loads": list(map(float, loads)), "skip": skip,
                                           "y_op": y_op})}
