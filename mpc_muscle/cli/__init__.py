"""The ``mpc-muscle`` command line.

Exit status: 0 success; 1 a run or a configuration failed (a solver error or another failure
while running, a sweep configuration that failed, a calibration that did not converge, a C
compilation that failed); 2 a usage error (argparse errors, bad values, unreadable files: the
package's bad-input errors subclass ``ValueError``). Errors are one line on stderr, and so is
each distinct warning (``mpc-muscle: warning: Category: message``).

Modules: :mod:`~.args` (the parser, value checks), :mod:`~.commands` (``models``,
``identify``, ``study``, ``campaign``, ``calibrate``), :mod:`~.runs` (``compare``,
``simulate``, ``sweep``), :mod:`~.export_cmd` (``export``), :mod:`~.progress` (progress bars
on stderr). Heavy dependencies load inside the verbs, so ``--help`` stays fast.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from .args import EPILOG, build_parser

if TYPE_CHECKING:
    from .commands import study_names

__all__ = ["EPILOG", "build_parser", "main", "study_names"]


def __getattr__(name: str) -> Any:
    """``study_names`` from :mod:`~.commands`, imported on first use (``--help`` does not)."""
    if name == "study_names":
        from .commands import study_names

        return study_names
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _error(exc: BaseException, code: int) -> int:
    text = str(exc).strip() or type(exc).__name__
    first, _, rest = text.partition("\n")
    sys.stderr.write(f"mpc-muscle: error: {first}\n")
    if rest.strip():  # e.g. a compiler's output after the one line
        sys.stderr.write(rest.rstrip() + "\n")
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line on ``argv`` (default ``sys.argv[1:]``); return the exit status.

    0 on success; 1 when a run or a configuration failed (the verb's own 1, e.g. a sweep with
    failed configurations or a calibration that did not converge; a ``SolverError``,
    ``RuntimeError``, ``ArithmeticError`` or ``numpy.linalg.LinAlgError`` while running);
    2 for a usage error: no verb (the help is printed), argparse errors, a ``ValueError`` /
    ``OSError`` (bad input). Errors are printed as one line on stderr; 130 on Ctrl-C.
    Warnings are printed as they come, one line each (``mpc-muscle: warning: Category:
    message``, once per distinct message; :func:`~.runs.reported_warnings`).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    import numpy as np

    from ..exceptions import MpcMuscleError
    from .runs import reported_warnings

    try:
        with reported_warnings(every=False):  # one line each, no source line (every verb)
            return int(args.func(args))
    except BrokenPipeError:  # e.g. `mpc-muscle models | head`: the reader left; no error line
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # as the Python docs advise (SIGPIPE note)
        return 1
    except KeyboardInterrupt as exc:
        said = str(exc)   # e.g. a sweep: what was done and how to finish it
        sys.stderr.write(f"mpc-muscle: interrupted{': ' + said if said else ''}\n")
        return 130
    except np.linalg.LinAlgError as exc:  # a ValueError, but numerical: the run failed
        return _error(exc, 1)
    except (ValueError, OSError) as exc:
        return _error(exc, 2)
    except (MpcMuscleError, RuntimeError, ArithmeticError) as exc:
        return _error(exc, 1)
