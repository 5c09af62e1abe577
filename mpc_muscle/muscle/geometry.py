"""McKibben braid geometry: length, diameter, braid angle, contraction rate (Eq. 4.1, 3.2).

Units (SPEC section 1): lengths and diameters [mm], braid angle [rad]. The braid is a set of
inextensible threads of length ``b`` making ``n`` turns: ``L = b cos(psi)``,
``D = b sin(psi) / (n pi)`` (Eq. 4.1). The volume V(L) is in :mod:`mpc_muscle.muscle.volumes`.

Arguments of the functions, each a float or an array of any shape: ``psi`` the braid angle
[rad] in ``[0, pi/2]``, ``L`` the muscle length [mm] in ``[0, b]``, ``D`` the geometric outer
diameter [mm] in ``[0, b / (n pi)]``, ``eta`` the contraction rate [-] in ``[1 - b / L0, 1]``;
``geometry`` a :class:`MuscleGeometry` (default :data:`REFERENCE_GEOMETRY`, the Table 6.2
muscle). Values out of range raise ``ValueError`` naming the argument. Results have the shape
of the argument (numpy broadcasting), a ``float`` for a scalar argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatOrArray, checked_array, finite_float, positive_float, scalar_or_array

# checked_geometry is shared with the sibling modules; __all__ is what mpc_muscle.muscle exports
__all__ = [
    "PSI_MAX",
    "REFERENCE_GEOMETRY",
    "G",
    "MuscleGeometry",
    "angle_from_diameter",
    "angle_from_length",
    "contraction_rate",
    "diameter_from_angle",
    "diameter_from_length",
    "length_from_angle",
    "length_from_contraction_rate",
]

G: float = 9.81
"""Gravitational acceleration used for hanging loads [m/s^2]."""

PSI_MAX: float = math.acos(1.0 / math.sqrt(3.0))
"""Braid angle of zero force, Eq. 4.9: arccos(1/sqrt(3)) = 0.9553 rad = 54.7356 deg."""


@dataclass(frozen=True)
class MuscleGeometry:
    """Braid geometry of a McKibben muscle (Eq. 4.1); defaults are the Table 6.2 reference muscle.

    Parameters
    ----------
    L0 : float
        Natural (unpressurised, unloaded) length [mm]; must be in ``(b / sqrt(3), b]``.
    b : float
        Thread length of the braid [mm], ``> 0``.
    D0 : float
        Measured outer diameter at ``L0`` [mm], ``> 0``. Informational only: the model uses the
        geometric diameter ``b sin(psi0) / (n pi)`` (14.59 mm for Table 6.2, not 17 mm; see
        SPEC section 7).
    n : float
        Number of turns of one thread [-], ``> 0``.
    t_k : float
        Wall thickness of sleeve plus rubber tube [mm] (Eq. 4.12); must be in
        ``[0, D(L0) / 2)`` so that the inner diameter ``D - 2 t_k`` is positive at ``L0``.
    """

    L0: float = 540.0
    b: float = 594.0
    D0: float = 17.0
    n: float = 5.4
    t_k: float = 0.0

    def __post_init__(self) -> None:
        b = positive_float("b", self.b, "mm")
        n = positive_float("n", self.n, "turns")
        L0 = finite_float("L0", self.L0, "mm", lo=b / math.sqrt(3.0), hi=b, lo_open=True)
        D0 = positive_float("D0", self.D0, "mm")
        r_geo = math.sqrt(b * b - L0 * L0) / (2.0 * n * math.pi)
        t_k = finite_float("t_k", self.t_k, "mm", lo=0.0, hi=r_geo, hi_open=True)
        for name, val in (("b", b), ("n", n), ("L0", L0), ("D0", D0), ("t_k", t_k)):
            object.__setattr__(self, name, val)

    @property
    def psi0(self) -> float:
        """Braid angle at the natural length ``L0`` [rad] (Eq. 4.1: ``arccos(L0 / b)``)."""
        return math.acos(self.L0 / self.b)

    @property
    def D_geometric0(self) -> float:
        """Geometric outer diameter at ``L0``, ``b sin(psi0) / (n pi)`` [mm] (Eq. 4.1)."""
        return math.sqrt(self.b**2 - self.L0**2) / (self.n * math.pi)

    @property
    def L_min(self) -> float:
        """Length at the zero-force angle ``psi_max`` of Eq. 4.9, ``b / sqrt(3)`` [mm]."""
        return self.b / math.sqrt(3.0)


REFERENCE_GEOMETRY = MuscleGeometry()
"""Table 6.2 reference muscle: L0 = 540 mm, b = 594 mm, D0 = 17 mm, n = 5.4 turns, t_k = 0."""


# ---------------------------------------------------------------------------------------------
# helpers

def checked_geometry(geometry: Any) -> MuscleGeometry:
    """``geometry`` itself; ``ValueError`` unless it is a :class:`MuscleGeometry`."""
    if not isinstance(geometry, MuscleGeometry):
        raise ValueError(f"geometry must be a MuscleGeometry, got {type(geometry).__name__}")
    return geometry


# ---------------------------------------------------------------------------------------------
# geometry (Eq. 4.1, 3.2)

def length_from_angle(psi: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                      ) -> FloatOrArray:
    """Return Eq. 4.1's length ``L = b cos(psi)`` [mm] at the braid angle ``psi`` [rad]."""
    g = checked_geometry(geometry)
    return scalar_or_array(g.b * np.cos(checked_array("psi", psi, "rad", 0.0, math.pi / 2)))


def diameter_from_angle(psi: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                        ) -> FloatOrArray:
    """Return Eq. 4.1's geometric outer diameter ``D = b sin(psi) / (n pi)`` [mm] at ``psi``."""
    g = checked_geometry(geometry)
    psi_a = checked_array("psi", psi, "rad", 0.0, math.pi / 2)
    return scalar_or_array(g.b * np.sin(psi_a) / (g.n * math.pi))


def angle_from_length(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                      ) -> FloatOrArray:
    """Return the braid angle ``psi = arccos(L / b)`` [rad] at the length ``L`` [mm] (Eq. 4.1)."""
    g = checked_geometry(geometry)
    return scalar_or_array(np.arccos(checked_array("L", L, "mm", 0.0, g.b) / g.b))


def angle_from_diameter(D: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                        ) -> FloatOrArray:
    """Return the braid angle ``psi = arcsin(D n pi / b)`` [rad] at the diameter ``D`` [mm].

    The inverse of Eq. 4.1 used by the flex sensor, method I (SPEC section 7).
    """
    g = checked_geometry(geometry)
    d_max = g.b / (g.n * math.pi)
    x = checked_array("D", D, "mm", 0.0, d_max) / d_max
    return scalar_or_array(np.arcsin(np.minimum(x, 1.0)))


def diameter_from_length(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                         ) -> FloatOrArray:
    """Return the geometric outer diameter ``D = sqrt(b^2 - L^2) / (n pi)`` [mm] at ``L`` [mm].

    Eq. 4.1 with the braid angle eliminated.
    """
    g = checked_geometry(geometry)
    a = checked_array("L", L, "mm", 0.0, g.b)
    return scalar_or_array(np.sqrt(np.maximum(g.b**2 - a**2, 0.0)) / (g.n * math.pi))


def contraction_rate(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                     ) -> FloatOrArray:
    """Return Eq. 3.2's contraction rate ``eta = (L0 - L) / L0`` [-] at the length ``L`` [mm].

    Positive when the muscle is shorter than ``L0``.
    """
    g = checked_geometry(geometry)
    return scalar_or_array((g.L0 - checked_array("L", L, "mm", 0.0, g.b)) / g.L0)


def length_from_contraction_rate(eta: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                                 ) -> FloatOrArray:
    """Return the length ``L = L0 (1 - eta)`` [mm] at the contraction rate ``eta`` [-] (Eq. 3.2)."""
    g = checked_geometry(geometry)
    return scalar_or_array(g.L0 * (1.0 - checked_array("eta", eta, "-", 1.0 - g.b / g.L0, 1.0)))
