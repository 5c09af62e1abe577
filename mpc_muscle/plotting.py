"""Matplotlib figures labelled with units, for notebooks, scripts and the compare report.

Every ``plot_*`` function draws into the axes it is given (``ax=``: one ``Axes`` or a sequence,
one per panel), into a given figure (``fig=``) or into a new one, and returns the
:class:`matplotlib.figure.Figure`; ``save=`` also writes it (atomically; the format from the
suffix). The figures are made without pyplot, so importing or using this module never selects
a backend or opens a window (a notebook or ``MPLBACKEND`` keeps its own); saving renders with
Agg whatever the backend. The older call with a path as second argument
(``plot_tracking(runs, stem)``) still saves and returns the written paths, as before.

Given axes keep the title they have (a title is only set on untitled axes), and a given
figure without a layout engine gets constrained layout, so one panel's x label does not run
into the next panel's title. ``plot_tracking`` and ``plot_errors`` take one ``Run`` or a
mapping of them.
"""

from __future__ import annotations

import io
import os
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from ._io import atomic_write_bytes
from .run_text import describe_reference, run_label

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from .rig.calibration import Calibration
    from .sim import Run

PathLike = str | os.PathLike[str]
#: one Axes, or one per panel
AxesArg = Any
#: colours of the valve modes (supply, keep, discharge) in the mode strips
MODE_COLOURS = {"SUPPLY": "#1f77b4", "KEEP": "#d9d9d9", "DISCHARGE": "#ff7f0e"}


def _subplots(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float],
              **kw: Any) -> tuple[Figure, Any]:
    """Return a ``Figure`` and its axes, as ``pyplot.subplots`` but without pyplot's state.

    ``figsize`` is (width, height) [inch]; the axes are one ``Axes`` or an array of them, as
    ``Figure.subplots`` returns them for ``kw``.
    """
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kw)


def _root(ax: Axes) -> Figure:
    """Return the top-level ``Figure`` of ``ax`` (also when it sits in a ``SubFigure``)."""
    f: Any = ax.figure
    return f if isinstance(f, Figure) else f.figure


def _panels(n: int, ax: AxesArg, fig: Figure | None, *, figsize: tuple[float, float],
            sharex: bool = True, layout: Literal["constrained"] | None = "constrained",
            **kw: Any) -> tuple[Figure, list[Axes]]:
    """Return the figure and the axes to draw ``n`` panels into (top first).

    ``ax``: one ``Axes`` or a sequence of them (then fewer than ``n`` panels may be drawn);
    else ``fig`` (or a new figure of ``figsize`` [inch] and ``layout``) gets a column of ``n``
    axes, sharing the x axis if ``sharex``; ``kw`` goes to ``Figure.subplots``.
    """
    if ax is not None:
        axes = list(np.ravel(np.asarray(ax, dtype=object)))
        root = _root(axes[0])
        if layout is not None and root.get_layout_engine() is None and all(
                a.get_subplotspec() is not None for a in root.axes):
            root.set_layout_engine(layout)
        return root, axes
    if fig is None:
        fig = Figure(figsize=figsize, layout=layout)
    elif layout is not None and fig.get_layout_engine() is None and not fig.axes:
        fig.set_layout_engine(layout)
    a = fig.subplots(n, 1, sharex=sharex, squeeze=False, **kw)
    return fig, list(a[:, 0])


def _as_runs(runs: Mapping[str, Run] | Run) -> Mapping[str, Run]:
    """Return ``runs`` as a mapping: one ``Run`` becomes ``{its configuration name: run}``."""
    return runs if isinstance(runs, Mapping) else {run_label(runs): runs}


def _has_title(ax: Axes) -> bool:
    return any(ax.get_title(loc=loc) for loc in ("center", "left", "right"))


def save_figure(fig: Figure, path: PathLike) -> Path:
    """Save ``fig`` atomically (format from the suffix: .png, .pdf, .svg); return the path."""
    p = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=p.suffix.lstrip(".") or "png", dpi=150, bbox_inches="tight")
    return atomic_write_bytes(p, buf.getvalue())


def save_figures(fig: Figure, stem: PathLike,
                 formats: tuple[str, ...] = ("png", "pdf")) -> list[Path]:
    """Save ``fig`` as ``<stem>.png`` and ``<stem>.pdf`` (atomically); return the paths."""
    p = Path(stem)
    base = p.with_suffix("") if p.suffix in (".png", ".pdf", ".svg") else p
    paths = []
    for fmt in formats:
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=150, bbox_inches="tight")
        paths.append(atomic_write_bytes(base.with_name(f"{base.name}.{fmt}"), buf.getvalue()))
    return paths


def _done(fig: Figure, save: PathLike | None) -> Figure:
    if save is not None:
        save_figure(fig, save)
    return fig


def _title(ax: Axes, title: str, subtitle: str = "") -> None:
    """Set ``title`` over ``subtitle`` on ``ax``, unless ``ax`` already has a title."""
    text = "\n".join(s for s in (title, subtitle) if s)
    if text and not _has_title(ax):
        ax.set_title(text, fontsize=10)


def runs_subtitle(runs: Mapping[str, Run]) -> str:
    """Return ``"<reference>, Ts <Ts> s"`` of the first run (each distinct Ts [s] of ``runs``)."""
    if not runs:
        return ""
    first = next(iter(runs.values()))
    ts = sorted({round(r.Ts, 12) for r in runs.values()})
    return (f"{describe_reference(first.config.get('reference'))}, "
            f"Ts {' / '.join(f'{t:g}' for t in ts)} s")


@overload
def plot_compare(t: ArrayLike, y: ArrayLike, predictions: Mapping[str, ArrayLike],
                 path: None = None, *, u: ArrayLike | None = ..., y_label: str = ...,
                 u_label: str = ..., title: str = ..., ax: AxesArg = ...,
                 fig: Figure | None = ..., save: PathLike | None = ...) -> Figure: ...
@overload
def plot_compare(t: ArrayLike, y: ArrayLike, predictions: Mapping[str, ArrayLike],
                 path: PathLike, *, u: ArrayLike | None = ..., y_label: str = ...,
                 u_label: str = ..., title: str = ..., ax: AxesArg = ...,
                 fig: Figure | None = ..., save: PathLike | None = ...) -> Path: ...
def plot_compare(t: ArrayLike, y: ArrayLike, predictions: Mapping[str, ArrayLike],
                 path: PathLike | None = None, *, u: ArrayLike | None = None,
                 y_label: str = "displacement l [mm]", u_label: str = "input u [V]",
                 title: str = "", ax: AxesArg = None, fig: Figure | None = None,
                 save: PathLike | None = None) -> Figure | Path:
    """Measured output against model predictions (one-step, k-step, free run), Fig. 5.6 style.

    ``predictions`` maps a legend label (e.g. ``"one-step, fit 98.1 %"``) to a series; ``u``
    adds a panel of the input. Returns the figure (``path`` given: saves it there and returns
    the path, the older call).
    """
    tt = np.asarray(t, dtype=float)
    rows = 2 if u is not None else 1
    fig, axes = _panels(rows, ax, fig, figsize=(8, 3.2 * rows))
    a = axes[0]
    a.plot(tt, np.asarray(y, dtype=float), "k-", lw=1.2, label="measured")
    for label, yh in predictions.items():
        a.plot(tt, np.asarray(yh, dtype=float), lw=0.9, label=label)
    a.set_ylabel(y_label)
    a.grid(True, alpha=0.3)
    a.legend(loc="best", fontsize=8)
    _title(a, title)
    if u is not None and len(axes) > 1:
        axes[1].step(tt, np.asarray(u, dtype=float), where="post", lw=0.8, color="C3")
        axes[1].set_ylabel(u_label)
        axes[1].grid(True, alpha=0.3)
    axes[-1].set_xlabel("time t [s]")
    return save_figure(fig, path) if path is not None else _done(fig, save)


def _window(run: Run, t_max: float | None) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    t = np.asarray(run.t)
    return t, t <= (t_max if t_max is not None else t[-1])


@overload
def plot_tracking(runs: Mapping[str, Run] | Run, stem: None = None, *, title: str = ...,
                  t_max: float | None = ..., ax: AxesArg = ..., fig: Figure | None = ...,
                  save: PathLike | None = ..., subtitle: bool = ...,
                  commands: Collection[str] | None = ...) -> Figure: ...
@overload
def plot_tracking(runs: Mapping[str, Run] | Run, stem: PathLike, *, title: str = ...,
                  t_max: float | None = ..., ax: AxesArg = ..., fig: Figure | None = ...,
                  save: PathLike | None = ..., subtitle: bool = ...,
                  commands: Collection[str] | None = ...) -> list[Path]: ...
def plot_tracking(runs: Mapping[str, Run] | Run, stem: PathLike | None = None, *,
                  title: str = "", t_max: float | None = None, ax: AxesArg = None,
                  fig: Figure | None = None, save: PathLike | None = None,
                  subtitle: bool = True,
                  commands: Collection[str] | None = None) -> Figure | list[Path]:
    """Plot reference vs displacement (top) and command / valve mode (bottom) of several runs.

    ``runs`` maps a legend label to a :class:`~mpc_muscle.sim.Run` (or is one run); the
    reference of the first run is drawn in black; ``t_max`` [s] limits the time axis.
    ``commands``: the labels whose command the bottom panel draws (default all; e.g. the
    proportional controllers only, whose commands the +-10 V On/Off square waves would hide).
    ``ax``: one ``Axes`` (the displacement panel only) or two. The title is ``title`` over the
    reference and Ts (``subtitle=False`` leaves the latter out). Returns the figure (``stem``
    given: writes ``<stem>.png`` + ``.pdf`` and returns their paths, the older call).
    """
    runs = _as_runs(runs)
    fig, axes = _panels(2, ax, fig, figsize=(9, 6.2), gridspec_kw={"height_ratios": [2, 1]})
    a = axes[0]
    for i, (label, run) in enumerate(runs.items()):
        t, sel = _window(run, t_max)
        if i == 0:
            a.plot(t[sel], np.asarray(run.reference)[sel], "k--", lw=1.2, label="reference")
        line, = a.plot(t[sel], np.asarray(run.true)[sel], lw=1.0,
                       label=f"{label} (Ts {run.Ts:g} s)")
        if len(axes) > 1 and (commands is None or label in commands):
            axes[1].step(t[sel], np.asarray(run.command)[sel], where="post", lw=0.7,
                         label=label, color=line.get_color())
    a.set_ylabel("displacement l [mm]")
    a.grid(True, alpha=0.3)
    a.legend(fontsize=7, loc="best", ncol=2)
    _title(a, title, runs_subtitle(runs) if subtitle else "")
    if len(axes) > 1:
        axes[1].set_ylabel("command u [V]\n(+10 Supply, 0 Keep, -10 Discharge)"
                           if commands is None else "command u [V]", fontsize=8)
        axes[1].grid(True, alpha=0.3)
        if commands is not None and axes[1].lines:
            axes[1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0))
    axes[-1].set_xlabel("time t [s]")
    return save_figures(fig, stem) if stem is not None else _done(fig, save)


def plot_errors(runs: Mapping[str, Run] | Run, *, skip: float | None = None,
                t_max: float | None = None, title: str = "", ax: AxesArg = None,
                fig: Figure | None = None, save: PathLike | None = None,
                titles: bool = True) -> Figure:
    """One panel per run: tracking error ``e = r - l`` [mm] against time [s].

    ``runs`` maps a label to a :class:`~mpc_muscle.sim.Run` (or is one run). Each panel is
    scaled to its own error after ``skip`` [s] (default each run's ``startup_skip``, min(5 s,
    duration / 2); the start-up, shaded and left out of the metrics), so a 0.4 mm and a 2 mm
    controller are both readable next to a 100 mm start-up; the grey band marks +-1 mm as a
    common yardstick and each panel's title gives its mean and max |e| [mm] over
    ``t >= skip`` (in the legend on axes that have a title of their own; ``titles=False``:
    neither). ``ax``: one ``Axes`` per run.
    """
    runs = _as_runs(runs)
    n = max(1, len(runs))
    fig, axes = _panels(n, ax, fig, figsize=(11, 1.45 * n + 0.9))
    skips = []
    # strict=False: no runs still get one (empty) panel
    for a, (label, run) in zip(axes, runs.items(), strict=False):
        sk = run.startup_skip if skip is None else float(skip)
        skips.append(sk)
        t, sel = _window(run, t_max)
        e = np.asarray(run.error)
        a.axhspan(-1.0, 1.0, color="0.9", zorder=0)
        a.axhline(0.0, color="0.4", lw=0.6)
        line, = a.plot(t[sel], e[sel], lw=0.9, color="C3")
        after = sel & (t >= sk)
        if sk > 0.0 and sel.any():
            a.axvspan(float(t[0]), min(sk, float(t[sel][-1])), color="0.85", alpha=0.6,
                      zorder=0, lw=0)
        if after.any():
            ea = np.abs(e[after])
            lim = max(1.2, 1.1 * float(ea.max()))
            a.set_ylim(-lim, lim)
            stats = (f"{label} (Ts {run.Ts:g} s): mean |e| {ea.mean():.2f} mm, "
                     f"max |e| {ea.max():.2f} mm")
            if titles and not _has_title(a):
                a.set_title(stats, fontsize=8, loc="left")
            elif titles:
                line.set_label(stats)
                a.legend(fontsize=7, loc="upper right")
        a.set_ylabel("e = r - l\n[mm]", fontsize=8)
        a.grid(True, alpha=0.3)
    if title and (ax is None or not fig.texts):
        fig.suptitle(title, fontsize=10)
    shaded = sorted(set(skips))
    axes[-1].set_xlabel("time t [s]" + (
        f" (shaded: start-up t < {' / '.join(f'{x:g}' for x in shaded)} s, not in the "
        "metrics)" if shaded and shaded[-1] > 0 else ""))
    return _done(fig, save)


def mode_segments(modes: Sequence[str], t: ArrayLike, Ts: float
                  ) -> dict[str, list[tuple[float, float]]]:
    """Return the runs of equal valve mode as ``{mode: [(start [s], length [s]), ...]}``.

    Sample k holds its mode from ``t[k]`` for ``Ts`` [s]; modes are the run's names
    (``SUPPLY``, ``KEEP``, ``DISCHARGE``).
    """
    tt = np.asarray(t, dtype=float)
    out: dict[str, list[tuple[float, float]]] = {}
    k = 0
    while k < len(modes):
        j = k
        while j + 1 < len(modes) and modes[j + 1] == modes[k]:
            j += 1
        out.setdefault(modes[k], []).append((float(tt[k]), float(tt[j] - tt[k] + Ts)))
        k = j + 1
    return out


def plot_valve_modes(runs: Mapping[str, Run], *, t_max: float | None = None, title: str = "",
                     ax: Axes | None = None, fig: Figure | None = None,
                     save: PathLike | None = None) -> Figure:
    """One strip per run: its valve mode (Supply / Keep / Discharge) as colour against time.

    Rows top to bottom in the order of ``runs``; ``ax``: the one ``Axes`` to draw into.
    """
    from matplotlib.patches import Patch

    n = max(1, len(runs))
    fig, axes = _panels(1, ax, fig, figsize=(11, 0.42 * n + 1.3))
    a = axes[0]
    names = list(runs)
    for row, label in enumerate(names):
        run = runs[label]
        t, sel = _window(run, t_max)
        segs = mode_segments([m for m, s in zip(run.mode, sel, strict=True) if s], t[sel], run.Ts)
        y = n - 1 - row
        for mode, spans in segs.items():
            a.broken_barh(spans, (y - 0.4, 0.8), facecolors=MODE_COLOURS.get(mode, "k"),
                          lw=0)
    a.set_yticks(range(n))
    a.set_yticklabels([f"{lb} (Ts {runs[lb].Ts:g} s)" for lb in reversed(names)], fontsize=8)
    a.set_ylim(-0.6, n - 0.4)
    a.set_xlabel("time t [s]")
    a.grid(True, axis="x", alpha=0.3)
    a.set_axisbelow(True)
    a.legend(handles=[Patch(color=c, label=m.capitalize()) for m, c in MODE_COLOURS.items()],
             fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0), title="valve mode",
             title_fontsize=7)
    _title(a, title)
    return _done(fig, save)


@overload
def plot_estimates(run: Run, stem: None = None, *, names: Sequence[str] | None = ...,
                   title: str = ..., ax: AxesArg = ..., fig: Figure | None = ...,
                   save: PathLike | None = ...) -> Figure: ...
@overload
def plot_estimates(run: Run, stem: PathLike, *, names: Sequence[str] | None = ...,
                   title: str = ..., ax: AxesArg = ..., fig: Figure | None = ...,
                   save: PathLike | None = ...) -> list[Path]: ...
def plot_estimates(run: Run, stem: PathLike | None = None, *,
                   names: Sequence[str] | None = None, title: str = "", ax: AxesArg = None,
                   fig: Figure | None = None,
                   save: PathLike | None = None) -> Figure | list[Path]:
    """Parameter estimates theta_i(k) of an adaptive run (Fig. 5.21, 5.32) against time.

    One panel per parameter, or all in one when ``ax`` is a single ``Axes``. ``names``: a
    label per parameter; default ``theta1 (a1) [-]`` ... ``theta3 (b1) [mm/V]`` from the
    catalogue model the run records, else ``theta1`` ... without a unit. Returns the
    figure (``stem`` given: writes PNG + PDF and returns their paths, the older call).
    """
    theta = getattr(run, "theta", None)
    if theta is None:
        raise ValueError("the run has no parameter estimates (not an adaptive controller)")
    t = np.asarray(run.t)
    th = np.asarray(theta, dtype=float)
    fig, axes = _panels(th.shape[1], ax, fig, figsize=(8, 1.8 * th.shape[1]))
    for i in range(th.shape[1]):
        a = axes[min(i, len(axes) - 1)]
        name = names[i] if names else _theta_name(run, i, th.shape[1])
        a.plot(t, th[:, i], lw=1.0, label=name)
        a.set_ylabel(name if len(axes) > 1 else "estimate", fontsize=8)
        a.grid(True, alpha=0.3)
    if len(axes) < th.shape[1]:
        axes[0].legend(fontsize=7)
    _title(axes[0], title)
    axes[-1].set_xlabel("time t [s]")
    return save_figures(fig, stem) if stem is not None else _done(fig, save)


def _theta_name(run: Run, i: int, n: int) -> str:
    """Label of estimate ``i`` of ``n``: a_j [-], then b_j [mm/V], from the run's model."""
    from . import catalog, configs

    name = str((run.config.get("controller") or {}).get("model"))
    try:   # the ARX order of the catalogue model the run records: a_1 .. a_na, b_1 .. b_nb
        na, nb, e = (m := configs.nominal(name)).na, m.nb, catalog.entry(name)
    except Exception:  # any failure: no recorded catalogue model: the label has no unit
        return f"theta{i + 1}"
    unit = f"{e.output.get('unit', '?')}/{e.input.get('unit', '?')}"
    return (f"theta{i + 1}" if na + nb != n else f"theta{i + 1} (a{i + 1}) [-]" if i < na
            else f"theta{i + 1} (b{i - na + 1}) [{unit}]")


@overload
def plot_hysteresis(loops: Mapping[str, tuple[ArrayLike, ArrayLike]], stem: None = None, *,
                    x_label: str = ..., y_label: str = ..., title: str = ...,
                    ax: Axes | None = ..., fig: Figure | None = ...,
                    save: PathLike | None = ...) -> Figure: ...
@overload
def plot_hysteresis(loops: Mapping[str, tuple[ArrayLike, ArrayLike]], stem: PathLike, *,
                    x_label: str = ..., y_label: str = ..., title: str = ...,
                    ax: Axes | None = ..., fig: Figure | None = ...,
                    save: PathLike | None = ...) -> list[Path]: ...
def plot_hysteresis(loops: Mapping[str, tuple[ArrayLike, ArrayLike]],
                    stem: PathLike | None = None, *, x_label: str = "pressure p [MPa]",
                    y_label: str = "displacement l [mm]", title: str = "",
                    ax: Axes | None = None, fig: Figure | None = None,
                    save: PathLike | None = None) -> Figure | list[Path]:
    """Hysteresis loops (Fig. 4.9-4.12): ``loops`` maps a label to ``(x, y)`` series.

    Returns the figure (``stem`` given: writes PNG + PDF and returns their paths).
    """
    fig, axes = _panels(1, ax, fig, figsize=(6.5, 5))
    a = axes[0]
    for i, (label, (x, y)) in enumerate(loops.items()):
        a.plot(np.asarray(x, dtype=float), np.asarray(y, dtype=float),
               "k-" if i == 0 else "-", lw=1.6 if i == 0 else 1.0, label=label)
    a.set_xlabel(x_label)
    a.set_ylabel(y_label)
    a.grid(True, alpha=0.3)
    a.legend(fontsize=8, loc="best")
    _title(a, title)
    return save_figures(fig, stem) if stem is not None else _done(fig, save)


@overload
def plot_bars(values: Mapping[str, Mapping[str, float]], stem: None = None, *,
              y_label: str = ..., title: str = ..., ax: Axes | None = ...,
              fig: Figure | None = ..., save: PathLike | None = ...) -> Figure: ...
@overload
def plot_bars(values: Mapping[str, Mapping[str, float]], stem: PathLike, *,
              y_label: str = ..., title: str = ..., ax: Axes | None = ...,
              fig: Figure | None = ..., save: PathLike | None = ...) -> list[Path]: ...
def plot_bars(values: Mapping[str, Mapping[str, float]], stem: PathLike | None = None, *,
              y_label: str = "mean abs. error [mm]", title: str = "", ax: Axes | None = None,
              fig: Figure | None = None, save: PathLike | None = None) -> Figure | list[Path]:
    """Plot grouped bars: ``values[group][series]`` (e.g. controller -> load -> error).

    Returns the figure (``stem`` given: writes PNG + PDF and returns their paths).
    """
    groups = list(values)
    series = sorted({s for g in groups for s in values[g]}, key=str)
    fig, axes = _panels(1, ax, fig, figsize=(max(6.0, 1.1 * len(groups)), 4))
    a = axes[0]
    w = 0.8 / max(1, len(series))
    x = np.arange(len(groups))
    for j, s in enumerate(series):
        a.bar(x + (j - (len(series) - 1) / 2) * w,
              [values[g].get(s, np.nan) for g in groups], w, label=str(s))
    a.set_xticks(x)
    a.set_xticklabels(groups, rotation=20, ha="right", fontsize=8)
    a.set_ylabel(y_label)
    a.grid(True, axis="y", alpha=0.3)
    a.legend(fontsize=8)
    _title(a, title)
    return save_figures(fig, stem) if stem is not None else _done(fig, save)


@overload
def plot_calibration(cal: Calibration, path: None = None, *, title: str = ...,
                     ax: AxesArg = ..., fig: Figure | None = ...,
                     save: PathLike | None = ...) -> Figure: ...
@overload
def plot_calibration(cal: Calibration, path: PathLike, *, title: str = ...,
                     ax: AxesArg = ..., fig: Figure | None = ...,
                     save: PathLike | None = ...) -> Path: ...
def plot_calibration(cal: Calibration, path: PathLike | None = None, *, title: str = "",
                     ax: AxesArg = None, fig: Figure | None = None,
                     save: PathLike | None = None) -> Figure | Path:
    """Measured vs calibrated-rig vs prior-rig response of each log of a rig calibration.

    One axis per log and fitted channel (displacement [mm], pressure [MPa] when logged),
    against time [s]; the legends give each rig's fit [%]. ``cal`` is a
    :class:`~mpc_muscle.rig.Calibration`. Returns the figure (``path`` given: writes it there,
    PNG, PDF or SVG, and returns the path, the older call).
    """
    units = {"displacement": "displacement l [mm]", "pressure": "pressure p [MPa]"}
    rows = [(i, ch) for i, fit in enumerate(cal.fit_percent_per_log) for ch in fit]
    fig, axes = _panels(len(rows), ax, fig, figsize=(9, 2.6 * len(rows)), sharex=False,
                        layout=None)
    preds = {i: (cal.predict(i), cal.predict(i, prior=True)) for i, _ in rows}
    for a, (i, ch) in zip(axes, rows, strict=False):   # no fitted channel: one empty panel
        log = cal.logs[i]
        a.plot(log.t, log.channels[ch], "-", color="0.6", lw=2.4, label="measured")
        a.plot(log.t, preds[i][0][ch], "C0-", lw=1.0,
               label=f"calibrated rig, fit {cal.fit_percent_per_log[i][ch]:.1f} %")
        a.plot(log.t, preds[i][1][ch], "C3--", lw=0.9,
               label=f"prior rig, fit {cal.prior_fit_percent[i][ch]:.1f} %")
        a.set_ylabel(units.get(ch, ch), fontsize=8)
        a.set_title(log.source, fontsize=8, loc="left")
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7, loc="best")
        a.set_xlabel("time t [s]", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    if ax is None:
        fig.tight_layout()
    return save_figure(fig, path) if path is not None else _done(fig, save)
