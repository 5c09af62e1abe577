"""PI (thesis section 5.2) as C: the same arithmetic in the same order as ``PI.step``."""

from __future__ import annotations

from ...controllers.base import MAX_MEASUREMENT
from ...controllers.pi import PI
from ..cwriter import c_double
from ..generated import Generated, register

_AW = {"clamp": 0, "backcalc": 1, "none": 2}


@register("PI")
def emit_pi(ctrl: PI) -> Generated:
    """C of a :class:`~mpc_muscle.controllers.pi.PI` (no tables: four constants)."""
    d = c_double
    src = f"""/* @P@.c: PI, Kp {ctrl.kp:g} V/mm, Ki {ctrl.ki:g} V/(mm s), Ts {ctrl.Ts:g} s,
 * anti-windup {ctrl.anti_windup}, u in [{ctrl.u_min:g}, {ctrl.u_max:g}] V. mpc_muscle.codegen */
#include "@P@.h"

#define KP {d(ctrl.kp)}
#define KI {d(ctrl.ki)}
#define TS {d(ctrl.Ts)}
#define UMIN {d(ctrl.u_min)}
#define UMAX {d(ctrl.u_max)}
#define YMAX {d(MAX_MEASUREMENT)}
#define AW {_AW[ctrl.anti_windup]}

size_t @P@_table_bytes(void) {{ return 0; }}

void @P@_reset(@P@_state *s) {{ s->integral = 0.0; s->u = 0.0; }}

void @P@_init(@P@_state *s) {{ @P@_reset(s); }}

static double clip(double u) {{ return u < UMIN ? UMIN : (u > UMAX ? UMAX : u); }}

static double step_core(@P@_state *s, double y, const double *r, int *status)
{{
    double e, integral, u, u_sat;
    int saturated;
    if (!(y >= -YMAX && y <= YMAX)) {{      /* NaN, inf, absurd: hold, integrator frozen */
        *status = @P@_STATUS_BAD_MEASUREMENT;
        return s->u;
    }}
    e = r[0] - y;
    integral = s->integral + TS * e;
    u = KP * e + KI * integral;
    u_sat = clip(u);
    saturated = u_sat != u;
    if (AW == 0) {{
        if (saturated && (u - u_sat) * e > 0) {{
            integral = s->integral;
            u = KP * e + KI * integral;
            u_sat = clip(u);
        }}
    }} else if (AW == 1 && saturated && KI > 0) {{
        integral += (u_sat - u) / KI;
    }}
    s->integral = integral;
    s->u = u_sat;
    *status = @P@_STATUS_OK;
    return u_sat;
}}
"""
    fields = ("    double integral;  /* Ts * sum e [mm s] */\n"
              "    double u;         /* last command [V] */\n")
    return Generated(src, fields, preview=1, table_bytes=0, doc="PI controller (thesis 5.2)",
                     solver="closed form", safe="s->u")
