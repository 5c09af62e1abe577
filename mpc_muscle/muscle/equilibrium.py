"""Static equilibria and inverse problems of the McKibben muscle (Fig. 1.3, 4.2, 4.3).

The thick-wall force of Eq. 4.11 / 4.12 (Eq. 4.8 for ``t_k = 0``) against a hanging load
``m g`` on the monotone branch ``[zero_force_length, L0]``, where the force grows with ``L``.
Units: pressure [MPa], load [kg], length [mm].

Arguments of the functions, each a float or an array: ``p`` the gauge pressure [MPa], ``>= 0``,
``m`` the hanging load [kg], ``>= 0``, ``L`` the muscle length [mm], broadcasting against each
other (numpy rules); ``geometry`` a :class:`~mpc_muscle.muscle.geometry.MuscleGeometry`
(default ``REFERENCE_GEOMETRY``, the Table 6.2 muscle; the thick-wall force, Eq. 4.8 when
``t_k = 0``); ``on_overload`` ``"clip"`` (default) or ``"raise"``, what to do when the load
exceeds the force at ``L0`` (see :func:`equilibrium_length`). Values out of range raise
``ValueError``. Results have the broadcast shape, a ``float`` for scalar arguments.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatOrArray, checked_array, one_of, scalar_or_array
from .forces import thick_wall_force
from .geometry import REFERENCE_GEOMETRY, G, MuscleGeometry, checked_geometry
from .volumes import zero_force_length

__all__ = ["equilibrium_contraction_rate", "equilibrium_length", "holding_pressure"]


def _equilibrium_scalar(p: float, m: float, g: MuscleGeometry,
                        on_overload: Literal["clip", "raise"]) -> float:
    if p == 0.0:
        return g.L0  # no pressure: no contraction, whatever the load
    w = m * G
    if w == 0.0:
        return zero_force_length(g)
    f_L0 = float(thick_wall_force(g.L0, p, g))
    if w >= f_L0:
        if on_overload == "raise":
            raise ValueError(
                f"m = {m:g} kg needs {w:g} N but p = {p:g} MPa gives at most {f_L0:g} N at "
                f"L0 = {g.L0:g} mm; the load would stretch the muscle beyond L0 (not modelled)")
        return g.L0
    from scipy.optimize import brentq  # loaded where used (~0.2 s)

    return float(brentq(lambda x: float(thick_wall_force(x, p, g)) - w,
                        zero_force_length(g), g.L0, xtol=1e-12, rtol=4 * np.finfo(float).eps))


def equilibrium_length(p: ArrayLike, m: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY,
                       *, on_overload: Literal["clip", "raise"] = "clip") -> FloatOrArray:
    """Return the length [mm] of static equilibrium ``F(L, p) = m g``, ``p`` [MPa], ``m`` [kg].

    Eq. 4.11/4.12, Eq. 4.8 when ``t_k = 0``. Solved with ``scipy.optimize.brentq`` on the
    monotone branch ``[zero_force_length(geometry), L0]``, where the force grows with ``L``.
    Explicit edge cases:

    * ``p == 0``: returns ``L0`` (no contraction).
    * ``m == 0`` and ``p > 0``: returns :func:`zero_force_length` (``b / sqrt(3)`` for ``t_k = 0``).
    * ``m g >= F(L0, p)`` (load too large for the pressure): the model has no rubber elasticity
      and cannot stretch beyond ``L0``; ``on_overload="clip"`` returns ``L0`` (contraction rate
      0), ``on_overload="raise"`` raises ``ValueError``.
    """
    g = checked_geometry(geometry)
    one_of("on_overload", on_overload, ("clip", "raise"))
    pp, mm = np.broadcast_arrays(checked_array("p", p, "MPa", 0.0),
                                 checked_array("m", m, "kg", 0.0))
    out = np.empty(pp.shape)
    for idx in np.ndindex(pp.shape):
        out[idx] = _equilibrium_scalar(float(pp[idx]), float(mm[idx]), g, on_overload)
    return scalar_or_array(out)


def equilibrium_contraction_rate(p: ArrayLike, m: ArrayLike,
                                 geometry: MuscleGeometry = REFERENCE_GEOMETRY, *,
                                 on_overload: Literal["clip", "raise"] = "clip") -> FloatOrArray:
    """Return Eq. 3.2 at the static equilibrium, ``eta = (L0 - L_eq) / L0`` [-] (Fig. 4.2, 4.3).

    At pressure ``p`` [MPa] and load ``m`` [kg]; ``eta`` in ``[0, 1 - zero_force_length / L0]``.
    See :func:`equilibrium_length` for the solver and the edge cases (``p = 0`` or overload give
    ``eta = 0`` with ``on_overload="clip"``).
    """
    g = checked_geometry(geometry)
    L = np.asarray(equilibrium_length(p, m, g, on_overload=on_overload))
    return scalar_or_array((g.L0 - L) / g.L0)


def holding_pressure(m: ArrayLike, L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                     ) -> FloatOrArray:
    """Return the pressure [MPa] that holds the load ``m`` [kg] at the length ``L`` [mm].

    ``p = m g / F(L, 1 MPa)`` (F linear in p), for ``L`` in ``(zero_force_length(geometry), L0]``
    (no force below it).
    """
    g = checked_geometry(geometry)
    mm = checked_array("m", m, "kg", 0.0)
    a = checked_array("L", L, "mm", 0.0, g.L0)
    L_lo = zero_force_length(g)
    if np.any(a <= L_lo):
        raise ValueError(f"L must be in ({L_lo:g}, {g.L0:g}] [mm] (positive force), got {L!r}")
    return scalar_or_array(mm * G / np.asarray(thick_wall_force(a, 1.0, g)))
