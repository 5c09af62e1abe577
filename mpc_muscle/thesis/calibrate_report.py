"""The text report of a twin calibration (:meth:`TwinCalibration.report`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .render import fmt

if TYPE_CHECKING:  # pragma: no cover
    from .calibrate import TwinCalibration

__all__ = ["text_report"]


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    width = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h)
             for i, h in enumerate(head)]
    line = "  ".join(h.ljust(w) for h, w in zip(head, width, strict=True))
    out = [line, "-" * len(line)]
    out += ["  ".join(c.ljust(w) for c, w in zip(r, width, strict=True)) for r in rows]
    return out


def _num(x: float) -> str:
    return fmt(x, 4)


def text_report(cal: TwinCalibration) -> str:
    """Parameters before / after, targets before / after, and the tension at the optimum."""
    lines = [f"Twin calibration: {cal.summary()}"
             + (f", {cal.failures} failed candidates" if cal.failures else ""), ""]
    rows = []
    for f in cal.free:
        a, b = cal.prior_values[f.name], cal.values[f.name]
        rows.append([f.name, _num(a), _num(b), f"{b / a:.3f}", f"{f.lo:g} .. {f.hi:g}"])
    if cal.meta.get("k_contract solved"):
        a, b = cal.prior_values["k_contract"], cal.values["k_contract"]
        rows.append(["k_contract (solved)", _num(a), _num(b), f"{b / a:.3f}",
                     "brentq on the contraction row"])
    lines += _table(["parameter", "prior", "fitted", "factor", "bounds"], rows)
    lines.append("")
    rows = []
    for t in cal.targets:
        e_b = cal.residuals_before[t.name] / t.weight
        e_a = cal.residuals[t.name] / t.weight
        rows.append([t.name, f"{t.weight:g}", t.describe(), _num(cal.before[t.name]),
                     _num(cal.after[t.name]), f"{e_b:+.2f}", f"{e_a:+.2f}",
                     "met" if abs(e_a) <= 1.0 else "outside"])
    lines += _table(["target", "w", "goal", "before", "after", "e before", "e after", ""], rows)
    lines.append("e: log(project / goal) / log(band) (band 1.5 unless stated), or a finding's "
                 "hinge (0 with 10 % to spare, 1 at the claim's threshold); cost = sum (w e)^2")
    ten = cal.tension
    if ten is None:
        return "\n".join(lines)
    lines += ["", f"Tension at the optimum (Jacobian in ln x, step {ten.step:g}, "
              f"{ten.evaluations} evaluations):"]
    pairs = zip(ten.parameters, ten.cost_gradient, strict=True)
    grad = ", ".join(f"{p} {g:+.2f}" for p, g in pairs)
    lines.append(f"d cost / d ln x: {grad}")
    conflicts = ten.conflicts()
    if conflicts:
        lines.append("targets pulling against each other (cosine of their cost gradients "
                     "< -0.5):")
        lines += [f"  {a}  vs  {b}: {c:+.2f}" for a, b, c in conflicts]
    else:
        lines.append("no two targets pull against each other (no cosine < -0.5)")
    outside = ten.outside()
    if outside:
        lines.append("targets left outside their band:")
        for o in outside:
            if not o.parameter:
                lines.append(f"  {o.target} (e {o.error:+.2f}): insensitive to every free "
                             f"parameter")
                continue
            held = f"held by {o.held_by}" if o.held_by else "nothing holds it (budget)"
            lines.append(f"  {o.target} (e {o.error:+.2f}): wants {o.parameter} {o.direction}, "
                         f"{held}")
    return "\n".join(lines)
