"""Render ``docs/performance.md`` from the benchmarks' JSON results (no hand-copied figures).

``python benchmarks/render.py [--results DIR] [--out PATH] [--check]`` reads every
``benchmarks/results/*.json`` (refusing a file that lacks a schema key:
:func:`_results.validate`), fills the template ``benchmarks/performance.md.jinja`` and writes
the page (``--check``: exit 1 when the committed page differs instead). In the template
``med`` / ``p99`` / ``mp`` / ``ratio`` / ``fig`` / ``extra`` look a figure up by benchmark and
case name, ``cases`` lists a benchmark's cases (for tables of every controller a run
measured); a benchmark without results, or a case it did not run, renders as "not measured",
never as an older number. ``src(bench)`` states where a figure came from: the date, the CPU,
its cores and the load average at the start and end of the run; the page ends with every
run's machine, versions and command. ``docs/conf.py`` calls :func:`ensure_page` at every docs
build; tests/test_benchmarks.py holds the committed page equal to the render of the
committed results.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from _results import RESULTS, validate  # noqa: E402

TEMPLATE = HERE / "performance.md.jinja"
PAGE = HERE.parent / "docs" / "performance.md"
NOT_MEASURED = "not measured"


def load_results(folder: Path = RESULTS) -> dict[str, dict[str, Any]]:
    """Every results file of ``folder`` by benchmark name, validated."""
    out: dict[str, dict[str, Any]] = {}
    for path in sorted(Path(folder).glob("*.json")):
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not JSON ({exc})") from None
        validate(doc, str(path))
        out[doc["benchmark"]] = doc
    return out


def number(x: float) -> str:
    """Three significant figures, no exponent for the usual magnitudes, thousands separated."""
    a = abs(x)
    if a >= 1000:
        return f"{x:,.0f}"
    if a >= 100:
        return f"{x:.0f}"
    if a >= 10:
        return f"{x:.1f}"
    if a >= 1:
        return f"{x:.2f}"
    if a == 0:
        return "0"
    return f"{x:.3g}"


UNITS = {"us": " us", "ms per rollout": " ms", "ms per run": " ms", "s": " s",
         "wall s per simulated s": " s/s"}


class Figures:
    """The look-ups the template calls; records the ones that found nothing."""

    def __init__(self, results: dict[str, dict[str, Any]]) -> None:
        self.results = results
        self.missing: list[str] = []

    def _case(self, bench: str, case: str) -> dict[str, Any] | None:
        doc = self.results.get(bench)
        if doc is None:
            self.missing.append(f"{bench} (no results file)")
            return None
        for c in doc["cases"]:
            if c["name"] == case:
                return c
        self.missing.append(f"{bench}: {case}")
        return None

    def _value(self, bench: str, case: str, key: str) -> tuple[float | None, str]:
        c = self._case(bench, case)
        if c is None or c.get(key) is None:
            return None, ""
        v = c[key]
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            return None, ""
        return float(v), c["unit"]

    def med(self, bench: str, case: str, scale: float = 1.0) -> str:
        """The median of a case, with its unit."""
        v, unit = self._value(bench, case, "median")
        return NOT_MEASURED if v is None else number(v * scale) + UNITS.get(unit, f" {unit}")

    def p99(self, bench: str, case: str) -> str:
        """The p99 of a case, with its unit."""
        v, unit = self._value(bench, case, "p99")
        return NOT_MEASURED if v is None else number(v) + UNITS.get(unit, f" {unit}")

    def mp(self, bench: str, case: str) -> str:
        """``median / p99 unit`` of a case."""
        m, unit = self._value(bench, case, "median")
        p, _ = self._value(bench, case, "p99")
        if m is None or p is None:
            return NOT_MEASURED
        return f"{number(m)} / {number(p)}{UNITS.get(unit, ' ' + unit)}"

    def ratio(self, bench: str, case: str, other: str | None = None,
              key: str = "median") -> str:
        """``key`` (median, p99) of ``case`` over that of ``other`` (default its contender),
        same run."""
        c = self._case(bench, case)
        if c is None:
            return NOT_MEASURED
        other = other or c["contender"]
        o = self._case(bench, other) if other else None
        if o is None or not c[key] or not o[key]:
            return NOT_MEASURED
        return number(c[key] / o[key]) + "x"

    def extra(self, bench: str, case: str, key: str, unit: str = "") -> str:
        """Another value a case recorded (``nodes``, ``wall_s``, ``rtf_median`` ...)."""
        v, _ = self._value(bench, case, key)
        if v is None:
            return NOT_MEASURED
        c = self._case(bench, case)
        if c is not None and isinstance(c[key], int) and not isinstance(c[key], bool):
            return f"{c[key]:,}{unit}"                 # counts (bytes, runs) as integers
        return number(v) + unit

    def fig(self, bench: str, key: str) -> str:
        """A derived figure of a run (an overhead, a throughput, a speed-up), with its unit."""
        doc = self.results.get(bench)
        f = None if doc is None else doc.get("figures", {}).get(key)
        if f is None or f.get("value") is None:
            self.missing.append(f"{bench}: figure {key}")
            return NOT_MEASURED
        unit = f["unit"]
        return number(f["value"]) + ("x" if unit in ("x", "ratio") else f" {unit}")

    def target(self, text: str, bench: str, *, median: str | None = None,
               p99: str | None = None, fig: str | None = None, ratio: str | None = None,
               other: str | None = None, key: str = "median", le: float | None = None,
               ge: float | None = None) -> str:
        """``text`` and whether the run meets it: ``: met``, ``: **missed**``, or nothing.

        The value is a case's ``median`` or ``p99``, a run's ``fig``ure, or the ``ratio`` of a
        case's median (or ``key``) to ``other``'s (default its contender), in the units the JSON
        stores them in
        (the case's or the figure's unit); the target is ``value <= le`` or ``value >= ge``.
        """
        if ((le is None) == (ge is None)
                or sum(x is not None for x in (median, p99, fig, ratio)) != 1):
            raise ValueError(f"target {text!r}: give one of median / p99 / fig / ratio and one "
                             f"of le / ge")
        value: float | None
        if median is not None or p99 is not None:
            value, _ = self._value(bench, str(median or p99), "median" if median else "p99")
        elif fig is not None:
            doc = self.results.get(bench)
            f = None if doc is None else doc.get("figures", {}).get(fig)
            value = None if f is None or f.get("value") is None else float(f["value"])
        else:
            c = self._case(bench, str(ratio))
            o = self._case(bench, other or c["contender"]) if c is not None else None
            value = (None if c is None or o is None or not c[key] or not o[key]
                     else c[key] / o[key])
        if value is None or not math.isfinite(value):
            return text
        ok = value <= le if le is not None else value >= ge
        return f"{text}: {'met' if ok else '**missed**'}"

    def src(self, bench: str) -> str:
        """Where the figures of ``bench`` came from: date, machine, load, settings."""
        doc = self.results.get(bench)
        if doc is None:
            return f"`{bench}`: not measured (no benchmarks/results/{bench}.json)"
        m = doc["machine"]
        return (f"[`{bench}`](#run-{bench}) {doc['date'][:10]}, "
                f"{m['cpu']} x {m['cores']}, load {_load(m['load_start'])} -> "
                f"{_load(m['load_end'])}{', quick settings' if doc['quick'] else ''}"
                f"{', reduced settings' if _reduced(doc) else ''}")

    def cases(self, bench: str, **match: Any) -> list[dict[str, Any]]:
        """The cases of ``bench`` whose keys equal ``match`` (e.g. ``language="C"``), in order."""
        doc = self.results.get(bench)
        if doc is None:
            self.missing.append(f"{bench} (no results file)")
            return []
        return [c for c in doc["cases"] if all(c.get(k) == v for k, v in match.items())]

    def runs(self) -> list[dict[str, Any]]:
        """The runs for the sources table, by benchmark name."""
        return [self.results[k] for k in sorted(self.results)]


def _load(load: Any) -> str:
    return "?" if not load else f"{load[0]:.1f}"


def _reduced(doc: dict[str, Any]) -> bool:
    """Whether the command set anything beyond the output path (non-default settings)."""
    words = doc["command"].split()[2:]
    skip = False
    for w in words:
        if skip:
            skip = False
            continue
        if w == "--json":
            skip = True
        elif not w.startswith("--json="):
            return True
    return False


def loaded(results: dict[str, dict[str, Any]]) -> bool:
    """Whether any run started or ended with a 1-minute load average above half its cores."""
    for doc in results.values():
        m = doc["machine"]
        for load in (m["load_start"], m["load_end"]):
            if load and m["cores"] and load[0] > 0.5 * m["cores"]:
                return True
    return False


def render(results: dict[str, dict[str, Any]] | None = None,
           template: Path = TEMPLATE) -> tuple[str, list[str]]:
    """Return the page and the look-ups that found nothing (shown as "not measured")."""
    import jinja2

    results = load_results() if results is None else results
    figs = Figures(results)
    env = jinja2.Environment(undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
                             autoescape=False)
    tpl = env.from_string(template.read_text(encoding="utf-8"))
    names = ("med", "p99", "mp", "ratio", "extra", "fig", "src", "runs", "cases", "target")
    text = tpl.render(**{n: getattr(figs, n) for n in names}, loaded=loaded(results),
                      reduced=_reduced, load=_load, quick=any(d["quick"] for d in
                                                               results.values()))
    return text, figs.missing


def ensure_page(page: Path = PAGE, folder: Path = RESULTS) -> bool:
    """Write ``page`` rendered from ``folder`` if it differs; return whether it was written."""
    text, _ = render(load_results(folder))
    if page.exists() and page.read_text(encoding="utf-8") == text:
        return False
    page.write_text(text, encoding="utf-8")
    return True


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", default=str(RESULTS), help="folder of the JSON results")
    ap.add_argument("--out", default=str(PAGE), help="the page to write")
    ap.add_argument("--check", action="store_true",
                    help="do not write: exit 1 if the page differs from the render")
    args = ap.parse_args(argv)
    text, missing = render(load_results(Path(args.results)))
    for m in missing:
        print(f"not measured: {m}")
    out = Path(args.out)
    if args.check:
        fresh = out.exists() and out.read_text(encoding="utf-8") == text
        print(f"{out}: {'fresh' if fresh else 'stale: run python benchmarks/render.py'}")
        return 0 if fresh else 1
    out.write_text(text, encoding="utf-8")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
