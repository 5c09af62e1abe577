"""Axial force of a McKibben muscle: ideal cylinder, Tondu-Lopez form, thick wall (Eq. 4.8-4.15).

``F = -p dV/dL`` (Eq. 4.11) with V(L) from :mod:`mpc_muscle.muscle.volumes`:

    F = (pi p / 4) (b / (pi n))^2 (3 cos^2 psi - 1)                  (Eq. 4.8, t_k = 0)

zero at ``psi_max = arccos(1/sqrt(3))`` (Eq. 4.9). Units: length [mm], angle [rad], gauge
pressure [MPa], force [N] (1 MPa * 1 mm^2 = 1 N).

Arguments of the functions, each a float or an array: ``L`` the muscle length [mm] in ``[0, b]``
(``[0, b)`` for the thick wall) or ``psi`` the braid angle [rad] in ``[0, pi/2]``, and ``p`` the
gauge pressure [MPa], ``>= 0``, broadcasting against each other (numpy rules); ``geometry`` a
:class:`~mpc_muscle.muscle.geometry.MuscleGeometry` (default ``REFERENCE_GEOMETRY``, the
Table 6.2 muscle; the ideal-cylinder forms ignore its ``t_k``). Values out of range raise
``ValueError``. Results: the axial tension [N] in the broadcast shape, a ``float`` for scalars.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatOrArray, checked_array, finite_float, scalar_or_array
from .geometry import REFERENCE_GEOMETRY, MuscleGeometry, checked_geometry
from .volumes import thick_wall_dvolume_dlength, volume_expression

__all__ = [
    "ideal_force",
    "ideal_force_from_angle",
    "thick_wall_force",
    "thick_wall_force_function",
    "tondu_lopez_force",
]


def ideal_force_from_angle(psi: ArrayLike, p: ArrayLike,
                           geometry: MuscleGeometry = REFERENCE_GEOMETRY) -> FloatOrArray:
    """Return Eq. 4.8's ``F = (pi p / 4) (b / (pi n))^2 (3 cos^2 psi - 1)`` [N] at ``psi``, ``p``.

    Ideal thin-walled cylinder, ``psi`` [rad], ``p`` [MPa]; zero at ``PSI_MAX`` (Eq. 4.9),
    negative beyond it.
    """
    g = checked_geometry(geometry)
    a = checked_array("psi", psi, "rad", 0.0, math.pi / 2)
    pp = checked_array("p", p, "MPa", 0.0)
    return scalar_or_array(math.pi * pp / 4.0 * (g.b / (math.pi * g.n)) ** 2
                           * (3.0 * np.cos(a) ** 2 - 1.0))


def ideal_force(L: ArrayLike, p: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                ) -> FloatOrArray:
    """Return Eq. 4.8 in the length, ``F = p (3 L^2 - b^2) / (4 pi n^2)`` [N], at ``L``, ``p``.

    ``cos psi = L / b``, ``L`` [mm], ``p`` [MPa]; 356.1 N at L = 540 mm and 0.25 MPa for the
    Table 6.2 muscle.
    """
    g = checked_geometry(geometry)
    a = checked_array("L", L, "mm", 0.0, g.b)
    pp = checked_array("p", p, "MPa", 0.0)
    return scalar_or_array(math.pi * pp / 4.0 * (g.b / (math.pi * g.n)) ** 2
                           * (3.0 * (a / g.b) ** 2 - 1.0))


def tondu_lopez_force(L: ArrayLike, p: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY,
                      psi0: float | None = None) -> FloatOrArray:
    """Return the Tondu-Lopez force ``pi r0^2 p (3 (1 - eps)^2 cot^2 psi0 - 1 / sin^2 psi0)`` [N].

    At length ``L`` [mm] and pressure ``p`` [MPa], relative to an initial state of braid angle
    ``psi0``: initial length ``L0' = b cos psi0``, geometric radius ``r0 = b sin(psi0) / (2 n pi)``
    and strain ``eps = (L0' - L) / L0'``. For the ideal cylinder this is identical to Eq. 4.8 for
    every ``psi0`` (independent cross-check).

    Parameters
    ----------
    psi0 : float, optional
        Initial braid angle [rad], in ``(0, pi/2)``; default ``geometry.psi0`` (angle at L0).
    """
    g = checked_geometry(geometry)
    a = checked_array("L", L, "mm", 0.0, g.b)
    pp = checked_array("p", p, "MPa", 0.0)
    if psi0 is None:
        psi0 = g.psi0
    psi0 = finite_float("psi0", psi0, "rad", lo=0.0, hi=math.pi / 2, lo_open=True, hi_open=True)
    L0p = g.b * math.cos(psi0)
    r0 = g.b * math.sin(psi0) / (2.0 * g.n * math.pi)
    eps = (L0p - a) / L0p
    bracket = 3.0 * (1.0 - eps) ** 2 / math.tan(psi0) ** 2 - 1.0 / math.sin(psi0) ** 2
    return scalar_or_array(math.pi * r0**2 * pp * bracket)


def thick_wall_force(L: ArrayLike, p: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                     ) -> FloatOrArray:
    """Return Eq. 4.11 with Eq. 4.12, ``F = -p dV/dL`` [N], at ``L`` [mm] and ``p`` [MPa].

    ``V = pi L (D - 2 t_k)^2 / 4`` with the geometry's wall thickness ``t_k``, ``L < b``. Closed
    form (equal to the CasADi derivative of :func:`thick_wall_force_function`)::

        F = (pi p / 4) (b / (pi n))^2 (3 cos^2 psi - 1)
            + pi p t_k [ (b / (pi n)) (2 sin psi - 1 / sin psi) - t_k ]

    which reduces to Eq. 4.8 for ``t_k = 0``.
    """
    # Eq. 4.12-4.15 as printed are inconsistent; implemented from the definition F = -p dV/dL
    # (SPEC section 3)
    dvdl = np.asarray(thick_wall_dvolume_dlength(L, geometry))
    pp = checked_array("p", p, "MPa", 0.0)
    return scalar_or_array(-pp * dvdl)


def thick_wall_force_function(geometry: MuscleGeometry = REFERENCE_GEOMETRY) -> ca.Function:
    """Return Eq. 4.11/4.12 derived symbolically, CasADi ``F(L, p) = -p jacobian(V(L), L)``.

    A ``casadi.Function`` ``thick_wall_force(L [mm], p [MPa]) -> F [N]`` of scalar SX inputs and
    output, for the geometry including ``t_k``.
    """
    g = checked_geometry(geometry)
    L = ca.SX.sym("L")
    p = ca.SX.sym("p")
    V = volume_expression(L, g, g.t_k, ca.sqrt)  # the V(L) of thick_wall_volume
    F = -p * ca.jacobian(V, L)
    return ca.Function("thick_wall_force", [L, p], [F], ["L", "p"], ["F"])
