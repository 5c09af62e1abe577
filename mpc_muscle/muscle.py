"""Static McKibben muscle model: braid geometry, volume and axial force (thesis Eq. 4.1-4.15).

Units (SPEC section 1): lengths and diameters in mm, braid angle in rad, gauge pressure in MPa,
force in N (1 MPa * 1 mm^2 = 1 N), volume in mm^3 (``*_ml`` functions: mL, 1 mL = 1000 mm^3),
load mass in kg. The braid is a set of inextensible threads of length ``b`` making ``n`` turns:

    L = b cos(psi),  D = b sin(psi) / (n pi)                       (Eq. 4.1)
    V = pi L D^2 / 4 = L (b^2 - L^2) / (4 pi n^2)                   (Eq. 4.3, 4.4)
    F = -p dV/dL = (pi p / 4) (b / (pi n))^2 (3 cos^2 psi - 1)      (Eq. 4.8, 4.11)

The force vanishes at ``psi_max = arccos(1/sqrt(3))`` (Eq. 4.9), i.e. at ``L = b / sqrt(3)``. The
monotone branch used by the inverse problems is ``b / sqrt(3) < L <= L0`` (``dV/dL < 0`` and the
force grows with length there). Array arguments broadcast against each other (numpy rules);
scalar inputs give a ``float``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from mpc_muscle._validate import finite_float, positive_float

__all__ = [
    "G",
    "PSI_MAX",
    "MuscleGeometry",
    "REFERENCE_GEOMETRY",
    "angle_from_diameter",
    "angle_from_length",
    "contraction_rate",
    "diameter_from_angle",
    "diameter_from_length",
    "dvolume_dlength",
    "equilibrium_contraction_rate",
    "equilibrium_length",
    "holding_pressure",
    "ideal_force",
    "ideal_force_from_angle",
    "length_from_angle",
    "length_from_contraction_rate",
    "thick_wall_dvolume_dlength",
    "thick_wall_force",
    "thick_wall_force_function",
    "thick_wall_volume",
    "tondu_lopez_force",
    "volume",
    "volume_ml",
    "zero_force_length",
]

G: float = 9.81
"""Gravitational acceleration used for hanging loads [m/s^2]."""

PSI_MAX: float = math.acos(1.0 / math.sqrt(3.0))
"""Braid angle of zero force, Eq. 4.9: arccos(1/sqrt(3)) = 0.9553 rad = 54.7356 deg."""

FloatOrArray = float | NDArray[np.float64]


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

def _arr(name: str, value: Any, unit: str, lo: float = -math.inf,
         hi: float = math.inf) -> NDArray[np.float64]:
    """Float array of ``value``; ``ValueError`` naming ``name`` unless finite and in [lo, hi]."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number or array [{unit}], got {value!r}") from None
    if not np.all(np.isfinite(a)) or np.any(a < lo) or np.any(a > hi):
        raise ValueError(
            f"{name} must be finite and in [{lo:g}, {hi:g}] [{unit}], got {value!r}")
    return a


def _out(a: NDArray[np.float64]) -> FloatOrArray:
    """Return 0-d arrays as ``float`` and anything else unchanged."""
    return float(a) if np.ndim(a) == 0 else a


def _geom(geometry: Any) -> MuscleGeometry:
    if not isinstance(geometry, MuscleGeometry):
        raise ValueError(f"geometry must be a MuscleGeometry, got {type(geometry).__name__}")
    return geometry


# ---------------------------------------------------------------------------------------------
# geometry (Eq. 4.1, 4.3, 4.4, 3.2)

def length_from_angle(psi: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                      ) -> FloatOrArray:
    """Eq. 4.1: ``L = b cos(psi)``.

    Parameters
    ----------
    psi : float or array, any shape
        Braid angle between thread and axis [rad], in ``[0, pi/2]``.
    geometry : MuscleGeometry
        Braid geometry.

    Returns
    -------
    float or array, shape of ``psi``
        Muscle length [mm].
    """
    g = _geom(geometry)
    return _out(g.b * np.cos(_arr("psi", psi, "rad", 0.0, math.pi / 2)))


def diameter_from_angle(psi: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                        ) -> FloatOrArray:
    """Eq. 4.1: ``D = b sin(psi) / (n pi)``.

    Parameters
    ----------
    psi : float or array, any shape
        Braid angle [rad], in ``[0, pi/2]``.
    geometry : MuscleGeometry
        Braid geometry.

    Returns
    -------
    float or array, shape of ``psi``
        Geometric outer diameter [mm].
    """
    g = _geom(geometry)
    return _out(g.b * np.sin(_arr("psi", psi, "rad", 0.0, math.pi / 2)) / (g.n * math.pi))


def angle_from_length(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                      ) -> FloatOrArray:
    """Inverse of Eq. 4.1: ``psi = arccos(L / b)``.

    Parameters
    ----------
    L : float or array, any shape
        Muscle length [mm], in ``[0, b]``.
    geometry : MuscleGeometry
        Braid geometry.

    Returns
    -------
    float or array, shape of ``L``
        Braid angle [rad], in ``[0, pi/2]``.
    """
    g = _geom(geometry)
    return _out(np.arccos(_arr("L", L, "mm", 0.0, g.b) / g.b))


def angle_from_diameter(D: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                        ) -> FloatOrArray:
    """Inverse of Eq. 4.1 (flex-sensor method I, SPEC section 7): ``psi = arcsin(D n pi / b)``.

    Parameters
    ----------
    D : float or array, any shape
        Geometric outer diameter [mm], in ``[0, b / (n pi)]``.
    geometry : MuscleGeometry
        Braid geometry.

    Returns
    -------
    float or array, shape of ``D``
        Braid angle [rad], in ``[0, pi/2]``.
    """
    g = _geom(geometry)
    d_max = g.b / (g.n * math.pi)
    x = _arr("D", D, "mm", 0.0, d_max) / d_max
    return _out(np.arcsin(np.minimum(x, 1.0)))


def diameter_from_length(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                         ) -> FloatOrArray:
    """Eq. 4.1 eliminated for psi: ``D = sqrt(b^2 - L^2) / (n pi)``.

    Parameters
    ----------
    L : float or array, any shape
        Muscle length [mm], in ``[0, b]``.
    geometry : MuscleGeometry
        Braid geometry.

    Returns
    -------
    float or array, shape of ``L``
        Geometric outer diameter [mm].
    """
    g = _geom(geometry)
    a = _arr("L", L, "mm", 0.0, g.b)
    return _out(np.sqrt(np.maximum(g.b**2 - a**2, 0.0)) / (g.n * math.pi))


def volume(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY) -> FloatOrArray:
    """Eq. 4.3/4.4: ``V = pi L D^2 / 4 = L (b^2 - L^2) / (4 pi n^2)`` (ideal cylinder, t_k ignored).

    Parameters
    ----------
    L : float or array, any shape
        Muscle length [mm], in ``[0, b]``.
    geometry : MuscleGeometry
        Braid geometry.

    Returns
    -------
    float or array, shape of ``L``
        Volume [mm^3]; 90.24e3 mm^3 at L0 for the Table 6.2 muscle.
    """
    g = _geom(geometry)
    a = _arr("L", L, "mm", 0.0, g.b)
    return _out(a * (g.b**2 - a**2) / (4.0 * math.pi * g.n**2))


def volume_ml(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY) -> FloatOrArray:
    """Eq. 4.4 in mL: ``V = L (b^2 - L^2) / (4 pi n^2) / 1000``.

    Parameters
    ----------
    L : float or array, any shape
        Muscle length [mm], in ``[0, b]``.
    geometry : MuscleGeometry
        Braid geometry.

    Returns
    -------
    float or array, shape of ``L``
        Volume [mL]; 90.2 mL at L0 for the Table 6.2 muscle (SPEC section 7).
    """
    return _out(np.asarray(volume(L, geometry)) / 1000.0)


def dvolume_dlength(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                    ) -> FloatOrArray:
    """Derivative of Eq. 4.4: ``dV/dL = (b^2 - 3 L^2) / (4 pi n^2)``.

    Negative on the monotone branch ``b / sqrt(3) < L <= b``.

    Parameters
    ----------
    L : float or array, any shape
        Muscle length [mm], in ``[0, b]``.
    geometry : MuscleGeometry
        Braid geometry.

    Returns
    -------
    float or array, shape of ``L``
        dV/dL [mm^3/mm = mm^2].
    """
    g = _geom(geometry)
    a = _arr("L", L, "mm", 0.0, g.b)
    return _out((g.b**2 - 3.0 * a**2) / (4.0 * math.pi * g.n**2))


def contraction_rate(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                     ) -> FloatOrArray:
    """Eq. 3.2: ``eta = (L0 - L) / L0``.

    Parameters
    ----------
    L : float or array, any shape
        Muscle length [mm], in ``[0, b]``.
    geometry : MuscleGeometry
        Braid geometry (gives ``L0``).

    Returns
    -------
    float or array, shape of ``L``
        Contraction rate [-] (positive = shorter than L0).
    """
    g = _geom(geometry)
    return _out((g.L0 - _arr("L", L, "mm", 0.0, g.b)) / g.L0)


def length_from_contraction_rate(eta: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                                 ) -> FloatOrArray:
    """Inverse of Eq. 3.2: ``L = L0 (1 - eta)``.

    Parameters
    ----------
    eta : float or array, any shape
        Contraction rate [-], in ``[1 - b / L0, 1]``.
    geometry : MuscleGeometry
        Braid geometry.

    Returns
    -------
    float or array, shape of ``eta``
        Muscle length [mm].
    """
    g = _geom(geometry)
    return _out(g.L0 * (1.0 - _arr("eta", eta, "-", 1.0 - g.b / g.L0, 1.0)))


# ---------------------------------------------------------------------------------------------
# forces (Eq. 4.8, 4.11-4.15; Tondu-Lopez cross-check)

def ideal_force_from_angle(psi: ArrayLike, p: ArrayLike,
                           geometry: MuscleGeometry = REFERENCE_GEOMETRY) -> FloatOrArray:
    """Eq. 4.8: ``F = (pi p / 4) (b / (pi n))^2 (3 cos^2 psi - 1)``.

    Parameters
    ----------
    psi : float or array
        Braid angle [rad], in ``[0, pi/2]``; broadcasts with ``p``.
    p : float or array
        Gauge pressure [MPa], ``>= 0``.
    geometry : MuscleGeometry
        Braid geometry (``t_k`` ignored: ideal thin-walled cylinder).

    Returns
    -------
    float or array, broadcast shape of ``psi`` and ``p``
        Axial tension [N]; zero at ``PSI_MAX`` (Eq. 4.9), negative beyond it.
    """
    g = _geom(geometry)
    a = _arr("psi", psi, "rad", 0.0, math.pi / 2)
    pp = _arr("p", p, "MPa", 0.0)
    return _out(math.pi * pp / 4.0 * (g.b / (math.pi * g.n)) ** 2 * (3.0 * np.cos(a) ** 2 - 1.0))


def ideal_force(L: ArrayLike, p: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                ) -> FloatOrArray:
    """Eq. 4.8 in terms of length (``cos psi = L / b``): ``F = p (3 L^2 - b^2) / (4 pi n^2)``.

    Parameters
    ----------
    L : float or array
        Muscle length [mm], in ``[0, b]``; broadcasts with ``p``.
    p : float or array
        Gauge pressure [MPa], ``>= 0``.
    geometry : MuscleGeometry
        Braid geometry (``t_k`` ignored).

    Returns
    -------
    float or array, broadcast shape of ``L`` and ``p``
        Axial tension [N]; 356.1 N at L = 540 mm and 0.25 MPa for the Table 6.2 muscle.
    """
    g = _geom(geometry)
    a = _arr("L", L, "mm", 0.0, g.b)
    pp = _arr("p", p, "MPa", 0.0)
    return _out(math.pi * pp / 4.0 * (g.b / (math.pi * g.n)) ** 2 * (3.0 * (a / g.b) ** 2 - 1.0))


def tondu_lopez_force(L: ArrayLike, p: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY,
                      psi0: float | None = None) -> FloatOrArray:
    """Tondu-Lopez form ``F = pi r0^2 p (3 (1 - eps)^2 cot^2 psi0 - 1 / sin^2 psi0)``.

    Relative to an initial state of braid angle ``psi0``, initial length ``L0' = b cos psi0``,
    geometric radius ``r0 = b sin(psi0) / (2 n pi)`` and strain ``eps = (L0' - L) / L0'``. For the
    ideal cylinder this is identical to Eq. 4.8 for every ``psi0`` (independent cross-check).

    Parameters
    ----------
    L : float or array
        Muscle length [mm], in ``[0, b]``; broadcasts with ``p``.
    p : float or array
        Gauge pressure [MPa], ``>= 0``.
    geometry : MuscleGeometry
        Braid geometry.
    psi0 : float, optional
        Initial braid angle [rad], in ``(0, pi/2)``; default ``geometry.psi0`` (angle at L0).

    Returns
    -------
    float or array, broadcast shape of ``L`` and ``p``
        Axial tension [N].
    """
    g = _geom(geometry)
    a = _arr("L", L, "mm", 0.0, g.b)
    pp = _arr("p", p, "MPa", 0.0)
    if psi0 is None:
        psi0 = g.psi0
    psi0 = finite_float("psi0", psi0, "rad", lo=0.0, hi=math.pi / 2, lo_open=True, hi_open=True)
    L0p = g.b * math.cos(psi0)
    r0 = g.b * math.sin(psi0) / (2.0 * g.n * math.pi)
    eps = (L0p - a) / L0p
    bracket = 3.0 * (1.0 - eps) ** 2 / math.tan(psi0) ** 2 - 1.0 / math.sin(psi0) ** 2
    return _out(math.pi * r0**2 * pp * bracket)


def thick_wall_volume(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                      ) -> FloatOrArray:
    """Eq. 4.12 (left-hand side): ``V = pi L (D - 2 t_k)^2 / 4``, ``D = sqrt(b^2 - L^2) / (n pi)``.

    Parameters
    ----------
    L : float or array, any shape
        Muscle length [mm], in ``[0, b]`` (physical only while ``D(L) > 2 t_k``).
    geometry : MuscleGeometry
        Braid geometry including the wall thickness ``t_k``.

    Returns
    -------
    float or array, shape of ``L``
        Inner volume [mm^3].
    """
    g = _geom(geometry)
    a = _arr("L", L, "mm", 0.0, g.b)
    d = np.sqrt(np.maximum(g.b**2 - a**2, 0.0)) / (g.n * math.pi)
    return _out(math.pi * a * (d - 2.0 * g.t_k) ** 2 / 4.0)


def thick_wall_dvolume_dlength(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                               ) -> FloatOrArray:
    """Derivative of Eq. 4.12: ``dV/dL = (pi / 4) (D - 2 t_k) (D - 2 t_k - 2 L^2 / (n pi s))``.

    With ``s = sqrt(b^2 - L^2)`` and ``dD/dL = -L / (n pi s)``.

    Parameters
    ----------
    L : float or array, any shape
        Muscle length [mm], in ``[0, b)``.
    geometry : MuscleGeometry
        Braid geometry including ``t_k``.

    Returns
    -------
    float or array, shape of ``L``
        dV/dL [mm^2].
    """
    g = _geom(geometry)
    a = _arr("L", L, "mm", 0.0, g.b)
    if np.any(a >= g.b):
        raise ValueError(f"L must be < b = {g.b:g} mm for dV/dL (D = 0 there), got {L!r}")
    s = np.sqrt(g.b**2 - a**2)
    di = s / (g.n * math.pi) - 2.0 * g.t_k
    return _out(math.pi / 4.0 * di * (di - 2.0 * a**2 / (g.n * math.pi * s)))


def thick_wall_force(L: ArrayLike, p: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                     ) -> FloatOrArray:
    """Eq. 4.11 with Eq. 4.12: ``F = -p dV/dL``, ``V = pi L (D - 2 t_k)^2 / 4``.

    Closed form (equal to the CasADi derivative of :func:`thick_wall_force_function`)::

        F = (pi p / 4) (b / (pi n))^2 (3 cos^2 psi - 1)
            + pi p t_k [ (b / (pi n)) (2 sin psi - 1 / sin psi) - t_k ]

    which reduces to Eq. 4.8 for ``t_k = 0``.

    Parameters
    ----------
    L : float or array
        Muscle length [mm], in ``[0, b)``; broadcasts with ``p``.
    p : float or array
        Gauge pressure [MPa], ``>= 0``.
    geometry : MuscleGeometry
        Braid geometry including ``t_k``.

    Returns
    -------
    float or array, broadcast shape of ``L`` and ``p``
        Axial tension [N].
    """
    # Eq. 4.12-4.15 as printed are inconsistent; implemented from the definition F = -p dV/dL (SPEC section 3)  # noqa: E501
    dvdl = np.asarray(thick_wall_dvolume_dlength(L, geometry))
    pp = _arr("p", p, "MPa", 0.0)
    return _out(-pp * dvdl)


def thick_wall_force_function(geometry: MuscleGeometry = REFERENCE_GEOMETRY) -> ca.Function:
    """Eq. 4.11/4.12 derived symbolically: CasADi ``F(L, p) = -p jacobian(V(L), L)``.

    Parameters
    ----------
    geometry : MuscleGeometry
        Braid geometry including ``t_k``.

    Returns
    -------
    casadi.Function
        ``thick_wall_force(L [mm], p [MPa]) -> F [N]``, scalar SX inputs and output.
    """
    g = _geom(geometry)
    L = ca.SX.sym("L")
    p = ca.SX.sym("p")
    D = ca.sqrt(g.b**2 - L**2) / (g.n * ca.pi)
    V = ca.pi * L * (D - 2.0 * g.t_k) ** 2 / 4.0
    F = -p * ca.jacobian(V, L)
    return ca.Function("thick_wall_force", [L, p], [F], ["L", "p"], ["F"])


def zero_force_length(geometry: MuscleGeometry = REFERENCE_GEOMETRY) -> float:
    """Length where the thick-wall force vanishes, ``dV/dL = 0`` (Eq. 4.9 for ``t_k = 0``).

    Solving ``3 L^2 - b^2 + 2 t_k n pi sqrt(b^2 - L^2) = 0`` with ``s = sqrt(b^2 - L^2)``:
    ``s = (t_k n pi + sqrt(t_k^2 n^2 pi^2 + 6 b^2)) / 3``, ``L = sqrt(b^2 - s^2)``; equals
    ``b / sqrt(3)`` (342.95 mm for Table 6.2) when ``t_k = 0``.

    Parameters
    ----------
    geometry : MuscleGeometry
        Braid geometry including ``t_k``.

    Returns
    -------
    float
        Lower end of the monotone branch [mm].
    """
    g = _geom(geometry)
    c = g.t_k * g.n * math.pi
    s = (c + math.sqrt(c * c + 6.0 * g.b**2)) / 3.0
    return math.sqrt(max(g.b**2 - s * s, 0.0))


# ---------------------------------------------------------------------------------------------
# inverse problems (Fig. 1.3, 4.2, 4.3)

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
    return float(brentq(lambda x: float(thick_wall_force(x, p, g)) - w,
                        zero_force_length(g), g.L0, xtol=1e-12, rtol=4 * np.finfo(float).eps))


def equilibrium_length(p: ArrayLike, m: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY,
                       *, on_overload: Literal["clip", "raise"] = "clip") -> FloatOrArray:
    """Static equilibrium ``F(L, p) = m g`` (Eq. 4.11/4.12, Eq. 4.8 when ``t_k = 0``).

    Solved with ``scipy.optimize.brentq`` on the monotone branch
    ``[zero_force_length(geometry), L0]``, where the force grows with ``L``. Explicit edge cases:

    * ``p == 0``: returns ``L0`` (no contraction).
    * ``m == 0`` and ``p > 0``: returns :func:`zero_force_length` (``b / sqrt(3)`` for ``t_k = 0``).
    * ``m g >= F(L0, p)`` (load too large for the pressure): the model has no rubber elasticity
      and cannot stretch beyond ``L0``; ``on_overload="clip"`` returns ``L0`` (contraction rate
      0), ``on_overload="raise"`` raises ``ValueError``.

    Parameters
    ----------
    p : float or array
        Gauge pressure [MPa], ``>= 0``; broadcasts with ``m``.
    m : float or array
        Hanging load [kg], ``>= 0``.
    geometry : MuscleGeometry
        Braid geometry.
    on_overload : {"clip", "raise"}
        Behaviour when the load exceeds the force at ``L0``.

    Returns
    -------
    float or array, broadcast shape of ``p`` and ``m``
        Equilibrium length [mm].
    """
    g = _geom(geometry)
    if on_overload not in ("clip", "raise"):
        raise ValueError(f"on_overload must be 'clip' or 'raise', got {on_overload!r}")
    pp, mm = np.broadcast_arrays(_arr("p", p, "MPa", 0.0), _arr("m", m, "kg", 0.0))
    out = np.empty(pp.shape)
    for idx in np.ndindex(pp.shape):
        out[idx] = _equilibrium_scalar(float(pp[idx]), float(mm[idx]), g, on_overload)
    return _out(out)


def equilibrium_contraction_rate(p: ArrayLike, m: ArrayLike,
                                 geometry: MuscleGeometry = REFERENCE_GEOMETRY, *,
                                 on_overload: Literal["clip", "raise"] = "clip") -> FloatOrArray:
    """Eq. 3.2 at the static equilibrium: ``eta = (L0 - L_eq) / L0`` (Fig. 4.2, 4.3).

    See :func:`equilibrium_length` for the solver and the edge cases (``p = 0`` or overload give
    ``eta = 0`` with ``on_overload="clip"``).

    Parameters
    ----------
    p : float or array
        Gauge pressure [MPa], ``>= 0``; broadcasts with ``m``.
    m : float or array
        Hanging load [kg], ``>= 0``.
    geometry : MuscleGeometry
        Braid geometry.
    on_overload : {"clip", "raise"}
        Behaviour when the load exceeds the force at ``L0``.

    Returns
    -------
    float or array, broadcast shape of ``p`` and ``m``
        Contraction rate [-], in ``[0, 1 - zero_force_length / L0]``.
    """
    g = _geom(geometry)
    L = np.asarray(equilibrium_length(p, m, g, on_overload=on_overload))
    return _out((g.L0 - L) / g.L0)


def holding_pressure(m: ArrayLike, L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                     ) -> FloatOrArray:
    """Pressure that holds load ``m`` at length ``L``: ``p = m g / F(L, 1 MPa)`` (F linear in p).

    Parameters
    ----------
    m : float or array
        Hanging load [kg], ``>= 0``; broadcasts with ``L``.
    L : float or array
        Muscle length [mm], in ``(zero_force_length(geometry), L0]`` (no force below it).
    geometry : MuscleGeometry
        Braid geometry (thick-wall force; Eq. 4.8 when ``t_k = 0``).

    Returns
    -------
    float or array, broadcast shape of ``m`` and ``L``
        Gauge pressure [MPa].
    """
    g = _geom(geometry)
    mm = _arr("m", m, "kg", 0.0)
    a = _arr("L", L, "mm", 0.0, g.L0)
    L_lo = zero_force_length(g)
    if np.any(a <= L_lo):
        raise ValueError(f"L must be in ({L_lo:g}, {g.L0:g}] [mm] (positive force), got {L!r}")
    return _out(mm * G / np.asarray(thick_wall_force(a, 1.0, g)))
