"""Units on the labels of the figures the report and the tutorials draw.

``plot_estimates`` labelled every ARX estimate ``[-]``, b1 [mm/V] included (issue 26 item 7).
"""

from __future__ import annotations

import numpy as np

from mpc_muscle import plotting
from mpc_muscle.sim import Run


def _run(model, n_theta, n=30):
    t = np.arange(n) * 0.1
    z = np.zeros(n)
    controller = {"type": "AdaptiveMPC"} | ({"model": model} if model else {})
    return Run(t=t, reference=z, measured=z, true=z, estimate=np.full(n, np.nan), command=z,
               mode=["KEEP"] * n, step_time=np.full(n, 1e-5), status=["ok"] * n,
               fallback=np.zeros(n, dtype=bool), iterations=np.zeros(n, dtype=np.int64),
               theta=np.ones((n, n_theta)), config={"Ts": 0.1, "controller": controller})


def test_estimates_are_labelled_with_the_units_of_the_runs_model():
    # before: ['theta1 [-]', 'theta2 [-]', 'theta3 [-]', 'theta4 [-]'] for G2's a1 a2 b1 b2
    labels = [a.get_ylabel() for a in plotting.plot_estimates(_run("thesis-g2", 4)).axes]
    assert labels == ["theta1 (a1) [-]", "theta2 (a2) [-]", "theta3 (b1) [mm/V]",
                      "theta4 (b2) [mm/V]"]
    labels = [a.get_ylabel() for a in plotting.plot_estimates(_run("thesis-g3", 3)).axes]
    assert labels == ["theta1 (a1) [-]", "theta2 (a2) [-]", "theta3 (b1) [mm/V]"]   # G3: nb 1


def test_estimates_of_an_unnamed_model_claim_no_unit():
    labels = [a.get_ylabel() for a in plotting.plot_estimates(_run(None, 3)).axes]
    assert labels == ["theta1", "theta2", "theta3"]
    # orders that do not match the estimate count: no guess
    assert [a.get_ylabel() for a in plotting.plot_estimates(_run("thesis-g3", 4)).axes] == [
        "theta1", "theta2", "theta3", "theta4"]
    # names given are used as given
    fig = plotting.plot_estimates(_run("thesis-g3", 3), names=["a", "b", "c"])
    assert [a.get_ylabel() for a in fig.axes] == ["a", "b", "c"]
