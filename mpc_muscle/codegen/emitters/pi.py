"""PI (thesis section 5.2) as C: :meth:`~mpc_muscle.controllers.pi.PILaw.command` in order."""

from __future__ import annotations

from ...controllers.pi import PI
from ..generated import Generated, emit

__all__ = ["emit_pi"]

_AW = {"clamp": 0, "backcalc": 1, "none": 2}


@emit.register(PI)
def emit_pi(ctrl: PI) -> Generated:
    """C of a :class:`~mpc_muscle.controllers.pi.PI` (no tables: four constants)."""
    law = ctrl.law
    return Generated(template="pi", context={"law": law, "aw": _AW[law.anti_windup]},
                     preview=1, table_bytes=0, doc="PI controller (thesis 5.2)",
                     solver="closed form", safe="s->u")
