"""The ``mpc-muscle`` argument parser: verbs, options, value checks (bad values exit 2)."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from typing import Any, NoReturn, TypeVar

from ..report_figures import ERROR_SCALES
from . import commands, export_cmd, runs, thesis_cmd

__all__ = ["EPILOG", "CliParser", "build_parser", "controller_name", "file_stem"]

#: the exit status, in every ``--help``
EPILOG = """\
exit status:
  0  success
  1  a run or a configuration failed: a solver error, a sweep configuration that failed,
     a calibration that did not converge, a C compilation that failed
  2  a usage error: an unknown verb or option, a bad value, an unreadable or unusable file,
     a controller that cannot be exported, no C compiler
progress bars go to stderr, only when it is a terminal (--quiet or --no-progress: none)."""


class CliParser(argparse.ArgumentParser):
    """``ArgumentParser`` whose usage errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:  # one line, exit 2
        """Print ``mpc-muscle: error: message`` and exit with status 2."""
        sys.stderr.write(f"mpc-muscle: error: {message}\n")
        raise SystemExit(2)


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
    return _checked_arg(text, float, "a number", lambda v: math.isfinite(v) and v > 0,
                        "must be a positive number of seconds")


def _positive_value(text: str) -> float:
    return _checked_arg(text, float, "a number", lambda v: math.isfinite(v) and v > 0,
                        "must be a positive number")


def _load(text: str) -> float:
    return _checked_arg(text, float, "a load in kg", lambda v: math.isfinite(v) and v >= 0,
                        "load must be >= 0 kg")


def _count(text: str) -> int:
    return _checked_arg(text, int, "an integer", lambda v: v >= 0, "must be >= 0")


def _positive_int(text: str) -> int:
    return _checked_arg(text, int, "an integer", lambda v: v >= 1, "must be >= 1")


def file_stem(text: str) -> str:
    """Return ``text`` if it is a safe name for the files a verb writes (``--name``).

    :func:`mpc_muscle._validate.file_name`, the one rule of every verb that writes files
    named after the user; ``ArgumentTypeError`` (exit 2) naming the rule otherwise.
    """
    from .._validate import file_name

    try:
        return file_name(text, "--name")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--name ")) from None


def controller_name(text: str) -> str:
    """Return the configuration name ``text`` means: a THESIS name in any case, or a kind.

    The one naming of ``compare``, ``simulate``, ``export`` (and ``sweep --grid
    controller=``): :func:`mpc_muscle.configs.resolve`. ``ArgumentTypeError`` ("invalid
    choice") listing the names otherwise.
    """
    from ..configs import KINDS, THESIS, resolve
    from ..configs import suggestions as controller_suggestions

    try:
        return resolve(text).name
    except ValueError:
        near = controller_suggestions(text)
        hint = f"did you mean {' or '.join(near[:2])}? " if near else ""
        raise argparse.ArgumentTypeError(
            f"invalid choice: {text!r}; {hint}(choose from {', '.join(THESIS)}, any case, or a "
            f"kind: {', '.join(KINDS)})") from None


def _names_help() -> str:
    from ..configs import KINDS, THESIS

    return f"{', '.join(THESIS)} (any case) or a kind ({', '.join(KINDS)})"


def _add_quiet(p: argparse.ArgumentParser) -> None:
    p.add_argument("-q", "--quiet", "--no-progress", dest="no_progress", action="store_true",
                   help="no progress bar (there is none either when stderr is not a terminal)")


def _sub(sub: Any, name: str, text: str) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        name, help=text, description=text, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    return p


def _add_models_identify(sub: Any) -> None:
    m = _sub(sub, "models", "list the model catalogue with poles, stability, DC gain")
    m.add_argument("--json", action="store_true", help="print as JSON")
    m.set_defaults(func=commands.cmd_models)
    i = _sub(sub, "identify", "fit an ARX model to a rig log: CSV with units in the header "
             "(e.g. 't [s],u [V],l [mm]' or 't [ms];u [V];l [mm]'), a saved run's CSV, or a "
             "MAT file")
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
    i.add_argument("--name", type=file_stem, default="identified",
                   help="model name, also the stem of the TOML and PNG in --out: ASCII letters, "
                   "digits, _ - . (default 'identified')")
    i.add_argument("--load-kg", type=_load, metavar="KG", help="load [kg] the log was taken "
                   "under, written into the model TOML (default: the log's own, from its "
                   "'# load_kg = ...' header or its run JSON; else 0 with a warning)")
    i.add_argument("--out", default=".", help="output folder for the TOML and PNG")
    _add_quiet(i)
    i.set_defaults(func=commands.cmd_identify)


def _add_record_rerun(sub: Any) -> None:
    r = _sub(sub, "record", "apply a PRBS (or a step) open loop to the virtual rig and write "
             "the log, CSV with a '# load_kg = ...' header + JSON, for identify / calibrate")
    kind = r.add_mutually_exclusive_group(required=True)
    kind.add_argument("--prbs", action="store_true", help="a PRBS between --levels")
    kind.add_argument("--step", type=float, metavar="V", help="a step to V [V] at 1 s")
    r.add_argument("--levels", type=float, nargs=2, default=(-10.0, 10.0), metavar=("LOW",
                   "HIGH"), help="PRBS levels [V] (default -10 10)")
    r.add_argument("--bit-time", type=_positive, default=1.0,
                   help="PRBS bit length [s] (default 1)")
    r.add_argument("--duration", type=_positive, default=60.0, help="length [s] (default 60)")
    r.add_argument("--Ts", type=_positive, default=0.1, help="sample period [s] (default 0.1)")
    r.add_argument("--load-kg", type=_load, default=0.0, help="load [kg] (default 0)")
    r.add_argument("--valves", choices=("proportional", "onoff"), default="proportional",
                   help="valves (default proportional)")
    r.add_argument("--supply-pressure", type=_positive_value, default=0.27,
                   help="supply pressure [MPa] (default 0.27)")
    r.add_argument("--rig", help="rig parameters TOML (default: the shipped virtual-rig.toml)")
    r.add_argument("--seed", type=int, default=None,
                   help="PRBS and sensor noise seed (default: derived from the other settings, "
                        "so logs of other loads or inputs never share their noise, and the same "
                        "settings give the same log)")
    r.add_argument("--out", required=True, metavar="DIR", help="output folder")
    r.add_argument("--name", type=file_stem, default="record",
                   help="file stem of the log in --out (default 'record')")
    r.set_defaults(func=commands.cmd_record)
    rr = _sub(sub, "rerun", "reproduce a saved run (RUN.json of compare / simulate / record) "
              "from its record and check it is bit-identical")
    rr.add_argument("run", metavar="RUN.json", help="the run's JSON (or its CSV or stem)")
    rr.add_argument("--out", metavar="DIR", help="also write the reproduced run here")
    rr.set_defaults(func=commands.cmd_rerun)


def _add_compare(sub: Any) -> None:
    c = _sub(sub, "compare", "thesis controllers on the virtual rig, no load and 3.5 kg: table "
             "like Tables 5.2 + 5.4, figures and CSV (the default job)")
    c.add_argument("--duration", type=_positive, default=30.0,
                   help="length of each run [s] (default 30)")
    c.add_argument("--out", default="out/compare",
                   help="output folder (default out/compare)")
    c.add_argument("--json", action="store_true",
                   help="print only the metrics as one JSON object: controller -> load [kg] "
                   "-> metric; it changes only what is printed: the files are still written "
                   "to --out (--no-output writes none)")
    c.add_argument("--loads", type=_load, nargs="+", default=[0.0, 3.5], metavar="KG",
                   help="loads [kg] (default 0 3.5)")
    c.add_argument("--controllers", nargs="+", type=controller_name, metavar="NAME",
                   help=f"configurations to run (default all but MRAC): {_names_help()}")
    c.add_argument("--seed", type=int, default=1, help="rig noise seed (default 1)")
    c.add_argument("--no-figures", action="store_true", help="skip the PNG/PDF figures")
    c.add_argument("--no-output", action="store_true", help="write no files")
    c.add_argument("--error-scale", choices=ERROR_SCALES, default="load",
                   help="report.html's error panels: 'load' one scale per load (default: equal "
                   "heights, equal errors), 'all' one scale for every load, 'panel' each its own")
    _add_quiet(c)
    c.set_defaults(func=runs.cmd_compare)


def _add_simulate(sub: Any) -> None:
    s = _sub(sub, "simulate", "run one controller configuration on the virtual rig (flags or a "
             "TOML file); warns on a reference the rig cannot reach or above the Nyquist "
             "frequency")
    s.add_argument("--config", metavar="FILE", help="TOML file with keys "
                   + ", ".join(runs.SIM_KEYS) + " (optionally under [simulate]); flags override it")
    s.add_argument("--controller", type=controller_name, metavar="NAME",
                   help=f"configuration (default PI): {_names_help()}")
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
    s.add_argument("--name", type=file_stem, help="file stem of the run in --out (ASCII "
                   "letters, digits, _ - .)")
    s.add_argument("--json", action="store_true", help="print the metrics as JSON")
    s.set_defaults(func=runs.cmd_simulate)


def _add_study_and_campaign(sub: Any) -> None:
    st = _sub(sub, "study", "run a study script of studies/ (see --list)")
    st.add_argument("name", nargs="?", help="study name, e.g. table_5_2_pi_vs_mpc")
    st.add_argument("--duration", type=_positive, help="duration [s] (study default if omitted)")
    st.add_argument("--out", help="output folder (default out/NAME)")
    st.add_argument("--list", action="store_true",
                    help="list the studies, one line each (its docstring's first line)")
    _add_quiet(st)
    st.set_defaults(func=commands.cmd_study)
    ca = _sub(sub, "campaign", "fault-injection campaign on the virtual rig with every "
              "controller; prints the safety and deadline figures")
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
    _add_quiet(ca)
    ca.set_defaults(func=commands.cmd_campaign)


def _add_calibrate(sub: Any) -> None:
    c = _sub(sub, "calibrate", "fit the virtual rig's physical parameters to rig logs (run "
             "CSV, plain CSV, MAT) by simulation error; writes virtual-rig.toml")
    c.add_argument("logs", nargs="+", metavar="LOG[:KG]", help="log files, each starting at "
                   "rest; LOG:3.5 gives that log's load [kg] (else its recorded one, else "
                   "--load-kg)")
    c.add_argument("--out", required=True, help="output folder: virtual-rig.toml, "
                   "calibration.json, calibration.png")
    c.add_argument("--parameters", help="comma-separated RigParameters fields (default: "
                   "orifice areas, dead band, rubber stiffness, friction, compliance)")
    c.add_argument("--load-kg", type=_load, default=0.0,
                   help="load [kg] of logs that do not record it (default 0)")
    c.add_argument("--valves", choices=("proportional", "onoff"), default="proportional",
                   help="valves of logs that do not record them (default proportional)")
    c.add_argument("--supply-pressure", type=_positive_value, default=0.27,
                   help="supply pressure [MPa] of logs that do not record it (default 0.27)")
    c.add_argument("--rig", help="prior rig TOML (default: the shipped virtual-rig.toml)")
    c.add_argument("--max-nfev", type=_count, help="most residual evaluations per fit")
    c.add_argument("--max-rel-se", type=_positive_value, default=0.1, help="relative standard "
                   "error above which a parameter is reported not identifiable (default 0.1)")
    _add_quiet(c)
    c.set_defaults(func=commands.cmd_calibrate)


def _add_export_and_sweep(sub: Any) -> None:
    e = _sub(sub, "export", "write a configuration's controller as self-contained C99 (header, "
             "source, timing harness) and print its memory footprint")
    e.add_argument("config", type=controller_name, metavar="NAME",
                   help=f"configuration as in compare: {_names_help()}")
    e.add_argument("--out", required=True, metavar="DIR", help="output folder")
    e.add_argument("--name", dest="prefix", metavar="PREFIX", type=file_stem,
                   help="C prefix of every symbol and stem of the files (a C identifier; "
                   "default: the class name in lower case)")
    e.add_argument("--compile", action="store_true", help="compile it with the system C "
                   "compiler ($CC, cc, gcc, clang) and report the state size too")
    e.set_defaults(func=export_cmd.cmd_export)
    from .. import sweep

    sw = _sub(sub, "sweep", "run a grid of configurations in parallel (local processes or a "
              "Dask cluster); one tidy CSV")
    sweep.add_arguments(sw)
    sw.add_argument("-q", "--quiet", dest="no_progress", action="store_true",
                    help="no progress bar (same as --no-progress)")
    sw.set_defaults(func=runs.cmd_sweep)


def build_parser() -> argparse.ArgumentParser:
    """Build the ``mpc-muscle`` argument parser with its verbs.

    Verbs: ``models``, ``identify``, ``record``, ``rerun``, ``compare``, ``simulate``,
    ``study``, ``campaign``, ``calibrate``, ``export``, ``sweep`` and ``thesis``; each sets
    ``func``, the ``cmd_*`` function that runs it. Usage errors print one line on stderr and
    exit with status 2.
    """
    from .. import __version__

    p = CliParser(prog="mpc-muscle", description="Model, identify and control tap-water "
                  "driven McKibben muscles (see README).", epilog=EPILOG,
                  formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"mpc-muscle {__version__}")
    p.add_argument("-q", "--quiet", "--no-progress", dest="global_quiet", action="store_true",
                   help="no progress bars")
    sub = p.add_subparsers(dest="command", parser_class=CliParser)
    _add_models_identify(sub)
    _add_record_rerun(sub)
    _add_compare(sub)
    _add_simulate(sub)
    _add_study_and_campaign(sub)
    _add_calibrate(sub)
    _add_export_and_sweep(sub)
    thesis_cmd.add_thesis(sub, _sub)
    return p
