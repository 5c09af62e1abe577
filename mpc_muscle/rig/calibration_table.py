"""The text table of a :class:`~mpc_muscle.rig.calibration.Calibration` (its ``summary()``).

Parameters with unit, prior, calibrated value (or ``at bound`` / ``= prior``: never the prior
shown as if calibrated), interval and standard error; the fit of each log's channels with the
residual checks; a legend of the columns; the warnings.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .parameters import unit_of

if TYPE_CHECKING:
    from .calibration import Calibration


def calibration_table(cal: Calibration) -> str:
    """Return the text table of ``cal`` (:meth:`Calibration.summary`)."""
    pct = f"{100 * cal.level:g} % interval"
    lines = [f"{'parameter':<16} {'unit':<8} {'prior':>10} {'calibrated':>10} {pct:>24} "
             f"{'std error':>18}  status"]
    for name, v in cal.parameters.items():
        se = cal.std_errors[name]
        a, b = cal.intervals.get(name, (math.nan, math.nan))
        iv = f"[{a:.5g}, {b:.5g}]" if math.isfinite(a) else "-"
        rel = f" ({100 * se / abs(v):.2g}%)" if math.isfinite(se) and v else ""
        err = f"{se:.3g}{rel}" if math.isfinite(se) else "-"
        status = cal.status(name)
        if status == "fitted":
            shown, text = f"{v:.5g}", "fitted"
        elif status == "at bound":
            side, bound = cal.at_bound[name]
            shown = "at bound"
            text = (f"AT BOUND: the fit ran to the {side} bound {bound:.5g} {unit_of(name)}; "
                    "not calibrated, kept at the prior (see the warning)")
        else:
            shown, text = "= prior", "not identifiable: " + cal.non_identifiable[name]
        lines.append(f"{name:<16} {unit_of(name):<8} {getattr(cal.prior, name):>10.5g} "
                     f"{shown:>10} {iv:>24} {err:>18}  {text}")
    lines.append("")
    lines.append(f"{'log':<32} {'channel':<18} {'prior fit':>9} {'fit':>8} {'rms':>9} "
                 f"{'noise':>9} {'rms/noise':>9} {'lag-1':>6}")
    checks = {(c.source, c.channel): c for c in cal.checks}
    for log, prior, fit in zip(cal.logs, cal.prior_fit_percent, cal.fit_percent_per_log,
                               strict=True):
        for ch, f in fit.items():
            c = checks.get((log.source, ch))
            extra = "" if c is None else (
                f" {c.rms:>9.3g} {c.noise:>9.3g} "
                f"{c.rms / c.noise if c.noise else math.nan:>9.2f} {c.lag1:>6.2f}")
            lines.append(f"{log.source[-32:]:<32} {f'{ch} [{_CHANNEL_UNITS[ch]}]':<18} "
                         f"{prior[ch]:>8.2f}% {f:>7.2f}%" + extra)
    lines.append(f"cost {cal.cost:.4g}, {cal.nfev} replays, {cal.method}"
                 + ("" if cal.converged else ", NOT CONVERGED (raise max_nfev)"))
    lines += _LEGEND
    lines += [f"WARNING (CalibrationWarning): {w}" for w in cal.warnings]
    return "\n".join(lines)


#: Units of the fitted channels.
_CHANNEL_UNITS = {"displacement": "mm", "pressure": "MPa"}
#: What the columns of :meth:`Calibration.summary` mean.
_LEGEND = [
    "columns:",
    "  unit        the parameter's unit (models/virtual-rig.toml)",
    "  interval    values whose simulation error stays within the level's threshold of the",
    "              best fit (profile likelihood; threshold scaled by the residuals' long-run",
    "              variance: their autocorrelation and any noise shared across logs)",
    "  std error   that variance as a local slope, parameter's unit (relative in brackets)",
    "  fit         100 (1 - |log - replay| / |log - mean(log)|) [%], the command replayed open",
    "              loop on the prior / the calibrated rig",
    "  rms         RMS residual (calibrated replay - log), the channel's unit",
    "  noise       the sensors' noise floor sqrt(noise^2 + resolution^2 / 12) of the prior's",
    "              sensor fields, the channel's unit",
    "  rms/noise   ~1: fitted down to the sensor noise (warns above 1.5 or below 0.67)",
    "  lag-1       lag-1 autocorrelation of the residuals [-]: ~0 for white sensor noise, near",
    "              1 for a model error lasting many samples (warns when Ljung-Box and the",
    "              long-run variance say so)",
]
