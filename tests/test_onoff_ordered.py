"""Predictive On/Off arithmetic in a stated order: no BLAS kernel changes a cost (issue 26 item 1).

The searches of :mod:`mpc_muscle.controllers.onoff` write the state-space products and the sums
of squared errors that the exported C repeats as plain IEEE operations in a fixed order
(:mod:`mpc_muscle._ordered`). numpy's ``@`` and ``einsum`` leave that order to the BLAS build,
its CPU kernel and its threads: with the products left to numpy, OpenBLAS's SSE kernel
(``OPENBLAS_CORETYPE=Nehalem``, no fused multiply-add) changed 16 of 160 optimal costs of the
second-order model against the default kernel of the same machine.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from mpc_muscle._ordered import affine_rows, sum_squares

_COSTS = r"""
import json, sys
import numpy as np
import mpc_muscle as mm
G3, G4, BW = (mm.catalog.load(n) for n in ("thesis-g3", "thesis-g4", "thesis-g4-bw"))
out = []
for model, kw in [(G3, dict(horizon=4)), (G3, dict(horizon=6, method="bnb", switch_penalty=1.0)),
                  (G3, dict(horizon=11, method="bnb")), (G3, dict(horizon=7, keep="zero-input")),
                  (G4, dict(horizon=6, method="enumerate", supply_penalty=1.0)),
                  (G4, dict(horizon=9, method="bnb")), (BW, dict(horizon=4, method="bnb"))]:
    c = mm.PredictiveOnOff(model, **kw)
    rng = np.random.default_rng(0)
    for k in range(30):
        r = 50.0 + 30.0 * np.sin((k + np.arange(1, c.horizon + 1)) / 7.0)
        c.step(40.0 + 30.0 * np.sin(k / 5.0) + rng.normal(), r)
        out.append([float(c.info.extra["cost"]).hex(), c.info.extra["mode"].value])
print(json.dumps(out))
"""


def _costs_with(env_update: dict[str, str]) -> list[list[str]]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("OPENBLAS_")}
    env.update(env_update)
    res = subprocess.run([sys.executable, "-c", _COSTS], env=env, capture_output=True,
                         text=True, timeout=600, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _numpy_uses_openblas() -> bool:
    try:
        cfg = np.show_config(mode="dicts").get("Build Dependencies", {})
    except TypeError:  # numpy < 1.26 only prints it; its build info is a module attribute
        cfg = {k: getattr(np.__config__, k) for k in dir(np.__config__) if k.endswith("_info")}
    return "openblas" in json.dumps(cfg, default=str).lower()


@pytest.mark.skipif(not _numpy_uses_openblas(),
                    reason="numpy is not built with OpenBLAS: its kernel cannot be chosen")
def test_costs_are_the_same_under_another_blas_kernel():
    default = _costs_with({})
    for env in ({"OPENBLAS_CORETYPE": "Nehalem"}, {"OPENBLAS_CORETYPE": "Sandybridge",
                                                    "OPENBLAS_NUM_THREADS": "1"}):
        other = _costs_with(env)
        assert len(other) == len(default) == 210
        diff = [k for k, (a, b) in enumerate(zip(default, other, strict=True)) if a != b]
        assert not diff, f"{env}: {len(diff)} of {len(default)} steps differ, first {diff[:5]}"


def test_affine_rows_is_one_rounded_operation_at_a_time():
    rng = np.random.default_rng(4)
    for nx, K in ((1, 7), (2, 7), (3, 7), (1, 3), (2, 3), (3, 2)):   # wide and tall (n = 5)
        X = rng.normal(size=(5, nx)) * 10.0 ** rng.integers(-6, 6, size=(5, nx))
        M = rng.normal(size=(nx, K))
        c = rng.normal(size=K)
        got, bare = affine_rows(X, M, c), affine_rows(X, M)
        assert got.shape == bare.shape == (5, K)
        for n in range(5):
            for k in range(K):
                t = float(X[n, 0]) * float(M[0, k])
                for i in range(1, nx):
                    t = t + float(X[n, i]) * float(M[i, k])
                assert bare[n, k] == t
                assert got[n, k] == t + float(c[k])
    # the products rounded before the add: a fused multiply-add keeps the low bits of a * a
    a = 1.0 + 2.0 ** -30
    assert affine_rows(np.array([[a, 1.0]]), np.array([[a], [-(a * a)]]), np.zeros(1))[0, 0] == 0.0


def test_sum_squares_adds_along_the_last_axis_left_to_right():
    e = np.array([[1e8, 1.0, -1.0, 0.5], [3.0, 4.0, 0.0, 1e-9]])
    for row, want in zip(sum_squares(e), e.tolist(), strict=True):
        t = want[0] * want[0]
        for v in want[1:]:
            t = t + v * v
        assert row == t
    # 1e16 + 1 rounds away before the next term; a pairwise sum would keep it
    big = np.array([[1e8, 1.0, 1.0, 1.0]])
    assert sum_squares(big)[0] == 1e16
    assert sum_squares(np.zeros((3, 0))).tolist() == [0.0, 0.0, 0.0]
    assert sum_squares(np.array([[2.0]]))[0] == 4.0
