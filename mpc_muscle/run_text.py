"""Text about a :class:`~mpc_muscle.sim.Run`: its reference, name, figure title and one line.

The one text for a run's reference and sampling period that the figures
(:mod:`mpc_muscle.plotting`), the notebook views (:mod:`mpc_muscle.run_views`), ``Run``'s
``repr`` and the compare report use; below all of them (numpy only, no matplotlib), so that
plotting and the run views import it and not each other.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .sim import Run

__all__ = ["describe_reference", "run_label", "run_summary", "run_title"]

#: reference parameters with their unit, in the order they are described
_REF_UNITS = (("frequency", "Hz"), ("amplitude", "mm"), ("offset", "mm"), ("value", "mm"),
              ("low", "mm"), ("high", "mm"), ("period", "s"), ("t_step", "s"),
              ("initial", "mm"), ("final", "mm"))


def describe_reference(ref: Mapping[str, Any] | None) -> str:
    """One line for a reference's metadata (``Reference.config()``), e.g. a run's title.

    ``{"type": "Sine", "frequency": 0.2, "amplitude": 25, "offset": 95}`` gives
    ``"sine 0.2 Hz, amplitude 25 mm, offset 95 mm"``; unknown types list their numeric
    parameters; ``None`` or an empty mapping gives ``"reference unknown"``.
    """
    if not ref:
        return "reference unknown"
    kind = str(ref.get("type", "reference"))
    parts = []
    for key, unit in _REF_UNITS:
        v = ref.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            parts.append(f"{key} {v:g} {unit}")
    if kind == "Sine" and "frequency" in ref:
        parts[0] = f"{float(ref['frequency']):g} Hz"
    if not parts:
        parts = [f"{k} {v:g}" for k, v in ref.items()
                 if isinstance(v, (int, float)) and not isinstance(v, bool)][:4]
    if kind == "Samples":
        parts = [f"{ref.get('n', '?')} samples from {ref.get('source', '?')}"]
    name = {"Sine": "sine", "Rectangle": "rectangle", "Step": "step", "Staircase": "staircase",
            "PRBSReference": "PRBS", "Samples": "samples", "Constant": "constant"}.get(kind, kind)
    return ", ".join([name, *parts])


def run_label(run: Run) -> str:
    """Name of a run: its configuration (``config["configuration"]``), else ``"run"``."""
    return str(run.config.get("configuration") or "run")


def run_summary(run: Run) -> str:
    """One line on a run (``Run.__repr__``): controller, Ts, duration, samples, error, statuses.

    E.g. ``Run(MPC [MPC], Ts 0.1 s, 20 s, 200 samples, mean |e| 4.12 mm (skip 0 s),
    status solved 150 / fast_path 50)``; the mean |e| [mm] is over every sample that has a
    reference (``over K of N samples`` when some have none). A run without any reference says
    so instead of a NaN error: an open-loop record (``mm.record``, status ``open-loop``) reads
    ``Run(run [open loop], ..., open loop, no reference, status open-loop 600)``.
    """
    cfg = run.config
    n = int(run.t.size)
    open_loop = n > 0 and all(s == "open-loop" for s in run.status)
    kind = cfg.get("controller", {}).get("type", "?") if isinstance(
        cfg.get("controller"), Mapping) else ("open loop" if open_loop else "?")
    duration = float(cfg.get("duration", n * run.Ts))
    e = np.abs(np.asarray(run.error, dtype=float))
    has = np.isfinite(e)
    n_ref = int(np.count_nonzero(has))
    if not n:
        err = "mean |e| - (skip 0 s)"
    elif not n_ref:
        err = "open loop, no reference" if open_loop else "no reference"
    else:
        over = "" if n_ref == n else f" over {n_ref} of {n} samples"
        err = f"mean |e| {float(np.mean(e[has])):.2f} mm{over} (skip 0 s)"
    counts: dict[str, int] = {}
    for s in run.status:
        counts[s or "-"] = counts.get(s or "-", 0) + 1
    status = " / ".join(f"{k} {v}" for k, v in counts.items()) or "-"
    return (f"Run({run_label(run)} [{kind}], Ts {run.Ts:g} s, {duration:g} s, {n} samples, "
            f"{err}, status {status})")


def run_title(run: Run, label: str | None = None) -> str:
    """Title of a run's figure: ``"<label>: <reference>, Ts <Ts> s"``.

    ``label`` defaults to the run's configuration name (``config["configuration"]``), else the
    controller type; the reference comes from ``config["reference"]``.
    """
    cfg = run.config
    name = label if label is not None else str(
        cfg.get("configuration") or cfg.get("controller", {}).get("type", "run"))
    text = f"{describe_reference(cfg.get('reference'))}, Ts {run.Ts:g} s"
    return f"{name}: {text}" if name else text
