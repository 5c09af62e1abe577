"""Views of a :class:`~mpc_muscle.sim.Run` for notebooks: a titled figure, a pandas DataFrame.

The bodies of ``Run.plot`` and ``Run.to_pandas`` (``sim.py`` keeps thin methods); the text
of a run (reference, name, title, one line) is :mod:`mpc_muscle.run_text`'s, re-exported here.
Neither matplotlib nor pandas is imported before one of these views is asked for; pandas is an
optional extra (``pip install mpc-muscle[pandas]``).
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING, Any

import numpy as np

from .run_text import describe_reference, run_label, run_summary, run_title

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .sim import Run

__all__ = ["PANDAS_HINT", "describe_reference", "run_label", "run_plot", "run_summary",
           "run_title", "run_to_pandas"]

#: what to install when pandas is missing
PANDAS_HINT = "pip install mpc-muscle[pandas]"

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
