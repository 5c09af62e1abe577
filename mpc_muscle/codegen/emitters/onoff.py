"""On/Off controllers as C (thesis section 5.8).

The relays here, predictive On/Off control in :mod:`.onoff_predictive`.
"""

from __future__ import annotations

from ...controllers.base import MAX_MEASUREMENT
from ...controllers.onoff.relays import RelayOnOff
from ..cwriter import c_double
from ..generated import Generated, emit
from . import onoff_predictive  # noqa: F401  (registers PredictiveOnOff)

__all__ = ["emit_relay"]


@emit.register(RelayOnOff)
def emit_relay(ctrl: RelayOnOff) -> Generated:
    """C of a :class:`~mpc_muscle.controllers.onoff.relays.RelayOnOff` (no tables)."""
    d = c_double
    kind = "three" if ctrl.three_state else "two"
    src = f"""/* @P@.c: On/Off relay (thesis 5.8),
 * thresholds r - {ctrl.below:g} / r + {ctrl.above:g} mm, {kind}-state, Ts {ctrl.Ts:g} s.
 * mpc_muscle.codegen */
#include "@P@.h"

#define YMAX {d(MAX_MEASUREMENT)}
#define BELOW {d(ctrl.below)}
#define ABOVE {d(ctrl.above)}
#define THREE_STATE {int(ctrl.three_state)}

size_t @P@_table_bytes(void) {{ return 0; }}

void @P@_reset(@P@_state *s) {{ s->prev = @P@_MODE_KEEP; s->started = 0; }}

void @P@_init(@P@_state *s) {{ @P@_reset(s); }}

static double step_core(@P@_state *s, double y, const double *r, int *status)
{{
    int mode;
    double ref = r[0];
    if (!(y >= -YMAX && y <= YMAX)) {{      /* NaN, inf, absurd: Keep (safe state) */
        s->prev = @P@_MODE_KEEP;
        s->started = 1;
        *status = @P@_STATUS_BAD_MEASUREMENT;
        return (double)@P@_MODE_KEEP;
    }}
    if (y < ref - BELOW) mode = @P@_MODE_SUPPLY;
    else if (y > ref + ABOVE) mode = @P@_MODE_DISCHARGE;
    else if (THREE_STATE) mode = @P@_MODE_KEEP;
    else if (s->started && s->prev != @P@_MODE_KEEP) mode = s->prev;
    else mode = ref - y >= 0.0 ? @P@_MODE_SUPPLY : @P@_MODE_DISCHARGE;
    s->prev = mode;
    s->started = 1;
    *status = @P@_STATUS_OK;
    return (double)mode;
}}
"""
    fields = ("    int prev;     /* mode applied at k-1 (MODE_*) */\n"
              "    int started;  /* a step was taken since reset */\n")
    return Generated(src, fields, preview=1, table_bytes=0, output="mode",
                     doc="On/Off relay (thesis 5.8)", solver="relay")
