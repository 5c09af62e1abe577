"""Views of a :class:`~mpc_muscle.sim.Run` for notebooks: a titled figure, a pandas DataFrame.

The bodies of ``Run.plot`` and ``Run.to_pandas`` (``sim.py`` keeps thin methods), and the one
text for a run's reference and sampling period that figures and the compare report use as
titles. Neither matplotlib nor pandas is imported before one of these views is asked for;
pandas is an optional extra (``pip install mpc-muscle[pandas]``).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .sim import Run

__all__ = ["PANDAS_HINT", "describe_reference", "run_label", "run_plot", "run_summary",
           "run_title", "run_to_pandas"]

#: what to install when pandas is missing
PANDAS_HINT = "pip install mpc-muscle[pandas]"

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
    status solved 150 / fast_path 50)``; the mean |e| [mm] is over every sample.
    """
    cfg = run.config
    kind = cfg.get("controller", {}).get("type", "?") if isinstance(
        cfg.get("controller"), Mapping) else "?"
    n = int(run.t.size)
    duration = float(cfg.get("duration", n * run.Ts))
    err = f"{float(np.mean(np.abs(run.error))):.2f} mm" if n else "-"
    counts: dict[str, int] = {}
    for s in run.status:
        counts[s or "-"] = counts.get(s or "-", 0) + 1
    status = " / ".join(f"{k} {v}" for k, v in counts.items()) or "-"
    return (f"Run({run_label(run)} [{kind}], Ts {run.Ts:g} s, {duration:g} s, {n} samples, "
            f"mean |e| {err} (skip 0 s), status {status})")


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


def run_plot(run: Run, ax: Axes | None = None, *, label: str | None = None) -> Figure:
    """Figure of one run: reference and displacement, error, valve command (``Run.plot``).

    With ``ax``, only the reference and the true displacement [mm] are drawn into it (and its
    figure returned; a title the axes already has is kept); without, a new figure
    (constrained layout) of three panels: displacement, tracking error ``r - l`` [mm] scaled
    to the error after the start-up ``run.startup_skip`` [s] (shaded), command [V]. Titled
    with the reference and Ts (:func:`run_title`).
    """
    from .plotting import plot_errors, plot_tracking

    name = label if label is not None else run_label(run)
    title = run_title(run, label)
    if ax is not None:
        return plot_tracking({name: run}, ax=ax, title=title, subtitle=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 7.5), layout="constrained")
    a_l, a_e, a_u = fig.subplots(3, 1, sharex=True,
                                 gridspec_kw={"height_ratios": [2, 1.2, 1]})
    plot_tracking({name: run}, ax=[a_l, a_u], title=title, subtitle=False)
    plot_errors({name: run}, ax=[a_e], titles=False, skip=run.startup_skip)
    a_e.set_xlabel("")
    return fig


def run_to_pandas(run: Run) -> Any:
    """Return the run as a ``pandas.DataFrame`` indexed by ``t [s]`` (``Run.to_pandas``).

    Columns carry their unit as in the run's CSV: ``reference [mm]``, ``measured [mm]``,
    ``true [mm]``, ``estimate [mm]``, ``error [mm]`` (``r - l_true``), ``command [V]``,
    ``mode``, ``step_time [s]``, ``status``, ``fallback``, ``iterations``, then
    ``theta1 .. theta<n>`` (adaptive runs) and ``pressure [MPa]`` (when recorded).
    ``df.attrs["config"]`` holds a copy of the run's configuration, ``df.attrs["Ts"]`` the
    sampling period [s].

    Raises
    ------
    ImportError
        pandas is not installed (``pip install mpc-muscle[pandas]``).
    """
    try:
        import pandas as pd
    except ImportError as exc:
        raise ImportError(f"Run.to_pandas() needs pandas, an optional extra: {PANDAS_HINT} "
                          "(or pip install pandas)") from exc
    cols: dict[str, Any] = {
        "reference [mm]": run.reference, "measured [mm]": run.measured, "true [mm]": run.true,
        "estimate [mm]": run.estimate, "error [mm]": run.error, "command [V]": run.command,
        "mode": list(run.mode), "step_time [s]": run.step_time, "status": list(run.status),
        "fallback": np.asarray(run.fallback, dtype=bool),
        "iterations": np.asarray(run.iterations, dtype=np.int64)}
    if run.theta is not None:
        for i in range(run.theta.shape[1]):
            cols[f"theta{i + 1}"] = run.theta[:, i]
    if run.pressure is not None:
        cols["pressure [MPa]"] = run.pressure
    df = pd.DataFrame(cols, index=pd.Index(np.asarray(run.t, dtype=float), name="t [s]"))
    df.attrs["config"] = copy.deepcopy(run.config)
    df.attrs["Ts"] = run.Ts
    return df
