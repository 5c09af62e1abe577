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


def cmd_identify(args: argparse.Namespace) -> int:
    """Fit an ARX model to a rig log; print it with a fit table; write TOML + comparison PNG."""
    from pathlib import Path

    from .ident import compare, fit_arx, load_csv, predict
    from .ident.export import write_model_toml
    from .plotting import plot_compare

    data = load_csv(args.file, input=args.input, output=args.output, Ts=args.Ts)
    fit = fit_arx(data.u, data.y, args.na, args.nb, args.nk, data.Ts,
                  remove_mean=args.remove_mean, input_unit=data.input_unit or "V",
                  output_unit=data.output_unit or "mm", name=args.name)
    m = fit.model
    print(f"ARX(na={m.na}, nb={m.nb}, nk={m.nk}), Ts = {m.Ts:g} s, {data.input_name} "
          f"[{m.input_unit}] -> {data.output_name} [{m.output_unit}], N = {data.y.size}")
    print("theta = [" + ", ".join(f"{v:.6g} +/- {s:.2g}" for v, s in
                                 zip(fit.theta, fit.std_errors)) + "]")
    print(f"G(z) num = {np.array2string(m.num, precision=5)}, "
          f"den = {np.array2string(m.den, precision=5)}")
    print(f"poles {_fmt_poles(m.poles)}; stable: {'yes' if m.is_stable else 'NO'}; "
          f"DC gain {m.dc_gain:.4g} {m.output_unit}/{m.input_unit}")
    horizons = [("one-step", 1), (f"{args.k}-step", args.k), ("free run", None)]
    print(f"{'prediction':<12} {'fit [%]':>8}")
    preds = {}
    for label, h in horizons:
        f_ = compare(m, data.u, data.y, h)
        print(f"{label:<12} {f_:>8.2f}")
        preds[f"{label}, fit {f_:.1f} %"] = predict(m, data.u, data.y, h)
    out = Path(args.out)
    toml = write_model_toml(out / f"{args.name}.toml", m, name=args.name,
                            source=f"identified from {Path(data.source).name}",
                            input_name=data.input_name, output_name=data.output_name,
                            notes=f"fit one-step {fit.fit_percent:.2f} %")
    t = data.t if data.t is not None else np.arange(data.y.size) * data.Ts
    png = plot_compare(t, data.y, preds, out / f"{args.name}-compare.png", u=data.u,
                       y_label=f"{data.output_name} [{m.output_unit}]",
                       u_label=f"{data.input_name} [{m.input_unit}]",
                       title=f"{args.name}: ARX({m.na},{m.nb},{m.nk})")
    print(f"wrote {toml} and {png}")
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
    i = sub.add_parser("identify", help="fit an ARX model to a CSV rig log (columns with "
                       "units, e.g. 't [s],u [V],l [mm]')")
    i.add_argument("file", help="CSV file")
    i.add_argument("--na", type=int, default=2, help="number of AR coefficients (default 2)")
    i.add_argument("--nb", type=int, default=1, help="number of input coefficients (default 1)")
    i.add_argument("--nk", type=int, default=1, help="input delay [samples] (default 1)")
    i.add_argument("--input", help="input column name (default: u, p, voltage, ...)")
    i.add_argument("--output", help="output column name (default: l, y, displacement)")
    i.add_argument("--Ts", type=float, help="sampling period [s] if there is no time column")
    i.add_argument("--k", type=int, default=5, help="k of the k-step fit (default 5)")
    i.add_argument("--remove-mean", action="store_true", help="remove the data means")
    i.add_argument("--name", default="identified", help="model name (default 'identified')")
    i.add_argument("--out", default=".", help="output folder for the TOML and PNG")
    i.set_defaults(func=cmd_identify)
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
