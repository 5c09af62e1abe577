"""The hanging load's sway mode: the rig's 2-DOF linearisation (muscle end and load).

The virtual rig hangs the load ``m_L`` from the muscle's lower end (mass ``M`` =
``moving_mass``) through a hanger of stiffness ``k_h`` and damping ``c_h`` (hook, cable,
weight stack). Linearised about a static equilibrium, with displacements ``l`` (muscle end)
and ``y`` (load) upwards [mm]::

    M   l'' = -(k_m + k_h) l + k_h y - (c + c_h) l' + c_h y'
    m_L y'' =   k_h l      - k_h y   + c_h l'       - c_h y'

The muscle end's stiffness [N/mm] is that of the force ``p S(L) - F_rubber(l)``:

    k_m = k_rubber + p dS/dL + S(L)^2 / C      (Eq. 4.8 / 4.11, S = -dV/dL)

``S^2 / C`` is the hydraulic spring of the water trapped between closed valves (``C`` the
compliance); with the pressure held (``mode="pressure"``) it is absent. ``p dS/dL`` is the
geometric stiffness of the Chou-Hannaford force. The Bouc-Wen friction is left out (its small
amplitude stiffness, about ``(f0 + f1 p) / w_max`` = 2 N/mm, is far below ``S^2 / C``).
The end stops add their stiffness and damping when the end is beyond them.

The eigenvalues of this system give the two modes: the muscle end on its hydraulic spring
(100-200 Hz) and the load swaying on the hanger (a few Hz), which a 10 Hz loop sees
(thesis section 5.2.2: PI oscillates under load; section 5.8.3: "sway of the muscle").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import finite_float
from ..muscle import G, volume_and_area, zero_force_length
from .parameters import RigParameters

__all__ = ["LoadMode", "hanger_coefficient", "load_mode", "rest_displacement",
           "rubber_force", "rubber_stiffness", "static_displacement"]

#: step of the central difference of S(L) for dS/dL [mm] (error ~1e-9 relative)
_DL = 1e-3


def rubber_force(params: RigParameters, l: float) -> float:
    """Restoring force [N] of the rubber tube and sleeve at displacement ``l`` [mm] (its one home).

    ``k_contract l`` contracted (``l >= 0``), ``k_stretch l`` stretched beyond the natural length.
    The rig's kernel (:mod:`.physics`) inlines it (tests/test_rig_mechanisms.py holds the two
    equal).
    """
    return params.k_contract * l if l >= 0.0 else params.k_stretch * l


def rubber_stiffness(params: RigParameters, l: float) -> float:
    """``d rubber_force / d l`` [N/mm] at ``l`` [mm] (:func:`rubber_force`)."""
    return params.k_contract if l >= 0.0 else params.k_stretch


@dataclass(frozen=True)
class LoadMode:
    """The load's sway mode of the linearised rig (see :func:`load_mode`).

    Attributes
    ----------
    frequency : float
        Undamped natural frequency ``|lambda| / (2 pi)`` of the load mode [Hz]; with no load,
        of the muscle end's only mode.
    damping_ratio : float
        ``-Re(lambda) / |lambda|`` [-] (for two real poles ``-(l1 + l2) / (2 sqrt(l1 l2))``).
    damped_frequency : float
        ``Im(lambda) / (2 pi)`` [Hz] (0 if overdamped): the free-oscillation frequency.
    eigenvalues : tuple of complex
        All eigenvalues of the linear system [1/s], the load mode's pair first (length 4 with a
        load, 2 without).
    muscle_stiffness : float
        ``k_m`` of the muscle end [N/mm].
    displacement : float
        Operating point ``l`` [mm].
    pressure : float
        Operating pressure ``p`` [MPa].
    load_kg : float
        Hanging load ``m_L`` [kg].
    """

    frequency: float
    damping_ratio: float
    damped_frequency: float
    eigenvalues: tuple[complex, ...]
    muscle_stiffness: float
    displacement: float
    pressure: float
    load_kg: float


def _static_force(l: float, params: RigParameters, p: float, weight: float) -> float:
    """Upward force [N] on the muscle end at rest: ``p S - F_rubber - weight - F_stop``."""
    P = params
    _, S = volume_and_area(P.L0 - l, P.geometry)
    F = p * S - weight - rubber_force(P, l)
    if l > P.l_max:
        F -= P.k_stop * (l - P.l_max)
    elif l < P.l_min:
        F += P.k_stop * (P.l_min - l)
    return F


def rest_displacement(params: RigParameters, weight: float) -> float:
    """Return the rest ``l`` [mm] at 0 MPa, no friction: the stretched rubber carries ``weight``.

    ``weight`` [N] is the load's and the potentiometer wire's; beyond ``l_min`` the stretch
    stop helps.
    """
    P = params
    l0 = -weight / P.k_stretch
    if l0 < P.l_min:  # on the stretch stop
        l0 = P.l_min - (weight + P.k_stretch * P.l_min) / P.k_stop
    return l0


def hanger_coefficient(params: RigParameters, load_kg: float, dt: float) -> float:
    """Return ``h`` [N s/mm] of the hanger force ``T + h (v' - v_y')`` implicit in one substep.

    ``h = c_h``: the hanger's spring is explicit (symplectic Euler, no numerical damping of the
    sway) while its frequency ``omega`` (both masses on ``k_h``) is resolved, ``omega dt <=
    0.5``; else (a load of grams) ``h = c_h + dt k_h``, linearly implicit like the rig's other
    stiff terms. ``load_kg`` [kg] ``> 0``, ``dt`` the substep [s].
    """
    P = params
    w2 = 1000.0 * P.hanger_stiffness * (1.0 / P.moving_mass + 1.0 / load_kg)  # [1/s^2]
    theta = 0.0 if w2 * dt * dt <= 0.25 else 1.0
    return P.hanger_damping + theta * dt * P.hanger_stiffness


def static_displacement(params: RigParameters, load_kg: float, pressure: float) -> float:
    """Return the friction-free static displacement ``l`` [mm] at ``pressure`` [MPa].

    ``p S(L) = F_rubber(l) + m_L g + F_wire`` (+ end stops) under the load ``load_kg`` [kg]:
    at rest the hanger carries ``m_L g``.

    Raises
    ------
    ValueError
        No equilibrium on the monotone branch of the muscle (``L > b / sqrt(3)``).
    """
    P = params
    weight = finite_float("load_kg", load_kg, "kg", lo=0.0) * G + P.wire_tension
    p = finite_float("pressure", pressure, "MPa", lo=0.0)
    lo = P.L0 - P.b * (1.0 - 1e-9)                 # L just below b
    hi = P.L0 - zero_force_length(P.geometry) * (1.0 + 1e-9)  # where S(L) = 0 (Eq. 4.9)
    if _static_force(lo, params, p, weight) <= 0.0 or _static_force(hi, params, p, weight) >= 0:
        raise ValueError(f"no static equilibrium at pressure = {p:g} MPa under "
                         f"load_kg = {load_kg:g} kg")
    from scipy.optimize import brentq  # loaded where used (~0.2 s)

    return float(brentq(_static_force, lo, hi, args=(params, p, weight), xtol=1e-12))


def load_mode(params: RigParameters, load_kg: float, pressure: float = 0.2,
              displacement: float | None = None, *, valves_closed: bool = True) -> LoadMode:
    """Natural frequency and damping of the hanging load's mode, from the rig's physics.

    The eigenvalues of the 2-DOF system of the module docstring (``M`` = ``moving_mass``,
    ``m_L`` = ``load_kg``, hanger ``k_h`` = ``hanger_stiffness``, ``c_h`` =
    ``hanger_damping``, muscle damping ``c`` = ``damping``), linearised at ``(displacement,
    pressure)``. The load mode is the pair of smaller modulus. Without load the system has one
    DOF and the result is the muscle end's mode.

    Parameters
    ----------
    params : RigParameters
        Rig parameters.
    load_kg : float
        Hanging load ``m_L`` [kg], ``>= 0``.
    pressure : float
        Muscle pressure ``p`` [MPa], ``>= 0`` (default 0.2 MPa, mid-range of the thesis's
        0.25-0.3 MPa supply).
    displacement : float, optional
        Displacement ``l`` [mm] (default: the friction-free static equilibrium at ``pressure``
        under the load, :func:`static_displacement`).
    valves_closed : bool
        ``True``: the water is trapped (both valves closed, On/Off Keep or a voltage in the dead
        band), ``k_m`` includes ``S^2 / C``. ``False``: the pressure is held (``mode="pressure"``).

    Returns
    -------
    LoadMode
        Frequency [Hz], damping ratio [-], eigenvalues [1/s] and the operating point.

    Raises
    ------
    ValueError
        Out-of-range arguments (the message names the unit) or no static equilibrium.
    """
    if not isinstance(params, RigParameters):
        raise ValueError(f"params must be a RigParameters, got {type(params).__name__}")
    P = params
    mL = finite_float("load_kg", load_kg, "kg", lo=0.0)
    p = finite_float("pressure", pressure, "MPa", lo=0.0, hi=1.0)  # the supply is <= 1 MPa
    l = (static_displacement(P, mL, p) if displacement is None else
         finite_float("displacement", displacement, "mm", lo=P.L0 - P.b, hi=P.L0 - P.b /
                      math.sqrt(3.0), lo_open=True, hi_open=True))
    L = P.L0 - l
    g = P.geometry
    _, S = volume_and_area(L, g)
    dS = (volume_and_area(L + _DL, g)[1] - volume_and_area(L - _DL, g)[1]) / (2.0 * _DL)
    km = rubber_stiffness(P, l) + p * dS
    if valves_closed:
        km += S * S / (P.compliance * 1000.0)  # C in mm^3/MPa
    c = P.damping
    if l > P.l_max or l < P.l_min:
        km += P.k_stop
        c += P.c_stop
    M = P.moving_mass
    if mL > 0.0:
        kh, ch = P.hanger_stiffness, P.hanger_damping
        K = np.array([[km + kh, -kh], [-kh, kh]])
        Cm = np.array([[c + ch, -ch], [-ch, ch]])
        Minv = np.diag([1.0 / M, 1.0 / mL])
    else:
        K, Cm, Minv = np.array([[km]]), np.array([[c]]), np.array([[1.0 / M]])
    n = K.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-1000.0 * Minv @ K, -1000.0 * Minv @ Cm]])  # N/mm -> N/m, N s/mm -> N s/m
    lam = np.linalg.eigvals(A)
    lam = lam[np.lexsort((-lam.imag, np.abs(lam)))]  # smallest modulus first, +Im first
    # the pair lam[0], lam[1]: conjugates (or two real poles if overdamped)
    w = math.sqrt(abs((lam[0] * lam[1]).real))
    zeta = float(-(lam[0] + lam[1]).real / (2.0 * w))
    return LoadMode(frequency=w / (2.0 * math.pi), damping_ratio=zeta,
                    damped_frequency=float(abs(lam[0].imag)) / (2.0 * math.pi),
                    eigenvalues=tuple(complex(x) for x in lam), muscle_stiffness=float(km),
                    displacement=float(l), pressure=p, load_kg=mL)
