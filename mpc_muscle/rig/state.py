"""True state of the virtual rig, for scoring (no sensor effects)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["RigState"]


@dataclass(frozen=True)
class RigState:
    """True values of the virtual rig (for scoring; no sensor effects).

    Attributes
    ----------
    t : float
        Time [s].
    displacement : float
        Contraction ``l = L0 - L`` [mm].
    length : float
        Muscle length L [mm].
    volume : float
        Muscle volume V(L) [mL] (Eq. 4.4 / 4.12).
    pressure : float
        Muscle gauge pressure [MPa].
    velocity : float
        ``dl/dt`` [mm/s] (positive = contracting).
    w : float
        Bouc-Wen friction state [mm] (``|w| <= A / (beta + gamma)``).
    friction : float
        Friction force opposing contraction, ``(f0 + f1 p) w / w_max`` [N].
    pv1, pv2 : float
        Valve openings [-] in [0, 1].
    net_inflow : float
        Cumulative ``integral (q_in - q_out) dt`` since reset [mL].
    inflow, outflow : float
        Cumulative volumes through PV1 (into the muscle) / PV2 (to the drain) since reset [mL],
        signed (a back flow counts negative; the one-way flowmeters see only the forward part);
        ``inflow - outflow = net_inflow``.
    stored_volume : float
        Fluid volume in muscle and compliance, ``V(L) + C p`` [mL]; its change equals
        ``net_inflow``.
    force : float
        Tension at the muscle's lower end [N]: the load-cell force in isometric mode.
    load_displacement : float
        Position ``y`` of the hanging load [mm], upwards in the frame of ``displacement``:
        ``displacement - load_displacement`` is the hanger stretch (``m g / k_h`` at rest).
        Equal to ``displacement`` without load (``load_kg = 0`` or isometric).
    load_velocity : float
        ``dy/dt`` [mm/s] (``velocity`` without load).
    hanger_tension : float
        Hanger force ``k_h (l - y) + c_h (v - v_y)`` [N] pulling the muscle end down
        (``m g`` at rest; 0 without load).
    """

    t: float
    displacement: float
    length: float
    volume: float
    pressure: float
    velocity: float
    w: float
    friction: float
    pv1: float
    pv2: float
    net_inflow: float
    inflow: float
    outflow: float
    stored_volume: float
    force: float
    load_displacement: float
    load_velocity: float
    hanger_tension: float
