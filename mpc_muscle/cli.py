"""The ``mpc-muscle`` command line.

Errors are printed as one line on stderr with exit code 2 (bad usage or bad input).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

from . import catalog


def _fmt_poles(p: np.ndarray) -> str:
    parts = []
    for z in p:
        if abs(z.imag) < 1e-12:
            parts.append(f"{z.real:.4f}")
        else:
            if z.imag > 0:
                parts.append(f"{z.real:.4f}+/-{z.imag:.4f}j")
    return ", ".join(parts)


def cmd_models(args: argparse.Namespace) -> int:
    """Print the catalogue: name, source, Ts, input -> output, poles, stable, DC gain."""
    rows = catalog.summary_rows()
    if args.json:
        out = [{**r, "poles": [[float(z.real), float(z.imag)] for z in r["poles"]]}
               for r in rows]
        print(json.dumps(out, indent=1))
        return 0
    head = (f"{'name':<20} {'source':<38} {'Ts [s]':>6}  {'input -> output':<22} "
            f"{'poles':<28} {'stable':<6} {'DC gain':>9}  {'BW class':<8}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['name']:<20} {r['source'][:38]:<38} {r['Ts']:>6g}  {r['io']:<22} "
              f"{_fmt_poles(r['poles']):<28} {('yes' if r['stable'] else 'NO'):<6} "
              f"{r['dc_gain']:>9.4g}  {r['hysteresis']:<8}")
    return 0


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        sys.stderr.write(f"mpc-muscle: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="mpc-muscle", description="Model, identify and control tap-water driven "
                "McKibben muscles (see README).")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    m = sub.add_parser("models", help="list the model catalogue with poles, stability, DC gain")
    m.add_argument("--json", action="store_true", help="print as JSON")
    m.set_defaults(func=cmd_models)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except (ValueError, OSError) as exc:
        sys.stderr.write(f"mpc-muscle: error: {exc}\n")
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
