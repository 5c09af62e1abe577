"""Timing and accuracy of BoucWenOscillator.simulate on the Noel-Schoukens validation sets.

Run ``python benchmarks/bench_oscillator.py [data folder] [--json PATH] [--quick]``; the default
folder is ``../shared/data/boucwen-benchmark`` beside the checkout. Prints, per record and input
interpolation, the NRMSE ``rms(y - yhat) / rms(y)`` and the wall time, split into input
upsampling and RK4 integration (15 kHz); one run per case (no contender). Results as JSON,
default ``benchmarks/results/bench_oscillator.json``; ``--quick`` uses the first 300 samples.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from _results import Results, add_arguments

from mpc_muscle.dynamics.oscillator import BoucWenOscillator, upsample_input

FS, UPSAMPLE = 750.0, 20
DEFAULT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "boucwen-benchmark"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", default=str(DEFAULT))
    add_arguments(ap, "bench_oscillator")
    args = ap.parse_args(argv)
    folder = Path(args.folder)
    res = Results("bench_oscillator", args, interleaved=False)
    model = BoucWenOscillator()
    model.simulate(np.zeros(10))  # build the CasADi Functions once
    cases = [("val_multisine.csv", dict(periodic=True, warmup_periods=1)),
             ("val_sinesweep.csv", {})]
    for name, kw in cases:
        if not (folder / name).is_file():
            print(f"SKIP {name}: not in {folder}")
            continue
        u, y = np.loadtxt(folder / name, delimiter=",", skiprows=1).T
        if args.quick:
            u, y = u[:300], y[:300]
        for interp in ("fft", "spline", "zoh"):
            t0 = time.perf_counter()
            if interp != "zoh":
                upsample_input(u, 2 * UPSAMPLE, interp, periodic=bool(kw))
            t1 = time.perf_counter()
            yhat = model.simulate(u, FS, UPSAMPLE, interp=interp, **kw)
            t2 = time.perf_counter()
            e = np.sqrt(np.mean((y - yhat) ** 2) / np.mean(y ** 2))
            n_steps = u.size * UPSAMPLE * (1 + kw.get("warmup_periods", 0))
            print(f"{name:18s} {interp:6s} NRMSE {100 * e:8.4f} %  simulate {t2 - t1:5.2f} s "
                  f"(upsampling alone {t1 - t0:5.2f} s, {n_steps} RK4 steps)")
            res.case(f"{name.removesuffix('.csv')} {interp}", [t2 - t1], unit="s",
                     nrmse_percent=100 * float(e), upsampling_s=t1 - t0, rk4_steps=n_steps)
    res.write()


if __name__ == "__main__":
    main()
