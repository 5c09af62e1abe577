"""The ``mpc-muscle`` command line.

Errors are printed as one line on stderr with exit code 2 (bad usage or bad input).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn, TypeVar

import numpy as np

from . import catalog, sweep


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
            f"{'poles':<28} {'stable':<6} {'DC gain':>9}  {'y_op':>6}  {'BW class':<8}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['name']:<20} {r['source'][:38]:<38} {r['Ts']:>6g}  {r['io']:<22} "
              f"{_fmt_poles(r['poles']):<28} {('yes' if r['stable'] else 'NO'):<6} "
              f"{r['dc_gain']:>9.4g}  {r['y_op']:>6g}  {r['hysteresis']:<8}")
    return 0


def cmd_identify(args: argparse.Namespace) -> int:
    """Fit an ARX model to a rig log; print it with a fit table; write TOML + comparison PNG."""
    from pathlib import Path

    from .exceptions import IdentificationError
    from .ident import compare, fit_arx, load_csv, predict
    from .ident.export import write_model_toml
    from .plotting import plot_compare

    data = load_csv(args.file, input=args.input, output=args.output, time=args.time,
                    Ts=args.Ts)
    try:
        fit = fit_arx(data.u, data.y, args.na, args.nb, args.nk, data.Ts,
                      remove_mean=args.remove_mean, input_unit=data.input_unit or "V",
                      output_unit=data.output_unit or "mm", name=args.name)
    except IdentificationError as exc:  # e.g. too short for the orders: name the log
        raise IdentificationError(f"log {data.source!r} ({data.input_name} -> "
                                  f"{data.output_name}): {exc}") from None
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


_T = TypeVar("_T", int, float)


def _checked_arg(text: str, convert: Callable[[str], _T], what: str, ok: Callable[[_T], bool],
                 must: str) -> _T:
    """``convert(text)``; ``ArgumentTypeError`` unless it converts (``not what``) and is ``ok``."""
    try:
        v = convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not {what}: {text!r}") from None
    if not ok(v):
        raise argparse.ArgumentTypeError(f"{must}, got {text!r}")
    return v


def _positive(text: str) -> float:
    return _checked_arg(text, float, "a number", lambda v: bool(np.isfinite(v)) and v > 0,
                        "must be a positive number of seconds")


def _load(text: str) -> float:
    return _checked_arg(text, float, "a load in kg", lambda v: bool(np.isfinite(v)) and v >= 0,
                        "load must be >= 0 kg")


def cmd_compare(args: argparse.Namespace) -> int:
    """Thesis controllers on the virtual rig, no load and 3.5 kg (Tables 5.2 + 5.4)."""
    from .experiments import compare

    res = compare(args.duration, None if args.no_output else args.out, loads=args.loads,
                  controllers=args.controllers, seed=args.seed,
                  figures=not args.no_figures)
    if args.json:
        print(json.dumps(res.to_dict(), indent=1))
        return 0
    print(f"thesis sine 0.2 Hz, 25 mm (offset 95 mm, 75 mm under load), {args.duration:g} s "
          f"per run, metrics from t = {min(5.0, args.duration / 2):g} s")
    print(res.table())
    if not args.no_output:
        print(f"wrote {len(res.files)} files to {args.out} (compare.csv, compare.json, runs/, "
              f"figures) in {res.wall_time:.1f} s")
    return 0


_SIM_KEYS = {"controller": str, "load": float, "duration": float, "reference": str,
             "offset": float, "amplitude": float, "frequency": float, "seed": int,
             "skip": float, "out": str, "name": str}


def _read_sim_toml(path: str) -> dict[str, object]:
    """Return the ``simulate`` options of TOML file ``path``, each converted to its type.

    The keys may sit under ``[simulate]``; an unknown key, a value of the wrong type or a file
    that is not TOML is a ``ValueError`` naming the file (units as for the flags: [kg], [s],
    [mm], [Hz]).
    """
    try:
        import tomllib  # type: ignore[import-not-found]
    except ModuleNotFoundError:  # pragma: no cover - Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    data = data.get("simulate", data)
    opts: dict[str, object] = {}
    for k, v in data.items():
        if k not in _SIM_KEYS:
            raise ValueError(f"{path}: unknown key {k!r}; allowed: "
                             f"{', '.join(_SIM_KEYS)}")
        try:
            opts[k] = _SIM_KEYS[k](v)
        except (TypeError, ValueError):
            raise ValueError(f"{path}: {k} = {v!r} is not a "
                             f"{_SIM_KEYS[k].__name__}") from None
    return opts


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run one configuration from flags or a TOML file (flags given explicitly win)."""
    from pathlib import Path

    from .experiments import configuration, file_key, run_configuration
    from .plotting import plot_tracking
    from .references import THESIS_AMPLITUDE, THESIS_FREQUENCY, shaped_reference, thesis_offset

    opts: dict[str, object] = _read_sim_toml(args.config) if args.config else {}
    for k in _SIM_KEYS:
        v = getattr(args, k, None)
        if v is not None:
            opts[k] = v
    c = configuration(str(opts.get("controller", "PI")))
    load = float(opts.get("load", 0.0))  # type: ignore[arg-type]
    if load < 0:
        raise ValueError(f"load must be >= 0 kg, got {load}")
    duration = float(opts.get("duration", 30.0))  # type: ignore[arg-type]
    off = float(opts.get("offset", thesis_offset(load)))  # type: ignore[arg-type]
    amp = float(opts.get("amplitude", THESIS_AMPLITUDE))  # type: ignore[arg-type]
    freq = float(opts.get("frequency", THESIS_FREQUENCY))  # type: ignore[arg-type]
    kind = str(opts.get("reference", "sine"))
    ref = shaped_reference(kind, off, amp, freq)
    seed = int(opts.get("seed", 1))  # type: ignore[call-overload]
    run = run_configuration(c, load, duration, reference=ref, seed=seed)
    skip = float(opts.get("skip", min(5.0, duration / 2)))  # type: ignore[arg-type]
    m = run.metrics(skip=skip)
    out = opts.get("out")
    files: list[Path] = []
    if out:
        stem = Path(str(out)) / str(opts.get("name", f"{c.name}_load{file_key(load)}"))
        files.extend(run.save(stem))
        files.extend(plot_tracking({c.name: run}, stem, title=f"{c.label}, load {load:g} kg"))
    if args.json:
        print(json.dumps({k: m[k] for k in m}, indent=1))
        return 0
    print(f"{c.label}; load {load:g} kg; reference {kind} offset {off:g} mm, amplitude {amp:g} "
          f"mm, {freq:g} Hz; {duration:g} s, metrics from t = {skip:g} s")
    for k, v in m.items():
        print(f"  {k:<18} {v:.6g}")
    if files:
        print("wrote " + ", ".join(str(f) for f in files))
    return 0


def _studies_dir() -> Path:
    from pathlib import Path

    here = Path(__file__).resolve().parent
    # the wheel ships them as mpc_muscle/studies; a source tree has them beside the package
    for cand in (Path.cwd() / "studies", here / "studies", here.parent / "studies"):
        if cand.is_dir():
            return cand
    raise ValueError("no studies/ folder found (run from the mpc_muscle source tree)")


def study_names() -> list[str]:
    """Names of the scripts in ``studies/`` (each has ``main(duration=, out=)``)."""
    return sorted(p.stem for p in _studies_dir().glob("*.py") if not p.name.startswith("_"))


def cmd_study(args: argparse.Namespace) -> int:
    """Run ``studies/NAME.py``'s ``main(duration=, out=)``; ``--list``: name and description.

    A study's description is the first line of its module docstring, read with ``ast``
    (the script is not imported, so listing costs no imports).
    """
    import ast
    import importlib.util

    names = study_names()
    if args.list or not args.name:
        width = max((len(n) for n in names), default=0)
        for n in names:
            try:
                doc = ast.get_docstring(ast.parse(
                    (_studies_dir() / f"{n}.py").read_text(encoding="utf-8"))) or ""
            except (SyntaxError, UnicodeDecodeError) as exc:
                doc = f"(docstring unreadable: {type(exc).__name__})"
            print(f"{n:<{width}}  {doc.strip().splitlines()[0] if doc.strip() else ''}")
        return 0
    if args.name not in names:
        raise ValueError(f"unknown study {args.name!r}; choose from {', '.join(names)}")
    path = _studies_dir() / f"{args.name}.py"
    spec = importlib.util.spec_from_file_location(f"mpc_muscle_study_{args.name}", path)
    if spec is None or spec.loader is None:
        raise ValueError(f"study {args.name!r}: {path} cannot be loaded as a module")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    kw: dict[str, object] = {"out": args.out or f"out/{args.name}"}
    if args.duration is not None:
        kw["duration"] = args.duration
    mod.main(**kw)
    return 0


def _count(text: str) -> int:
    return _checked_arg(text, int, "an integer", lambda v: v >= 0, "must be >= 0")


def _positive_int(text: str) -> int:
    return _checked_arg(text, int, "an integer", lambda v: v >= 1, "must be >= 1")


def cmd_campaign(args: argparse.Namespace) -> int:
    """Fault-injection campaign on the virtual rig with every controller (SPEC section 10)."""
    from .campaign import format_figures, run_campaign

    if args.steps < 100:
        raise ValueError(f"steps must be >= 100 (periods per scenario), got {args.steps}")
    res = run_campaign(args.steps, rls_steps=args.rls_steps, wall_steps=args.wall_steps,
                       seed=args.seed, progress=True, jobs=args.jobs)
    fig = res.figures()
    if args.json:
        print(json.dumps(fig, indent=1))
    else:
        print(format_figures(fig))
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Fit the virtual rig's parameters to logs; write the rig TOML, JSON and a figure.

    Returns 1 when the fit did not converge within ``--max-nfev``.
    """
    from ._io import atomic_write_text
    from .plotting import plot_calibration
    from .rig import RigParameters, VirtualRig, calibrate

    names = [s.strip() for s in args.parameters.split(",") if s.strip()] if args.parameters \
        else None
    prior = RigParameters.load(args.rig) if args.rig else None
    rig = VirtualRig(load_kg=args.load_kg, valves=args.valves,
                     supply_pressure=args.supply_pressure, params=prior)
    cal = calibrate(args.logs, names, rig, max_nfev=args.max_nfev, max_rel_se=args.max_rel_se)
    out = Path(args.out)
    files = [cal.save(out / "virtual-rig.toml"),
             atomic_write_text(out / "calibration.json", json.dumps(cal.to_dict(), indent=1)),
             plot_calibration(cal, out / "calibration.png", title="rig calibration")]
    print(cal.summary())
    print("wrote " + ", ".join(str(f) for f in files))
    return 0 if cal.converged else 1


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        sys.stderr.write(f"mpc-muscle: error: {message}\n")
        raise SystemExit(2)


def _add_models(sub: Any) -> None:
    m = sub.add_parser("models", help="list the model catalogue with poles, stability, DC gain")
    m.add_argument("--json", action="store_true", help="print as JSON")
    m.set_defaults(func=cmd_models)


def _add_identify(sub: Any) -> None:
    i = sub.add_parser("identify", help="fit an ARX model to a rig log: CSV with units in the "
                       "header (e.g. 't [s],u [V],l [mm]' or 't [ms];u [V];l [mm]'), a saved "
                       "run's CSV, or a MAT file")
    i.add_argument("file", help="CSV or MAT file")
    i.add_argument("--na", type=int, default=2, help="number of AR coefficients (default 2)")
    i.add_argument("--nb", type=int, default=1, help="number of input coefficients (default 1)")
    i.add_argument("--nk", type=int, default=1, help="input delay [samples] (default 1)")
    i.add_argument("--input", help="input column name (default: u, voltage, command, p, "
                   "pressure)")
    i.add_argument("--output", help="output column name (default: l, y, displacement, "
                   "measured)")
    i.add_argument("--time", help="time column name (default: t, time)")
    i.add_argument("--Ts", type=float, help="sampling period [s] if there is no time column")
    i.add_argument("--k", type=int, default=5, help="k of the k-step fit (default 5)")
    i.add_argument("--remove-mean", action="store_true", help="remove the data means")
    i.add_argument("--name", default="identified", help="model name (default 'identified')")
    i.add_argument("--out", default=".", help="output folder for the TOML and PNG")
    i.set_defaults(func=cmd_identify)


def _add_compare(sub: Any, names: list[str]) -> None:
    c = sub.add_parser("compare", help="thesis controllers on the virtual rig, no load and "
                       "3.5 kg: table like Tables 5.2 + 5.4, figures and CSV (the default job)")
    c.add_argument("--duration", type=_positive, default=30.0,
                   help="length of each run [s] (default 30)")
    c.add_argument("--out", default="out/compare",
                   help="output folder (default out/compare)")
    c.add_argument("--json", action="store_true",
                   help="print only the metrics as one JSON object: controller -> load [kg] "
                   "-> metric")
    c.add_argument("--loads", type=_load, nargs="+", default=[0.0, 3.5], metavar="KG",
                   help="loads [kg] (default 0 3.5)")
    c.add_argument("--controllers", nargs="+", choices=names, metavar="NAME",
                   help=f"configurations to run (default all but MRAC): {', '.join(names)}")
    c.add_argument("--seed", type=int, default=1, help="rig noise seed (default 1)")
    c.add_argument("--no-figures", action="store_true", help="skip the PNG/PDF figures")
    c.add_argument("--no-output", action="store_true", help="write no files")
    c.set_defaults(func=cmd_compare)


def _add_simulate(sub: Any, names: list[str]) -> None:
    s = sub.add_parser("simulate", help="run one controller configuration on the virtual rig "
                       "(flags or a TOML file)")
    s.add_argument("--config", help="TOML file with keys " + ", ".join(_SIM_KEYS)
                   + " (optionally under [simulate]); flags override it")
    s.add_argument("--controller", choices=names, help="configuration (default PI)")
    s.add_argument("--load", type=_load, help="load [kg] (default 0)")
    s.add_argument("--duration", type=_positive, help="duration [s] (default 30)")
    s.add_argument("--reference", choices=("sine", "step", "rectangle", "constant"),
                   help="reference shape (default sine)")
    s.add_argument("--offset", type=float,
                   help="offset [mm] (default 95, 75 under load)")
    s.add_argument("--amplitude", type=float, help="amplitude [mm] (default 25)")
    s.add_argument("--frequency", type=float, help="frequency [Hz] (default 0.2)")
    s.add_argument("--seed", type=int, help="rig noise seed (default 1)")
    s.add_argument("--skip", type=float, help="start-up left out of the metrics [s]")
    s.add_argument("--out", help="write the run (CSV + JSON) and its figure here")
    s.add_argument("--name", help="file stem of the run")
    s.add_argument("--json", action="store_true", help="print the metrics as JSON")
    s.set_defaults(func=cmd_simulate)


def _add_study_and_campaign(sub: Any) -> None:
    st = sub.add_parser("study", help="run a study script of studies/ (see --list)")
    st.add_argument("name", nargs="?", help="study name, e.g. table_5_2_pi_vs_mpc")
    st.add_argument("--duration", type=_positive, help="duration [s] (study default if omitted)")
    st.add_argument("--out", help="output folder (default out/NAME)")
    st.add_argument("--list", action="store_true", help="list the studies")
    st.set_defaults(func=cmd_study)
    ca = sub.add_parser("campaign", help="fault-injection campaign on the virtual rig with "
                        "every controller; prints the safety and deadline figures")
    ca.add_argument("--steps", type=_count, default=45_000,
                    help="periods per simulated-time scenario (default 45000: with the RLS "
                    "and wall-clock parts more than 10^6 steps in all; >= 100)")
    ca.add_argument("--rls-steps", type=_count, default=100_000,
                    help="zero-excitation AMPC/RLS steps (default 100000; 0 skips)")
    ca.add_argument("--wall-steps", type=_count, default=1000,
                    help="wall-clock periods at Ts = 0.01 s (default 1000; 0 skips)")
    ca.add_argument("--seed", type=int, default=1, help="rig noise seed (default 1)")
    ca.add_argument("--jobs", type=_positive_int, default=None,
                    help="worker processes for the simulated-time scenarios (default: the "
                         "number of cores; 1 = in this process); the figures do not depend on it")
    ca.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    ca.set_defaults(func=cmd_campaign)


def _add_calibrate(sub: Any) -> None:
    c = sub.add_parser("calibrate", help="fit the virtual rig's physical parameters to rig logs "
                       "(run CSV, plain CSV, MAT) by simulation error; writes virtual-rig.toml")
    c.add_argument("logs", nargs="+", metavar="LOG", help="log files, each starting at rest")
    c.add_argument("--out", required=True, help="output folder: virtual-rig.toml, "
                   "calibration.json, calibration.png")
    c.add_argument("--parameters", help="comma-separated RigParameters fields (default: "
                   "orifice areas, dead band, rubber stiffness, friction, compliance)")
    c.add_argument("--load-kg", type=_load, default=0.0,
                   help="load [kg] of logs that do not record it (default 0)")
    c.add_argument("--valves", choices=("proportional", "onoff"), default="proportional",
                   help="valves of logs that do not record them (default proportional)")
    c.add_argument("--supply-pressure", type=_positive, default=0.27,
                   help="supply pressure [MPa] of logs that do not record it (default 0.27)")
    c.add_argument("--rig", help="prior rig TOML (default: the shipped virtual-rig.toml)")
    c.add_argument("--max-nfev", type=_count, help="most residual evaluations per fit")
    c.add_argument("--max-rel-se", type=_positive, default=0.1, help="relative standard "
                   "error above which a parameter is reported not identifiable (default 0.1)")
    c.set_defaults(func=cmd_calibrate)


def build_parser() -> argparse.ArgumentParser:
    """Build the ``mpc-muscle`` argument parser with its verbs.

    Verbs: ``models``, ``identify``, ``compare``, ``simulate``, ``study``, ``campaign``,
    ``calibrate`` and ``sweep``; each sets ``func``, the ``cmd_*`` function that runs it. Usage
    errors print one line on stderr and exit with code 2.
    """
    from .configs import THESIS

    p = _Parser(prog="mpc-muscle", description="Model, identify and control tap-water driven "
                "McKibben muscles (see README).")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    names = list(THESIS)          # one naming for compare, simulate, sweep (and export)
    _add_models(sub)
    _add_identify(sub)
    _add_compare(sub, names)
    _add_simulate(sub, names)
    _add_study_and_campaign(sub)
    _add_calibrate(sub)
    sw = sub.add_parser("sweep", help="run a grid of configurations in parallel (local "
                        "processes or a Dask cluster); one tidy CSV")
    sweep.add_arguments(sw)
    sw.set_defaults(func=sweep.run_from_args)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line on ``argv`` (default ``sys.argv[1:]``); return the exit code.

    0 on success, the verb's own code otherwise (e.g. 1 for a sweep with failed
    configurations), 2 for no verb (the help is printed) or a ``ValueError`` / ``OSError``
    (printed as one line on stderr).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except BrokenPipeError:  # e.g. `mpc-muscle models | head`: the reader left; no error line
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # as the Python docs advise (SIGPIPE note)
        return 1
    except (ValueError, OSError) as exc:
        sys.stderr.write(f"mpc-muscle: error: {exc}\n")
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
