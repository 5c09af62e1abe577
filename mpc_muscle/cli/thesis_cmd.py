"""Verb ``thesis``: the thesis scorecard on the virtual rig (SPEC section 13).

``mpc-muscle thesis [--quick] [--json] [--rows ID,ID] [--jobs N]`` prints one row per thesis
experiment (id, thesis, project, ratio, verdict), the counts and the wall time;
``--regenerate-models`` rewrites ``models/twin.toml``, ``--findings DIR`` the findings page.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

__all__ = ["add_thesis", "cmd_thesis"]


def _jobs(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return v


def add_thesis(sub: Any, make: Any) -> None:
    """Add the ``thesis`` verb to the subparsers ``sub`` (``make(sub, name, text)`` builds it)."""
    p = make(sub, "thesis", "the thesis scorecard: each numbered experiment of chapters 3-6 on "
             "the virtual rig with the thesis's protocol; thesis value, project value, ratio "
             "and verdict (reproduced, direction, not reproduced, conflicting)")
    p.add_argument("--quick", action="store_true",
                   help="the quick protocol (20 s runs, fewer cycles; the full one runs 30 s "
                        "runs and the probes of the rows not reproduced)")
    p.add_argument("--json", action="store_true",
                   help='print {"rows": [...], "counts": {...}, ...} as JSON')
    p.add_argument("--rows", metavar="ID,ID", help="only these rows (comma-separated ids)")
    p.add_argument("--jobs", type=_jobs, default=1,
                   help="worker processes (default 1: in this process)")
    p.add_argument("--regenerate-models", action="store_true",
                   help="identify the twin models on the shipped rig and rewrite twin.toml "
                   "in the catalogue folder the package reads (models/ in a source checkout "
                   "or an editable install; inside site-packages for an installed package, "
                   "where a reinstall replaces it); nothing else runs")
    p.add_argument("--findings", metavar="DOCS",
                   help="rewrite DOCS/findings.md and DOCS/findings.json from a fresh full "
                   "scorecard (nothing else runs)")
    p.set_defaults(func=cmd_thesis)


def cmd_thesis(args: argparse.Namespace) -> int:
    """Run the scorecard (or regenerate the twin models / the findings page); exit 0."""
    from .. import thesis

    t0 = time.perf_counter()
    if args.regenerate_models:
        path = thesis.twin_models.regenerate()
        print(f"wrote {path} ({time.perf_counter() - t0:.1f} s)")
        return 0
    if args.findings:
        from ..thesis.findings import ensure_page

        page, _ = ensure_page(args.findings, force=True, jobs=args.jobs)
        print(f"wrote {page} and findings.json ({time.perf_counter() - t0:.1f} s)")
        return 0
    ids = None
    if args.rows:
        ids = [s.strip() for s in args.rows.split(",") if s.strip()]
        for i in ids:
            thesis.row(i)  # unknown ids: ValueError (exit 2) before anything runs
    card = thesis.scorecard(quick=args.quick, rows=ids, jobs=args.jobs)
    if args.json:
        print(card.to_json())
    else:
        print(card.table())
        print(f"{'quick' if card.quick else 'full'} protocol, rig {card.rig}; wall time "
              f"{card.wall_time:.1f} s")
    sys.stdout.flush()
    return 0
