"""Verb ``export``: a configuration's controller as C99 (:func:`mpc_muscle.codegen.export`).

``--target CORE [--float single] [--run-qemu LOG]`` also builds it for a Cortex-M core
(:meth:`~mpc_muscle.codegen.export.Export.cross_compile`) and replays a log's measurements
and references through QEMU (docs/embedded.md).
"""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["add_target_options", "cmd_export"]

#: the periods the work per step is put against [s]
PERIODS = (0.001, 0.01, 0.1)


def add_target_options(p: argparse.ArgumentParser) -> None:
    """Add ``--target``, ``--float`` and ``--run-qemu`` to the ``export`` verb's parser."""
    p.add_argument("--target", choices=("cortex-m7", "cortex-m4f", "cortex-m33"),
                   help="also build for this Cortex-M core (arm-none-eabi-gcc) and print its "
                   "flash / RAM bytes")
    p.add_argument("--float", dest="precision", choices=("double", "single"), default="double",
                   help="arithmetic of the --target build (single: cortex-m4f, cortex-m33 only; "
                   "default double)")
    p.add_argument("--run-qemu", metavar="LOG", help="replay the log's measurements l [mm] and "
                   "references r [mm] (a run's CSV or a plain CSV log) on the target under "
                   "qemu-system-arm; print the equality with the Python controller and the "
                   "instructions per step")


def cmd_export(args: argparse.Namespace) -> int:
    """Export configuration ``args.config`` to ``args.out``; print files and memory footprint.

    A controller that cannot be exported, a bad ``--name`` or no C compiler is a ValueError
    (exit 2); a compilation that fails is a :class:`~mpc_muscle.exceptions.SolverError`
    (exit 1). With ``--target`` the Cortex-M build's sizes follow; with ``--run-qemu LOG`` the
    replay of the log on the emulated core (a log without a reference column, or a
    ``--run-qemu`` without ``--target``, is a ValueError).
    """
    from .. import codegen
    from ..configs import resolve

    target = getattr(args, "target", None)
    log = getattr(args, "run_qemu", None)
    if log is not None and target is None:
        raise ValueError("--run-qemu needs --target (the core to replay the log on)")
    if target is not None:          # a refused build writes nothing
        from ..codegen.cross import check_target

        check_target(target, getattr(args, "precision", "double"))
    conf = resolve(args.config)
    controller = conf.build()
    data = None if log is None else _read_replay_log(log, float(controller.Ts))
    exp = codegen.export(controller, args.out, args.prefix)
    print(f"{conf.name} ({conf.label}) -> {exp.summary()}")
    print(f"memory: constant tables {exp.table_bytes} bytes")
    if args.compile:
        compiled = exp.compile()
        print(f"compiled: state {compiled.state_bytes} bytes (sizeof {exp.name}_state); "
              f"tables + state {exp.table_bytes + compiled.state_bytes} bytes")
    if target is not None:
        t = exp.cross_compile(target, getattr(args, "precision", "double"))
        if data is not None:
            _replay(t, conf.build(), data, str(log))
        print(f"target: {t.summary()}")
    return 0


def _read_replay_log(log: Any, Ts: float) -> Any:
    """Read and check ``--run-qemu``'s log before anything is written.

    A refused log leaves no files: its columns, and a sample period equal to the controller's
    ``Ts`` [s] (a log without a time column or ``# Ts`` header is taken at ``Ts``, said so).
    """
    from ..ident.logs import read_table

    table = read_table(log)
    timed = "t" in table.resolve(None) or table.Ts is not None
    data = table.to_log(None, None if timed else Ts)
    if not timed:
        print(f"--run-qemu {log}: no time column (t [s]) and no '# Ts = ...' header: its "
              f"samples are taken at the controller's period, {Ts:g} s")
    if "reference" not in data.channels or "displacement" not in data.channels:
        raise ValueError(f"--run-qemu {log}: the log needs the columns l [mm] (measured) and "
                         f"r [mm] (reference); it has {', '.join(data.channels) or 'none'}")
    if abs(data.Ts - Ts) > 1e-6 * Ts:
        raise ValueError(f"--run-qemu {log}: the log's sample period is {data.Ts:g} s, the "
                         f"controller's Ts {Ts:g} s: a replay at another period is not the "
                         f"loop the log recorded (export a controller with Ts {data.Ts:g} s, "
                         f"or record the log at {Ts:g} s)")
    return data


def _replay(t: Any, controller: Any, data: Any, log: str) -> None:
    """Run the log's measurements and references on ``t`` and in Python; print the figures."""
    import numpy as np

    from ..valve_mode import ValveMode

    y = np.asarray(data.channels["displacement"], dtype=float)
    ref = np.asarray(data.channels["reference"], dtype=float)
    H = int(t.export.preview)
    ext = np.concatenate([ref, np.full(H + 1, ref[-1])])
    rs = np.array([ext[k + 1: k + 1 + H] for k in range(y.size)])
    res = t.run_qemu(y, rs)
    py = [controller.step(float(y[k]), rs[k]) for k in range(y.size)]
    n = y.size
    if t.export.output == "mode":
        want = [u.value for u in py]
        got = [c.value if isinstance(c, ValveMode) else c for c in res.commands]
        diff = sum(a != b for a, b in zip(got, want, strict=True))
        eq = f"modes differing from the Python controller: {diff} of {n}"
    else:
        err = float(np.max(np.abs(res.values - np.array(py, dtype=float))))
        eq = f"max |C - Python| = {err:.3g} V over {n} steps"
    ins = res.instructions
    core = t.core
    shares = ", ".join(f"{1e3 * T:g} ms {100 * res.cycles_fraction(T, core.clock_hz):.3g} %"
                       for T in PERIODS)
    print(f"qemu {core.machine} ({t.target}, {t.precision}): {n} steps of {log}; {eq}")
    print(f"instructions per step: mean {np.nanmean(ins):.0f}, max {np.nanmax(ins):.0f} "
          f"(QEMU counts instructions; cycles are an estimate); largest step's share of a "
          f"period on a {core.part}: {shares}")
    print(f"stack high-water mark {res.stack_bytes} bytes")
