"""The notes of the compare report (:mod:`mpc_muscle.report`): read first, and warnings.

:func:`read_first` is the note above the results (sampling periods and the PI at the slower
rate, the models the controllers predict with, the loaded reference, where the findings are);
:func:`warning_expectation` says whether a warning a compare run raised is expected and why,
and :func:`warnings_table` lists them with that verdict.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .configs import ControllerConfig

__all__ = ["read_first", "warning_expectation", "warnings_table", "warnings_title"]


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def read_first(configs: Sequence[ControllerConfig]) -> str:
    """Return the note above the results: sampling periods, the printed G2, the findings."""
    notes = []
    slow = max(c.Ts for c in configs)
    fast = [c for c in configs if c.Ts < slow]
    if fast:
        rest = ", ".join(c.name for c in configs if c.Ts == slow)
        notes.append(f"{', '.join(c.name for c in fast)} "
                     f"{'is' if len(fast) == 1 else 'are'} sampled at Ts = "
                     f"{', '.join(sorted({f'{c.Ts:g}' for c in fast}))} s, "
                     f"{slow / min(c.Ts for c in fast):.3g}x the rate of the others ({rest}, "
                     f"Ts = {slow:g} s), as in the thesis: a faster loop tracks a sine more "
                     "closely and counts its switches and step times over more samples. "
                     "The tables rank each Ts apart.")
        pi = [c.name for c in configs if c.kind == "pi" and c.Ts == slow]
        if pi:
            notes.append(f"{', '.join(pi)} is the same PI at Ts = {slow:g} s (the thesis's "
                         "Fig. 5.3: at 0.1 s it 'cannot make the muscle displacement track "
                         "the reference'): the fair baseline for the model-based "
                         "controllers, which the thesis ran at 0.1 s to have time to predict.")
    twin = [c.name for c in configs if str(c.model).startswith("twin-")]
    if twin:
        notes.append(f"{', '.join(twin)} predict{'s' if len(twin) == 1 else ''} with models "
                     "identified on this rig by the thesis's procedure (twin-g2, twin-g4-bw: "
                     "the printed G2 is unstable, and Table 5.3's Bouc-Wen parameters make "
                     "the hysteresis update diverge for the rig's one-sample moves); the "
                     "others use the printed models.")
    g2 = [c.name for c in configs if c.model == "thesis-g2"]
    if g2:
        notes.append(f"{', '.join(g2)} predicts with the thesis's G2 as printed (Eq. 5.1), "
                     "which is unstable: a pole at 1.31, outside the unit circle, so "
                     "its prediction runs away from any displacement away from the operating "
                     "point within the horizon. Its large error is what that printed model "
                     "gives on the rig, not a tuning fault (the sign-corrected hypothesis "
                     "thesis-g2-signfix does no better).")
    notes.append("Under a load every controller here tracks the sine about 75 mm (section "
                 "5.6.4's reference for the loaded AMPC). The thesis scorecard's Table 5.2 "
                 "rows run Table 5.2's own protocol, the 95 mm sine with the load too "
                 "(5.4.2: 'all experimental conditions not changed'), so their loaded errors "
                 "differ from this table's.")
    notes.append("What these numbers mean and how they compare with the thesis's Tables 5.2 "
                 "and 5.4 is written up in docs/findings.md of the mpc-muscle source (the "
                 "departures from the thesis are listed in docs/thesis-deviations.md). The rig "
                 "is a simulation (VirtualRig), not the laboratory rig.")
    return '<ul id="read-first">' + "".join(f"<li>{_e(n)}</li>" for n in notes) + "</ul>"


def warning_expectation(configuration: str, load_kg: float, text: str) -> tuple[bool, str]:
    """Return ``(expected, why)`` for a warning a compare run raised.

    ``text`` is ``"<Category>: <message>"`` (``Comparison.warning_records``). A
    ``ReachWarning`` under a load is expected: the nominal models were identified without
    load about their operating point (95 mm), and the loaded sine (about 75 mm, section
    5.6.4) dips below the displacement they predict for commands within +-10 V. Without load
    the sine lies inside every printed model's reach, so there it is not; nor is any other
    warning.
    """
    if text.startswith("ReachWarning:") and float(load_kg) > 0.0:
        return True, (f"under {float(load_kg):g} kg the reference is the loaded sine about "
                      "75 mm (section 5.6.4), but the controller's model was identified "
                      "without load about its operating point (y_op in the message): part "
                      "of the sine lies outside what the model predicts for |u| <= 10 V. "
                      "The controller still runs on the rig; its loaded error in the table "
                      "shows what the model's mismatch costs.")
    if text.startswith("ReachWarning:"):
        return False, ("without load the thesis sine lies inside the reach of the printed "
                       "models about 95 mm: check the model's operating point, as the "
                       "message says")
    return False, "not a warning compare is known to raise: read the message"


def warnings_table(records: Sequence[tuple[str, float, str]]) -> str:
    """Return the HTML table of ``(configuration, load [kg], text)`` warnings, with verdicts."""
    if not records:
        return '<p class="meta">The runs raised no warnings.</p>'
    head = "".join(f'<th class="name">{h}</th>' for h in ("configuration", "load [kg]",
                                                          "expected?", "warning"))
    body = []
    for n, x, w in records:
        ok, why = warning_expectation(n, x, w)
        body.append(f'<tr class="{"expected" if ok else "unexpected"}"><td class="name">'
                    f"{_e(n)}</td><td>{_e(f'{float(x):g}')}</td><td class=\"name\">"
                    f"{'expected' if ok else 'NOT expected'}: {_e(why)}</td>"
                    f'<td class="name warning">{_e(w)}</td></tr>')
    return (f'<table id="warnings-table"><thead><tr>{head}</tr></thead><tbody>'
            f"{''.join(body)}</tbody></table><p class=\"meta\">Each warning once per "
            "configuration and load, as Python emitted it while that run was set up or ran; "
            "'expected' says why this comparison raises it, 'NOT expected' asks you to read "
            "it.</p>")


def warnings_title(records: Sequence[tuple[str, float, str]]) -> str:
    """Return the section title: ``"Warnings (N, k expected)"``."""
    n_ok = sum(warning_expectation(*r)[0] for r in records)
    return f"Warnings ({len(records)}" + (f", {n_ok} expected)" if records else ")")
