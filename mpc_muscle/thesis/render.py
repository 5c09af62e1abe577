"""The scorecard as text (the CLI's table) and as the findings page (docs/findings.md).

Nothing here is typed by hand: every number comes from a :class:`~.scorecard.Scorecard`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from .scorecard import Scorecard

__all__ = ["HEADLINES", "VERDICT_KEY", "findings_page", "fmt", "headline_rows", "text_table"]

#: the five headline findings of chapter 5 and the rows that state them
HEADLINES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("(a)", "no load: the one-point MPC and PI reach similar errors (Table 5.2)",
     ("table5.2-mpc-vs-pi",)),
    ("(b)", "3.5 kg: the fixed-model MPC degrades far more than PI (Table 5.2)",
     ("table5.2-mpc-degradation", "table5.2-pi-degradation")),
    ("(c)", "3.5 kg: AMPC compensates the load and is best (5.5, 5.6.5)",
     ("5.6.5-ampc-best-under-load", "fig5.20-ampc-compensates-load")),
    ("(d)", "predictive On/Off halves the relay's error and cuts its Supply time (Table 5.4)",
     ("table5.4-improvement", "table5.4-on-time")),
    ("(e)", "multiple coincident points fix the one-point MPC at Ts 0.1 s (5.6.3)",
     ("fig5.25-one-point-fails", "fig5.29-multipoint-hp-insensitive")),
)


def fmt(x: Any, digits: int = 3) -> str:
    """Return a value as short text: numbers to ``digits`` significant digits, None as '-'."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, (int, float)):
        if not math.isfinite(float(x)):
            return "-"
        v = float(x)
        if v != 0.0 and (abs(v) >= 10 ** (digits + 1) or abs(v) < 10 ** -(digits - 1)):
            return f"{v:.{digits - 1}e}"
        return f"{v:.{digits}g}"
    return str(x)


def _thesis_text(r: dict[str, Any]) -> str:
    return fmt(r["thesis"], 4) if isinstance(r["thesis"], (int, float)) else str(r["thesis"])


#: what the verdict words mean (the CLI and the findings page print it)
VERDICT_KEY = ("reproduced: the thesis's stated direction holds and the value is within x1.5 of "
               "the thesis's; direction: the direction holds (for a plain number: its sign) "
               "but the value is more than x1.5 off; not reproduced: the stated direction "
               "fails; conflicting: the thesis contradicts itself (both passages cited). "
               "* marks a row the default rig was calibrated to (a fit, not a prediction).")


def _star(r: dict[str, Any]) -> str:
    return "*" if r.get("calibrated") else ""


def text_table(card: Scorecard) -> str:
    """Return the CLI table: id, thesis, project, ratio, verdict; then the counts and the key."""
    w = max([len(r["id"]) + 1 for r in card.rows] + [2])
    head = f"{'id':<{w}}  {'thesis':>10}  {'project':>10}  {'unit':<7} {'ratio':>7}  verdict"
    lines = [head, "-" * len(head)]
    for r in card.rows:
        th = _thesis_text(r) if r["kind"] != "finding" else r["claim"]
        th = th if len(th) <= 10 else th[:9] + "~"
        lines.append(f"{r['id'] + _star(r):<{w}}  {th:>10}  {fmt(r['project'], 4):>10}  "
                     f"{r['unit']:<7} {fmt(r['ratio']):>7}  {r['verdict']}")
    c, p = card.counts(), card.counts(predicted_only=True)
    n_pred = sum(p.values())
    lines.append("")
    lines.append(", ".join(f"{k} {v}" for k, v in c.items()) + f"  ({len(card.rows)} rows)")
    lines.append("without the rows the rig was calibrated to: "
                 + ", ".join(f"{k} {v}" for k, v in p.items()) + f"  ({n_pred} rows)")
    lines.append(VERDICT_KEY)
    return "\n".join(lines)


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def headline_rows(card: Scorecard) -> list[dict[str, Any]]:
    """Return the headline findings (a)-(e) from the card's rows (those the card has)."""
    have = {r["id"]: r for r in card.rows}
    out = []
    for tag, text, ids in HEADLINES:
        rs = [have[i] for i in ids if i in have]
        if rs:
            out.append({"finding": tag, "text": text, "rows": rs})
    return out


def findings_page(card: Scorecard) -> str:
    """docs/findings.md: counts, headline findings, every row, the causes, the protocols."""
    c = card.counts()
    lines = [
        "# Thesis findings on the virtual rig",
        "",
        "<!-- Generated from the thesis scorecard (mpc_muscle.thesis, docs/conf.py at docs "
        "build time): do not edit by hand. -->",
        "",
        "Every number on this page is measured by `mpc-muscle thesis"
        + (" --quick" if card.quick else "") + "` (`mm.thesis.scorecard()`): one row per "
        "numbered experiment of thesis chapters 3-6, run on the default virtual rig with the "
        "thesis's protocol, the assumptions written in each row. " + VERDICT_KEY.replace(
            "* marks", "A star (\\*) marks"),
        "",
        "The default rig (`models/virtual-rig.toml`) is calibrated to the rows marked \\* "
        "(`mpc_muscle.thesis.calibrate_twin`: the physical responses and the fixed PI / relay "
        "errors, which need no model); every other row is a prediction of the calibrated rig.",
        "",
        f"Rig `{card.rig}`, mpc_muscle {card.version}, "
        + str(card.meta.get("protocol", "quick protocol" if card.quick else "full protocol"))
        + ".",
        "",
        "| verdict | rows | of them predicted (not calibrated to) |",
        "| --- | --- | --- |",
        *[f"| {k} | {v} | {card.counts(predicted_only=True)[k]} |" for k, v in c.items()],
        f"| all | {len(card.rows)} | {sum(card.counts(predicted_only=True).values())} |",
        "",
        "## Headline findings (a)-(e)",
        "",
        "| finding | row | thesis | project | verdict |",
        "| --- | --- | --- | --- | --- |",
    ]
    for h in headline_rows(card):
        for i, r in enumerate(h["rows"]):
            name = f"{h['finding']} {h['text']}" if i == 0 else ""
            lines.append(f"| {_cell(name)} | `{r['id']}` | {_cell(_thesis_text(r))} | "
                         f"{fmt(r['project'])} | {r['verdict']} |")
    lines += ["", "## Every row", "",
              "| id | source | quantity | thesis | project | unit | ratio | verdict |",
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in card.rows:
        mark = " \\*" if r.get("calibrated") else ""
        lines.append(f"| `{r['id']}`{mark} | {_cell(r['source'])} | {_cell(r['quantity'])} | "
                     f"{_cell(_thesis_text(r))} | {fmt(r['project'], 4)} | {_cell(r['unit'])} "
                     f"| {fmt(r['ratio'])} | {r['verdict']} |")
    conflicting = [r for r in card.rows if r["verdict"] == "conflicting"]
    if conflicting:
        lines += ["", "## Where the thesis contradicts itself", ""]
        for r in conflicting:
            cites = "; ".join(f"{cc['passage']} = {fmt(cc['value'], 4)} {r['unit']}"
                              for cc in r.get("citations", []))
            lines.append(f"* `{r['id']}`: {cites}. The project ({fmt(r['project'], 4)} "
                         f"{r['unit']}) is nearer: {r.get('side') or '-'}.")
    open_rows = [r for r in card.rows if "cause" in r]
    if open_rows:
        lines += ["", "## Rows not reproduced: what was measured", ""]
        for r in open_rows:
            detail = "; ".join(f"{k}: {fmt(v, 4) if not isinstance(v, list) else v}"
                               for k, v in r.get("detail", {}).items())
            lines.append(f"* `{r['id']}` ({r['verdict']}): {_cell(r['cause'])}"
                         + (f". Measured: {_cell(detail)}" if detail else ""))
    lines += ["", "## Protocols", ""]
    for r in card.rows:
        claim = f" Claim: {r['claim']}." if r.get("claim") else ""
        lines.append(f"* `{r['id']}` ({_cell(r['source'])}, `{r['study']}`): "
                     f"{_cell(r['protocol'])}.{claim}")
    return "\n".join(lines) + "\n"
