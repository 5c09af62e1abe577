"""Matplotlib figures (Agg backend: files, no screen), labelled with units."""

from __future__ import annotations

import io
import os
from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import ArrayLike  # noqa: E402

from ._io import atomic_write_bytes  # noqa: E402


def save_figure(fig: plt.Figure, path: str | os.PathLike[str]) -> Path:
    """Save ``fig`` atomically (format from the suffix: .png, .pdf, .svg) and close it."""
    p = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=p.suffix.lstrip(".") or "png", dpi=150, bbox_inches="tight")
    plt.close(fig)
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
    fig, axes = plt.subplots(rows, 1, figsize=(8, 3.2 * rows), sharex=True, squeeze=False)
    ax = axes[0, 0]
    ax.plot(tt, np.asarray(y, dtype=float), "k-", lw=1.2, label="measured")
    for label, yh in predictions.items():
        ax.plot(tt, np.asarray(yh, dtype=float), lw=0.9, label=label)
    ax.set_ylabel(y_label)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title)
    if u is not None:
        axes[1, 0].step(tt, np.asarray(u, dtype=float), where="post", lw=0.8, color="C3")
        axes[1, 0].set_ylabel(u_label)
        axes[1, 0].grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time t [s]")
    return save_figure(fig, path)
