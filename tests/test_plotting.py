"""Notebook-friendly figures: ``ax=`` / ``fig=``, a returned ``Figure``, saving on request.

The plotting functions draw into given axes or a new figure and return the figure; the older
``plot_*(..., stem)`` call still writes PNG + PDF and returns the paths; no backend is forced;
``Run.plot`` and ``Run.to_pandas`` (pandas optional, a clear ImportError without it).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO
from matplotlib.figure import Figure

from mpc_muscle import plotting
from mpc_muscle.run_views import PANDAS_HINT, describe_reference, run_title
from mpc_muscle.sim import Run


def _run(ts=0.1, n=60, modes=None, theta=False, name="AMPC"):
    t = np.arange(n) * ts
    r = 95.0 + 25.0 * np.sin(2 * np.pi * 0.2 * t)
    true = r - 0.5 * np.cos(t)
    cmd = np.where(np.arange(n) % 7 < 3, 10.0, np.where(np.arange(n) % 7 < 5, 0.0, -10.0))
    modes = modes or [{10.0: "SUPPLY", 0.0: "KEEP", -10.0: "DISCHARGE"}[c] for c in cmd]
    return Run(t=t, reference=r, measured=true + 0.1, true=true, estimate=np.full(n, np.nan),
               command=cmd, mode=modes, step_time=np.full(n, 1e-5), status=["ok"] * n,
               fallback=np.zeros(n, dtype=bool), iterations=np.zeros(n, dtype=np.int64),
               theta=np.column_stack([np.linspace(1, 2, n), np.linspace(0, -1, n)])
               if theta else None,
               config={"Ts": ts, "configuration": name, "seed": 1,
                       "reference": {"type": "Sine", "offset": 95.0, "amplitude": 25.0,
                                     "frequency": 0.2, "phase": 0.0}})


def test_describe_reference_and_title():
    run = _run()
    assert describe_reference(run.config["reference"]) == \
        "sine, 0.2 Hz, amplitude 25 mm, offset 95 mm"
    assert run_title(run) == "AMPC: sine, 0.2 Hz, amplitude 25 mm, offset 95 mm, Ts 0.1 s"
    assert describe_reference(None) == "reference unknown"
    assert describe_reference({"type": "Step", "initial": 0.0, "final": 50.0, "t_step": 1.0}) \
        == "step, t_step 1 s, initial 0 mm, final 50 mm"


def test_functions_return_a_figure_and_draw_into_given_axes(tmp_path):
    runs = {"AMPC": _run(), "PI": _run(ts=0.01, n=600, name="PI")}
    fig = plotting.plot_tracking(runs)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 2
    title = fig.axes[0].get_title()
    assert "sine, 0.2 Hz" in title
    assert "Ts 0.01 / 0.1 s" in title
    host = Figure()
    ax = host.subplots()
    assert plotting.plot_tracking(runs, ax=ax, title="mine") is host
    assert len(host.axes) == 1
    assert ax.get_title().startswith("mine")
    assert len(ax.lines) == 3
    # fig= gets its panels; a SubFigure's axes give the top-level figure back
    top = Figure()
    sub = top.subfigures(1, 2)[1]
    assert plotting.plot_errors(runs, ax=sub.subplots(2, 1)) is top
    f2 = Figure()
    assert plotting.plot_errors(runs, fig=f2, skip=1.0) is f2
    assert len(f2.axes) == 2
    t = runs["AMPC"].t[runs["AMPC"].t >= 1.0]
    expected = f"mean |e| {np.mean(np.abs(0.5 * np.cos(t))):.2f} mm"   # e = 0.5 cos t
    assert expected in f2.axes[0].get_title(loc="left")
    for f in (plotting.plot_valve_modes(runs), plotting.plot_estimates(_run(theta=True)),
              plotting.plot_hysteresis({"a": ([0, 1, 0], [0, 2, 1])}),
              plotting.plot_bars({"PI": {"0": 1.0, "3.5": 2.0}}),
              plotting.plot_compare([0, 1, 2], [1, 2, 3], {"model": [1, 2, 2.5]}, u=[0, 1, 0])):
        assert isinstance(f, Figure)
    one = Figure().subplots()
    plotting.plot_estimates(_run(theta=True), ax=one)
    assert len(one.lines) == 2
    assert one.get_legend() is not None
    assert not list(tmp_path.iterdir())                         # nothing saved unasked


def test_save_argument_and_the_older_stem_call(tmp_path):
    runs = {"AMPC": _run()}
    fig = plotting.plot_tracking(runs, save=tmp_path / "a.svg")
    assert isinstance(fig, Figure)
    assert (tmp_path / "a.svg").read_text().startswith("<?xml")
    paths = plotting.plot_tracking(runs, tmp_path / "legacy", title="old")
    assert paths == [tmp_path / "legacy.png", tmp_path / "legacy.pdf"]
    assert plotting.plot_compare([0, 1], [0, 1], {}, tmp_path / "c.png") == tmp_path / "c.png"
    assert plotting.plot_bars({"x": {"a": 1.0}}, tmp_path / "b")[0].exists()
    assert plotting.plot_errors(runs, save=tmp_path / "e.png") is not None
    assert (tmp_path / "e.png").read_bytes()[:4] == b"\x89PNG"


def test_mode_segments_and_strip():
    segs = plotting.mode_segments(["SUPPLY", "SUPPLY", "KEEP", "DISCHARGE", "SUPPLY"],
                                  np.arange(5) * 0.1, 0.1)
    assert segs["SUPPLY"] == [(0.0, pytest.approx(0.2)), (pytest.approx(0.4), 0.1)]
    assert segs["KEEP"] == [(pytest.approx(0.2), 0.1)]
    fig = plotting.plot_valve_modes({"relay": _run(), "pred": _run()})
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["pred (Ts 0.1 s)", "relay (Ts 0.1 s)"]
    assert {t.get_text() for t in ax.get_legend().get_texts()} == {"Supply", "Keep", "Discharge"}


def test_run_plot_and_titles():
    run = _run()
    fig = run.plot()
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 3
    assert fig.axes[0].get_title() == run_title(run)
    assert "e = r - l" in fig.axes[1].get_ylabel()
    host = Figure()
    ax = host.subplots()
    assert run.plot(ax=ax) is host
    assert "Ts 0.1 s" in ax.get_title()


def test_no_backend_is_forced_and_pyplot_stays_out():
    code = ("import sys\nimport mpc_muscle as mm\nimport numpy as np\n"
            "g3 = mm.catalog.load('thesis-g3')\n"
            "run = mm.simulate(mm.ModelPlant(g3), mm.PI(Ts=0.1, kp=0.5, ki=1.0), 95.0, 1.0)\n"
            "assert 'matplotlib' not in sys.modules\n"
            "fig = run.plot()\n"
            "mm.plotting.plot_errors({'PI': run}).savefig(__import__('io').BytesIO())\n"
            "import matplotlib\n"
            "assert 'matplotlib.pyplot' not in sys.modules\n"
            "print(type(fig).__name__, matplotlib.get_backend())\n")
    env = {"PATH": "/usr/bin:/bin", "MPLBACKEND": "svg", "PYTHONPATH": str(REPO)}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         cwd=REPO, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["Figure", "svg"]


def test_to_pandas():
    pd = pytest.importorskip("pandas", reason="pandas is an optional extra (mpc-muscle[pandas])")
    run = _run(theta=True)
    run.pressure = np.linspace(0, 0.2, run.t.size)
    df = run.to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert df.index.name == "t [s]"
    np.testing.assert_array_equal(df.index.to_numpy(), run.t)
    assert list(df.columns) == ["reference [mm]", "measured [mm]", "true [mm]", "estimate [mm]",
                                "error [mm]", "command [V]", "mode", "step_time [s]", "status",
                                "fallback", "iterations", "theta1", "theta2", "pressure [MPa]"]
    np.testing.assert_array_equal(df["error [mm]"].to_numpy(), run.error)
    assert df["mode"].iloc[0] == "SUPPLY"
    assert df["fallback"].dtype == bool
    assert df.attrs["config"] == run.config
    assert df.attrs["config"] is not run.config
    assert df.attrs["Ts"] == 0.1


def test_to_pandas_without_pandas_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)        # import pandas -> ImportError
    with pytest.raises(ImportError, match=r"pip install mpc-muscle\[pandas\]"):
        _run().to_pandas()
    assert "mpc-muscle[pandas]" in PANDAS_HINT


def _startup_run(n=200, ts=0.1):
    """20 s: a 100 mm start-up error for t < 3 s, then e = 0.5 cos t (under 3 mm)."""
    run = _run(ts=ts, n=n)
    t = run.t
    run.true = run.reference - np.where(t < 3.0, 100.0, 0.5 * np.cos(t))
    return run


def test_a_single_run_is_accepted():
    run = _run()
    fig = plotting.plot_tracking(run)
    assert isinstance(fig, Figure)
    assert "AMPC (Ts 0.1 s)" in [
        t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    fig = plotting.plot_errors(run)
    assert len(fig.axes) == 1
    assert fig.axes[0].get_title(loc="left").startswith("AMPC (Ts 0.1 s)")


def test_error_axis_is_scaled_after_the_startup_by_default():
    run = _startup_run()
    assert run.startup_skip == 5.0                              # min(5 s, 20 s / 2)
    a = plotting.plot_errors({"AMPC": run}).axes[0]
    assert a.get_ylim()[1] < 1.5                                # 0.5 mm visible, not +-110 mm
    # start-up shaded (axvspan: a Rectangle from matplotlib 3.9, a Polygon before)
    assert any(p.get_patch_transform().transform(p.get_path().vertices)[:, 0].min() == 0.0
               for p in a.patches)
    assert "start-up t < 5 s" in a.get_xlabel()
    e_panel = run.plot().axes[1]
    assert e_panel.get_ylim()[1] < 1.5
    assert len(e_panel.patches) >= 2
    run.config["metrics_skip"] = 1.0                            # compare's skip is the default
    assert plotting.plot_errors(run).axes[0].get_ylim()[1] > 100
    assert plotting.plot_errors(run, skip=4.0).axes[0].get_ylim()[1] < 1.5


def test_given_axes_keep_their_title_and_get_a_layout():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.text import Text

    run = _startup_run()
    host = Figure(figsize=(8, 6))
    a, b, c = host.subplots(3, 1)
    a.set_title("my experiment")
    run.plot(ax=a)
    assert a.get_title() == "my experiment"
    b.set_title("errors")
    plotting.plot_errors({"AMPC": run}, ax=[b], title="ignored on a titled figure")
    assert b.get_title() == "errors"
    assert b.get_title(loc="left") == ""
    assert "mean |e|" in b.get_legend().get_texts()[0].get_text()   # the stats moved there
    plotting.plot_tracking({"AMPC": run}, ax=a)
    plotting.plot_errors({"AMPC": run}, ax=[c])
    assert host.get_layout_engine() is not None                 # constrained layout set
    FigureCanvasAgg(host).draw()
    r = host.canvas.get_renderer()
    xlabel = a.xaxis.label.get_window_extent(r)                 # "time t [s]" of the top panel
    titles = [t for t in b.get_children() + c.get_children() if (isinstance(t, Text)
              and t.get_text() in ("errors",)) or (isinstance(t, Text) and "mean |e|" in
                                                    t.get_text() and t.axes is c)]
    assert titles
    assert not any(xlabel.overlaps(t.get_window_extent(r)) for t in titles)
    assert run.plot().get_layout_engine() is not None


def test_tracking_commands_of_chosen_runs_only():
    runs = {"PI": _run(ts=0.01, n=600, name="PI"), "relay": _run(name="relay")}
    fig = plotting.plot_tracking(runs, commands=["PI"])
    assert len(fig.axes[0].lines) == 3
    assert len(fig.axes[1].lines) == 1
    assert fig.axes[1].get_ylabel() == "command u [V]"
    assert len(plotting.plot_tracking(runs).axes[1].lines) == 2
