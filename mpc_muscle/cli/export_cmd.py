"""Verb ``export``: a configuration's controller as C99 (:func:`mpc_muscle.codegen.export`)."""

from __future__ import annotations

import argparse

__all__ = ["cmd_export"]


def cmd_export(args: argparse.Namespace) -> int:
    """Export configuration ``args.config`` to ``args.out``; print files and memory footprint.

    A controller that cannot be exported, a bad ``--name`` or no C compiler is a ValueError
    (exit 2); a compilation that fails is a :class:`~mpc_muscle.exceptions.SolverError`
    (exit 1).
    """
    from .. import codegen
    from ..configs import resolve

    conf = resolve(args.config)
    controller = conf.build()
    exp = codegen.export(controller, args.out, args.prefix)
    print(f"{conf.name} ({conf.label}) -> {exp.summary()}")
    print(f"memory: constant tables {exp.table_bytes} bytes")
    if args.compile:
        compiled = exp.compile()
        print(f"compiled: state {compiled.state_bytes} bytes (sizeof {exp.name}_state); "
              f"tables + state {exp.table_bytes + compiled.state_bytes} bytes")
    return 0
