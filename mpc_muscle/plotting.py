"""Matplotlib figures labelled with units.

The figures are :class:`matplotlib.figure.Figure` objects made without pyplot, so importing or
using this module never selects a backend or opens a window (a notebook or ``MPLBACKEND``
keeps its own); saving renders with Agg whatever the backend.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from ._io import atomic_write_bytes

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from .rig.calibration import Calibration
    from .sim import Run


def _subplots(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float],
              **kw: Any) -> tuple[Figure, Any]:
    """Return a ``Figure`` and its axes, as ``pyplot.subplots`` but without pyplot's state.

    ``figsize`` is (width, height) [inch]; the axes are one ``Axes`` or an array of them, as
    ``Figure.subplots`` returns them for ``kw``.
    """
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kw)


def _column(nrows: int, *, figsize: tuple[float, float], **kw: Any) -> tuple[Figure, list[Axes]]:
    """Return a ``Figure`` and its column of ``nrows`` axes (top first), sharing the x axis.

    ``figsize`` is (width, height) [inch]; ``kw`` goes to ``Figure.subplots``.
    """
    fig, axes = _subplots(nrows, 1, figsize=figsize, sharex=True, squeeze=False, **kw)
    return fig, list(axes[:, 0])


def _single(*, figsize: tuple[float, float]) -> tuple[Figure, Axes]:
    """Return a ``Figure`` of ``figsize`` (width, height) [inch] and its one ``Axes``."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots()


def save_figure(fig: Figure, path: str | os.PathLike[str]) -> Path:
    """Save ``fig`` atomically (format from the suffix: .png, .pdf, .svg) and close it."""
    p = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=p.suffix.lstrip(".") or "png", dpi=150, bbox_inches="tight")
    return atomic_write_bytes(p, buf.getvalue())


def plot_compare(t: ArrayLike, y: ArrayLike, predictions: Mapping[str, ArrayLike],
                 path: str | os.PathLike[str], *, u: ArrayLike | None = None,
                 y_label: str = "displacement l [mm]", u_label: str = "input u [V]",
                 title: str = "") -> Path:
    """Measured output against model predictions (one-step, k-step, free run), Fig. 5.6 style.

    ``predictions`` maps a legend label (e.g. ``"one-step, fit 98.1 %"``) to a series.
    """
    tt = np.asarray(t, dtype=float)
    rows = 2 if u is not None else 1
    fig, axes = _column(rows, figsize=(8, 3.2 * rows))
    ax = axes[0]
    ax.plot(tt, np.asarray(y, dtype=float), "k-", lw=1.2, label="measured")
    for label, yh in predictions.items():
        ax.plot(tt, np.asarray(yh, dtype=float), lw=0.9, label=label)
    ax.set_ylabel(y_label)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title)
    if u is not None:
        axes[1].step(tt, np.asarray(u, dtype=float), where="post", lw=0.8, color="C3")
        axes[1].set_ylabel(u_label)
        axes[1].grid(True, alpha=0.3)
    axes[-1].set_xlabel("time t [s]")
    return save_figure(fig, path)


def save_figures(fig: Figure, stem: str | os.PathLike[str],
                 formats: tuple[str, ...] = ("png", "pdf")) -> list[Path]:
    """Save ``fig`` as ``<stem>.png`` and ``<stem>.pdf`` (atomically) and close it."""
    p = Path(stem)
    base = p.with_suffix("") if p.suffix in (".png", ".pdf", ".svg") else p
    paths = []
    for fmt in formats:
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=150, bbox_inches="tight")
        paths.append(atomic_write_bytes(base.with_name(f"{base.name}.{fmt}"), buf.getvalue()))
    return paths


def plot_tracking(runs: Mapping[str, Run], stem: str | os.PathLike[str], *,
                  title: str = "", t_max: float | None = None) -> list[Path]:
    """Plot reference vs displacement (top) and command / valve mode (bottom) of several runs.

    ``runs`` maps a legend label to a :class:`~mpc_muscle.sim.Run`; the reference of the first
    run is drawn in black. ``t_max`` [s] limits the time axis. Writes PNG + PDF.
    """
    fig, (ax, axu) = _column(2, figsize=(9, 6.2), gridspec_kw={"height_ratios": [2, 1]})
    first = True
    for label, run in runs.items():
        t = np.asarray(run.t)
        sel = t <= (t_max if t_max is not None else t[-1])
        if first:
            ax.plot(t[sel], np.asarray(run.reference)[sel], "k--", lw=1.2,
                    label="reference")
            first = False
        ax.plot(t[sel], np.asarray(run.true)[sel], lw=1.0, label=label)
        axu.step(t[sel], np.asarray(run.command)[sel], where="post", lw=0.7,
                 label=label)
    ax.set_ylabel("displacement l [mm]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best", ncol=2)
    if title:
        ax.set_title(title, fontsize=10)
    axu.set_ylabel("command u [V]\n(+10 Supply, 0 Keep, -10 Discharge)", fontsize=8)
    axu.set_xlabel("time t [s]")
    axu.grid(True, alpha=0.3)
    return save_figures(fig, stem)


def plot_estimates(run: Run, stem: str | os.PathLike[str], *,
                   names: Sequence[str] | None = None, title: str = "") -> list[Path]:
    """Parameter estimates theta_i(k) of an adaptive run (Fig. 5.21, 5.32) against time."""
    theta = getattr(run, "theta", None)
    if theta is None:
        raise ValueError("the run has no parameter estimates (not an adaptive controller)")
    t = np.asarray(run.t)
    th = np.asarray(theta, dtype=float)
    fig, axes = _column(th.shape[1], figsize=(8, 1.8 * th.shape[1]))
    for i in range(th.shape[1]):
        a = axes[i]
        a.plot(t, th[:, i], lw=1.0)
        a.set_ylabel(names[i] if names else f"theta{i + 1} [-]", fontsize=8)
        a.grid(True, alpha=0.3)
    if title:
        axes[0].set_title(title, fontsize=10)
    axes[-1].set_xlabel("time t [s]")
    return save_figures(fig, stem)


def plot_hysteresis(loops: Mapping[str, tuple[ArrayLike, ArrayLike]],
                    stem: str | os.PathLike[str], *, x_label: str = "pressure p [MPa]",
                    y_label: str = "displacement l [mm]", title: str = "") -> list[Path]:
    """Hysteresis loops (Fig. 4.9-4.12): ``loops`` maps a label to ``(x, y)`` series."""
    fig, ax = _single(figsize=(6.5, 5))
    for i, (label, (x, y)) in enumerate(loops.items()):
        ax.plot(np.asarray(x, dtype=float), np.asarray(y, dtype=float),
                "k-" if i == 0 else "-", lw=1.6 if i == 0 else 1.0, label=label)
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    if title:
        ax.set_title(title, fontsize=10)
    return save_figures(fig, stem)


def plot_bars(values: Mapping[str, Mapping[str, float]], stem: str | os.PathLike[str], *,
              y_label: str = "mean abs. error [mm]", title: str = "") -> list[Path]:
    """Plot grouped bars: ``values[group][series]`` (e.g. controller -> load -> error)."""
    groups = list(values)
    series = sorted({s for g in groups for s in values[g]}, key=str)
    fig, ax = _single(figsize=(max(6.0, 1.1 * len(groups)), 4))
    w = 0.8 / max(1, len(series))
    x = np.arange(len(groups))
    for j, s in enumerate(series):
        ax.bar(x + (j - (len(series) - 1) / 2) * w,
               [values[g].get(s, np.nan) for g in groups], w, label=str(s))
    ax.set_xticks(x)
    ax.set_xticklabels(groups, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel(y_label)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return save_figures(fig, stem)


def plot_calibration(cal: Calibration, path: str | os.PathLike[str], *,
                     title: str = "") -> Path:
    """Measured vs calibrated-rig vs prior-rig response of each log of a rig calibration.

    One axis per log and fitted channel (displacement [mm], pressure [MPa] when logged),
    against time [s]; the legends give each rig's fit [%]. ``cal`` is a
    :class:`~mpc_muscle.rig.Calibration`; the figure is written to ``path`` (PNG, PDF, SVG).
    """
    units = {"displacement": "displacement l [mm]", "pressure": "pressure p [MPa]"}
    rows = [(i, ch) for i, fit in enumerate(cal.fit_percent_per_log) for ch in fit]
    fig, axes = _subplots(len(rows), 1, figsize=(9, 2.6 * len(rows)), squeeze=False)
    preds = {i: (cal.predict(i), cal.predict(i, prior=True)) for i, _ in rows}
    for ax, (i, ch) in zip(axes[:, 0], rows):
        log = cal.logs[i]
        ax.plot(log.t, log.channels[ch], "-", color="0.6", lw=2.4, label="measured")
        ax.plot(log.t, preds[i][0][ch], "C0-", lw=1.0,
                label=f"calibrated rig, fit {cal.fit_percent_per_log[i][ch]:.1f} %")
        ax.plot(log.t, preds[i][1][ch], "C3--", lw=0.9,
                label=f"prior rig, fit {cal.prior_fit_percent[i][ch]:.1f} %")
        ax.set_ylabel(units.get(ch, ch), fontsize=8)
        ax.set_title(log.source, fontsize=8, loc="left")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
        ax.set_xlabel("time t [s]", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
