"""Regenerate the frozen references of ``tests/reference/`` (see README.md there).

    python tests/reference/make_references.py

Each reference comes from a formulation written independently of the package: the MPC's
commands from the *sparse* QP (outputs as variables, equality-constrained to the ARX difference
equation) solved by quadprog; the On/Off optima by brute force over every one of the 3^P mode
sequences, with the ARX / Bouc-Wen difference equations written out term by term. Both writers
live in the tests (``test_mpc.sparse_move``, ``test_onoff_reference.reference_costs``) and never
call the package's condensing, QP layer or search. Every random draw is seeded, so a rerun
reproduces the files bit for bit (given the same numpy / quadprog builds).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from test_mpc import History, sparse_move  # noqa: E402
from test_onoff_reference import _case, reference_costs  # noqa: E402

from mpc_muscle import ARX  # noqa: E402

#: closed-loop MPC cases: model theta/orders, horizons, weights, bounds, reference profile
MPC_CASES = [
    # G3 (Eq. 5.49), rate-limited moves and a soft ceiling below the step
    dict(theta=[1.4406, -0.4619, 0.1766], na=2, nb=1, nk=1, Hp=10, Hu=5, Q=1.0, R=0.1,
         du_max=1.5, y_max=60.0, r=[80.0] * 40 + [20.0] * 40),
    # G4-like second-order input (nb = 2), narrow band of soft output bounds, Hu < Hp
    dict(theta=[1.2, -0.35, 0.25, 0.18], na=2, nb=2, nk=1, Hp=20, Hu=3, Q=1.0, R=0.05,
         du_max=2.0, y_min=5.0, y_max=45.0, r=[50.0] * 30 + [0.0] * 30 + [30.0] * 20),
    # third order with a delay, asymmetric rate bounds and only a floor
    dict(theta=[1.5, -0.7, 0.12, 0.3], na=3, nb=1, nk=2, Hp=15, Hu=15, Q=1.0, R=0.2,
         du_max=1.0, du_min=-3.0, y_min=-2.0, r=[40.0] * 40 + [-10.0] * 40),
]


def _fix_third(case: dict) -> dict:
    # three AR coefficients for na = 3 (poles 0.9, 0.6, 0.4)
    if case["na"] == 3:
        case = dict(case, theta=list(-np.poly([0.9, 0.6, 0.4])[1:]) + case["theta"][3:])
    return case


def mpc_reference() -> dict[str, np.ndarray]:
    """Closed loop of each case with quadprog's sparse-QP move as the controller."""
    out: dict[str, np.ndarray] = {}
    for i, case in enumerate(map(_fix_third, MPC_CASES)):
        m = ARX.from_theta(np.array(case["theta"]), case["na"], case["nb"], case["nk"], 0.1)
        hist = History(m, 0.0)
        r = np.array(case["r"], dtype=float)
        y, u = [0.0], []
        for k in range(r.size):
            preview = np.array([r[min(k + j, r.size - 1)] for j in range(case["Hp"])])
            uk = sparse_move(m, hist, preview, case["Hp"], case["Hu"], case["Q"], case["R"],
                             -10.0, 10.0, du_max=case.get("du_max"),
                             du_min=case.get("du_min"), y_min=case.get("y_min"),
                             y_max=case.get("y_max"))
            u.append(uk)
            y.append(hist.plant_step(uk))
        out[f"case{i}_y"] = np.array(y[:-1])   # y(k) measured before u(k)
        out[f"case{i}_u"] = np.array(u)
        out[f"case{i}_r"] = r
        out[f"case{i}_theta"] = np.array(case["theta"], dtype=float)
    return out


#: On/Off cases: structures (na, nb, nk), hybrid or not, horizon 9-10 (3^10 = 59,049 sequences)
ONOFF_STRUCTURES = [(2, 1, 1), (2, 2, 1), (3, 2, 1), (2, 1, 2)]


def onoff_reference() -> dict[str, np.ndarray]:
    """Brute-force optimal cost of long horizons (too slow to recompute in the default suite)."""
    out: dict[str, np.ndarray] = {}
    n = 0
    for s, (na, nb, nk) in enumerate(ONOFF_STRUCTURES):
        for hybrid in (False, True):
            rng = np.random.default_rng(3000 + 10 * s + hybrid)
            P = 10 if not hybrid else 9
            model, arx, l_hist, u_hist, w0, x, bw = _case(rng, na, nb, nk, hybrid)
            keep = ("hold", "zero-input")[n % 2]
            pen = (0.0, 0.0) if n % 3 else (2.0, 0.5)
            prev = int(rng.integers(3))
            r = rng.uniform(0, 45, P)
            seqs, costs = reference_costs(arx.theta, na, nb, nk, bw, l_hist, u_hist, w0, r,
                                          keep, prev, *pen)
            key = f"case{n}"
            out[f"{key}_structure"] = np.array([na, nb, nk, int(hybrid), P, prev])
            out[f"{key}_theta"] = arx.theta
            out[f"{key}_bw"] = (np.array([model.alpha, model.boucwen.A_bw, model.boucwen.beta,
                                          model.boucwen.gamma]) if hybrid else np.zeros(0))
            out[f"{key}_x"] = x
            out[f"{key}_r"] = r
            out[f"{key}_keep"] = np.array(keep)
            out[f"{key}_penalties"] = np.array(pen)
            out[f"{key}_best_cost"] = np.array(costs.min())
            out[f"{key}_best_seq"] = np.array(seqs[int(np.argmin(costs))])
            n += 1
    out["n_cases"] = np.array(n)
    return out


def main() -> None:
    np.savez_compressed(HERE / "mpc_soft_rate_closed_loop.npz", **mpc_reference())
    np.savez_compressed(HERE / "onoff_brute_force_long_horizon.npz", **onoff_reference())
    print("written:", *sorted(p.name for p in HERE.glob("*.npz")))


if __name__ == "__main__":
    main()
