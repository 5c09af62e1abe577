"""The figures of the compare report (:mod:`mpc_muscle.report`), as embedded HTML.

Per load: the tracking-error panels (one per controller, on a scale shared within the load by
default, :data:`ERROR_SCALES`), a valve-mode strip per On/Off controller, and the tracking
overview as small multiples (one cell per controller: reference and displacement over its
command), so no line hides another. Each figure is a PNG in a ``data:`` URI.
"""

from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ._validate import one_of
from .run_views import describe_reference

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .configs import ControllerConfig
    from .sim import Run

__all__ = ["ERROR_SCALES", "error_limits", "error_panels", "figure_data_uri", "figures_html",
           "plot_small_multiples"]

#: how the error panels are scaled: ``"load"`` one scale for the panels of a load (the
#: default: equal heights mean equal errors), ``"all"`` one scale for every load, ``"panel"``
#: each panel its own (small errors readable next to large ones)
ERROR_SCALES = ("load", "all", "panel")
#: columns of the small-multiples overview
COLUMNS = 3


def figure_data_uri(fig: Figure, dpi: int = 100) -> str:
    """Return ``fig`` rendered as PNG (Agg, whatever the backend) in a ``data:`` URI.

    A figure with a layout engine (the plotting module's own) is drawn once, as laid out;
    others are cropped to their content (``bbox_inches="tight"``, a second draw).
    """
    buf = io.BytesIO()
    tight = None if fig.get_layout_engine() is not None else "tight"
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches=tight)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _figure(fig: Figure, alt: str, caption: str) -> str:
    return (f'<figure><img src="{figure_data_uri(fig)}" alt="{html.escape(alt)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def _half_range(run: Run, skip: float) -> float:
    """Half-height [mm] plotting.plot_errors gives ``run``'s panel (errors over t >= skip)."""
    t, e = np.asarray(run.t), np.abs(np.asarray(run.error, dtype=float))
    e = e[(t >= skip) & np.isfinite(e)]
    return max(1.2, 1.1 * float(e.max())) if e.size else 1.2


def error_limits(runs: Mapping[tuple[str, float], Run], skip: float,
                 scale: str = "load") -> dict[tuple[str, float], float | None]:
    """Return the half-height [mm] of each run's error panel, or None (its own scale).

    ``scale`` one of :data:`ERROR_SCALES`: ``"load"`` the largest of the load's panels,
    ``"all"`` the largest of all, ``"panel"`` None for every run. Errors count over
    ``t >= skip`` [s], as in the metrics.
    """
    one_of("error_scale", scale, ERROR_SCALES)
    if scale == "panel":
        return {k: None for k in runs}
    half = {k: _half_range(r, skip) for k, r in runs.items()}
    if scale == "all":
        top = max(half.values(), default=1.2)
        return {k: top for k in runs}
    return {k: max(h for (_, ld), h in half.items() if ld == k[1]) for k in runs}


def error_panels(runs: Mapping[str, Run], skip: float, limits: Sequence[float | None], *,
                 title: str = "") -> Figure:
    """Return :func:`~mpc_muscle.plotting.plot_errors` of ``runs`` with the given y limits.

    ``limits``: per run, the panel's half-height [mm] (:func:`error_limits`), or None to keep
    the panel's own scale.
    """
    from .plotting import plot_errors

    fig = plot_errors(runs, skip=skip, title=title)
    for ax, lim in zip(fig.axes, limits, strict=False):     # no runs: one empty panel
        if lim is not None:
            ax.set_ylim(-lim, lim)
    return fig


def plot_small_multiples(runs: Mapping[str, Run], *, title: str = "",
                         commands: Sequence[str] = (), ncols: int = COLUMNS) -> Figure:
    """One cell per run: reference and true displacement [mm] over the command [V] or mode.

    Cells share the axes (time [s], displacement [mm]), ``ncols`` to a row, in the order of
    ``runs``; each cell's title names the run and its Ts. ``commands``: the labels whose
    command is a voltage; the others (On/Off) show their valve mode (+1 Supply, 0 Keep,
    -1 Discharge).
    """
    from matplotlib.figure import Figure

    from .valve_mode import ValveMode

    n = max(1, len(runs))
    ncols = min(ncols, n)
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(3.9 * ncols, 2.55 * nrows + 0.4), layout="constrained")
    grid = fig.add_gridspec(2 * nrows, ncols, height_ratios=[3, 1] * nrows)
    top0 = None
    bottoms: dict[str, Any] = {}
    for i, (label, run) in enumerate(runs.items()):
        row, col = divmod(i, ncols)
        top = fig.add_subplot(grid[2 * row, col], sharex=top0, sharey=top0)
        top0 = top0 or top
        t = np.asarray(run.t)
        top.plot(t, np.asarray(run.reference), "k--", lw=0.9, label="reference")
        top.plot(t, np.asarray(run.true), lw=1.0, color="C0", label="displacement")
        top.set_title(f"{label} (Ts {run.Ts:g} s)", fontsize=8.5, loc="left")
        top.tick_params(labelsize=7, labelbottom=False)
        top.grid(True, alpha=0.3)
        kind = "u" if label in commands else "mode"
        bot = fig.add_subplot(grid[2 * row + 1, col], sharex=top0, sharey=bottoms.get(kind))
        bottoms.setdefault(kind, bot)
        if kind == "u":
            bot.step(t, np.asarray(run.command), where="post", lw=0.7, color="C2")
            bot.set_ylim(-10.5, 10.5)
        else:
            level = {ValveMode.SUPPLY: 1.0, ValveMode.KEEP: 0.0, ValveMode.DISCHARGE: -1.0}
            bot.step(t, [level.get(_mode(m), np.nan) for m in run.mode], where="post",
                     lw=0.7, color="C1")
            bot.set_ylim(-1.3, 1.3)
            bot.set_yticks([-1, 0, 1], ["D", "K", "S"])
        bot.tick_params(labelsize=7)
        bot.grid(True, alpha=0.3)
        if col == 0:
            top.set_ylabel("l, r [mm]", fontsize=8)
            bot.set_ylabel("u [V]" if kind == "u" else "mode", fontsize=8)
        if i + ncols >= n:                         # no cell below this one
            bot.set_xlabel("time t [s]", fontsize=8)
    if top0 is not None:
        top0.legend(fontsize=7, loc="lower left")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def _mode(m: Any) -> Any:
    from .valve_mode import ValveMode

    try:
        return ValveMode.coerce(m)
    except ValueError:
        return None


_SCALE_WORDS = {"load": "all panels of this load share one scale (equal heights, equal "
                        "errors)",
                "all": "all panels of every load share one scale",
                "panel": "each panel has its own scale (compare heights only with the "
                         "+-1 mm band)"}


def figures_html(runs: Mapping[tuple[str, float], Run], configs: Sequence[ControllerConfig],
                 loads: Sequence[float], skip: float, error_scale: str = "load"
                 ) -> dict[str, str]:
    """HTML of the error panels, valve-mode strips and overviews, per report section.

    ``error_scale``: one of :data:`ERROR_SCALES` (see :func:`error_limits`). Controllers
    in the order of the results table: the slower sampling period first, else as given.
    """
    from .plotting import plot_valve_modes

    configs = sorted(configs, key=lambda c: -c.Ts)     # as the results table: slower Ts first
    limits = error_limits({(c.name, float(x)): runs[(c.name, float(x))] for c in configs
                           for x in loads}, skip, error_scale)
    out = {"errors": "", "modes": "", "tracking": ""}
    for load in loads:
        sel = {c.name: runs[(c.name, float(load))] for c in configs}
        ref = describe_reference(next(iter(sel.values())).config.get("reference"))
        where = f"load {load:g} kg, {ref}"
        fig = error_panels(sel, skip, [limits[(n, float(load))] for n in sel],
                           title=f"tracking error e = r - l, {where}")
        out["errors"] += _figure(
            fig, f"tracking error per controller, load {load:g} kg",
            f"Tracking error e = r - l [mm] of each controller, {where}: "
            f"{_SCALE_WORDS[error_scale]}; the grey band is +-1 mm; shaded: start-up, not in "
            "the metrics. Each panel's title gives its Ts.")
        onoff = {c.name: sel[c.name] for c in configs if c.valves == "onoff"}
        if onoff:
            out["modes"] += _figure(
                plot_valve_modes(onoff, title=f"valve modes, {where}"),
                f"valve modes of the On/Off controllers, load {load:g} kg",
                f"Valve mode of each On/Off controller against time, {where}: Supply (PV1 "
                "open), Keep (both closed), Discharge (PV2 open).")
        prop = [c.name for c in configs if c.valves != "onoff"]
        out["tracking"] += _figure(
            plot_small_multiples(sel, title=f"load {load:g} kg, {ref}", commands=prop),
            f"tracking overview, load {load:g} kg",
            f"Reference (dashed) and true displacement [mm] of each controller, one cell "
            f"each on shared axes, {where}; under each, the command [V] of a proportional "
            "controller or the valve mode of an On/Off one (S Supply, K Keep, D Discharge).")
    return out
