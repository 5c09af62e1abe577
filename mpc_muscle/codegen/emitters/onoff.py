"""On/Off relays as C (thesis 5.8); predictive On/Off control in :mod:`.onoff_predictive`."""

from __future__ import annotations

from ...controllers.onoff.relays import RelayOnOff
from ..generated import Generated, emit

__all__ = ["emit_relay"]


@emit.register(RelayOnOff)
def emit_relay(ctrl: RelayOnOff) -> Generated:
    """C of a :class:`~mpc_muscle.controllers.onoff.relays.RelayOnOff` (no tables)."""
    ctx = {"below": ctrl.below, "above": ctrl.above, "three_state": ctrl.three_state,
           "Ts": ctrl.Ts}
    return Generated(template="relay", context=ctx, preview=1, table_bytes=0, output="mode",
                     doc="On/Off relay (thesis 5.8)", solver="relay")
