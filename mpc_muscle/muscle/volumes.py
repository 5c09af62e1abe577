"""The muscle volume V(L) and its length derivative: the one home of Eq. 4.4 / 4.12.

    V(L) = pi L (D - 2 t_k)^2 / 4,   D = sqrt(b^2 - L^2) / (n pi)          (Eq. 4.12, 4.1)
         = L (b^2 - L^2) / (4 pi n^2)                    for t_k = 0       (Eq. 4.3, 4.4)

Everything else that needs V(L) takes it from here: the forces ``F = -p dV/dL`` (Eq. 4.11,
:mod:`mpc_muscle.muscle.forces`, whose CasADi form differentiates the same expression), the
flowmeter estimators (Eq. 6.2 / 6.3, via :func:`length_from_volume_ml`) and the virtual rig
(:func:`volume_and_area`; its integration loop carries an inlined copy for speed, held to this
module by ``tests/test_rig.py``).

Units: lengths [mm], volume [mm^3] (``*_ml``: mL, 1 mL = 1000 mm^3), dV/dL [mm^2].

Arguments of the functions: ``L`` the muscle length [mm], a float or an array of any shape, in
``[0, b]`` (non-finite or out-of-range lengths raise ``ValueError``); ``geometry`` a
:class:`~mpc_muscle.muscle.geometry.MuscleGeometry` (default ``REFERENCE_GEOMETRY``, the
Table 6.2 muscle; the ``thick_wall_*`` functions use its wall thickness ``t_k``, the others
ignore it). Results have the shape of ``L``, a ``float`` for a scalar ``L``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import FloatOrArray, checked_array, scalar_or_array
from .geometry import REFERENCE_GEOMETRY, MuscleGeometry, checked_geometry

# volume_expression is shared with forces; __all__ is what mpc_muscle.muscle exports
__all__ = [
    "dvolume_dlength",
    "length_from_volume_ml",
    "thick_wall_dvolume_dlength",
    "thick_wall_volume",
    "thick_wall_volume_ml",
    "volume",
    "volume_and_area",
    "volume_ml",
    "zero_force_length",
]


def _array_sqrt(x: Any) -> Any:
    return np.sqrt(np.maximum(x, 0.0))


def volume_expression(L: Any, geometry: MuscleGeometry, t_k: float,
                      sqrt: Callable[[Any], Any] = _array_sqrt) -> Any:
    """Eq. 4.12 ``V = pi L (D - 2 t_k)^2 / 4`` for numpy arrays or CasADi symbols [mm^3].

    For ``t_k = 0`` the closed form of Eq. 4.4, ``L (b^2 - L^2) / (4 pi n^2)`` (no square root:
    exact at ``L = b``). ``sqrt`` is the square root of the argument's kind (``casadi.sqrt`` for
    symbols); no argument checks (:func:`thick_wall_volume` is the checked form).
    """
    g = geometry
    if t_k == 0.0:
        return L * (g.b**2 - L**2) / (4.0 * math.pi * g.n**2)
    D = sqrt(g.b**2 - L**2) / (g.n * math.pi)
    return math.pi * L * (D - 2.0 * t_k) ** 2 / 4.0


def _dvolume(a: NDArray[np.float64], g: MuscleGeometry, t_k: float) -> NDArray[np.float64]:
    """dV/dL of :func:`volume_expression` [mm^2], ``a`` in ``[0, b]`` (``< b`` when t_k > 0)."""
    if t_k == 0.0:
        return (g.b**2 - 3.0 * a**2) / (4.0 * math.pi * g.n**2)
    # with s = sqrt(b^2 - L^2), dD/dL = -L / (n pi s)
    s = np.sqrt(g.b**2 - a**2)
    di = s / (g.n * math.pi) - 2.0 * t_k
    dv: NDArray[np.float64] = math.pi / 4.0 * di * (di - 2.0 * a**2 / (g.n * math.pi * s))
    return dv


def volume(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY) -> FloatOrArray:
    """Return Eq. 4.3/4.4's volume ``V = L (b^2 - L^2) / (4 pi n^2)`` [mm^3] at ``L`` [mm].

    The ideal cylinder ``pi L D^2 / 4`` (``t_k`` ignored); 90.24e3 mm^3 at L0 for Table 6.2.
    """
    g = checked_geometry(geometry)
    return scalar_or_array(volume_expression(checked_array("L", L, "mm", 0.0, g.b), g, 0.0))


def volume_ml(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY) -> FloatOrArray:
    """Return :func:`volume` (Eq. 4.4) in mL at ``L`` [mm]; 90.2 mL at L0 for Table 6.2 (SPEC 7)."""
    return scalar_or_array(np.asarray(volume(L, geometry)) / 1000.0)


def dvolume_dlength(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                    ) -> FloatOrArray:
    """Return Eq. 4.4's derivative ``dV/dL = (b^2 - 3 L^2) / (4 pi n^2)`` [mm^2] at ``L`` [mm].

    Negative on the monotone branch ``b / sqrt(3) < L <= b``.
    """
    g = checked_geometry(geometry)
    return scalar_or_array(_dvolume(checked_array("L", L, "mm", 0.0, g.b), g, 0.0))


def thick_wall_volume(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                      ) -> FloatOrArray:
    """Return Eq. 4.12's inner volume ``V = pi L (D - 2 t_k)^2 / 4`` [mm^3] at ``L`` [mm].

    ``D = sqrt(b^2 - L^2) / (n pi)``; Eq. 4.4 when ``t_k = 0``. Physical only while
    ``D(L) > 2 t_k``.
    """
    g = checked_geometry(geometry)
    return scalar_or_array(volume_expression(checked_array("L", L, "mm", 0.0, g.b), g, g.t_k))


def thick_wall_volume_ml(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                         ) -> FloatOrArray:
    """Return :func:`thick_wall_volume` (Eq. 4.12) in mL at ``L`` [mm]; 90.24 mL at L0 (Tab 6.2)."""
    return scalar_or_array(np.asarray(thick_wall_volume(L, geometry)) / 1000.0)


def thick_wall_dvolume_dlength(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                               ) -> FloatOrArray:
    """Return the derivative of Eq. 4.12 with respect to the length, ``dV/dL``.

    ``dV/dL = (pi / 4) (D - 2 t_k) (D - 2 t_k - 2 L^2 / (n pi s))``, with
    ``s = sqrt(b^2 - L^2)`` and ``dD/dL = -L / (n pi s)``; Eq. 4.4's
    ``(b^2 - 3 L^2) / (4 pi n^2)`` when ``t_k = 0``. Result [mm^2]; ``L`` [mm] in ``[0, b)``.
    """
    g = checked_geometry(geometry)
    a = checked_array("L", L, "mm", 0.0, g.b)
    if np.any(a >= g.b):
        raise ValueError(f"L must be < b = {g.b:g} mm for dV/dL (D = 0 there), got {L!r}")
    return scalar_or_array(_dvolume(a, g, g.t_k))


def volume_and_area(L: float, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                    ) -> tuple[float, float]:
    """Return Eq. 4.12's ``(V(L) [mm^3], S = -dV/dL [mm^2])`` at a float ``L`` [mm] in ``(0, b)``.

    The scalar fast form of :func:`thick_wall_volume` and :func:`thick_wall_dvolume_dlength`
    (equal to rounding; ``tests/test_muscle.py`` holds it there) for one length, without argument
    checks: the virtual rig evaluates it at every state it reports. ``S`` is the effective area
    of ``F = p S`` (Eq. 4.11).
    """
    g = geometry
    s = math.sqrt(g.b * g.b - L * L)
    npi = g.n * math.pi
    di = s / npi - 2.0 * g.t_k
    return (0.25 * math.pi * L * di * di,
            -0.25 * math.pi * di * (di - 2.0 * L * L / (npi * s)))


def zero_force_length(geometry: MuscleGeometry = REFERENCE_GEOMETRY) -> float:
    """Length where the thick-wall force vanishes, ``dV/dL = 0`` (Eq. 4.9 for ``t_k = 0``).

    Solving ``3 L^2 - b^2 + 2 t_k n pi sqrt(b^2 - L^2) = 0`` with ``s = sqrt(b^2 - L^2)``:
    ``s = (t_k n pi + sqrt(t_k^2 n^2 pi^2 + 6 b^2)) / 3``, ``L = sqrt(b^2 - s^2)``; equals
    ``b / sqrt(3)`` (342.95 mm for Table 6.2) when ``t_k = 0``. Returns the lower end of the
    monotone branch [mm], a float.
    """
    g = checked_geometry(geometry)
    c = g.t_k * g.n * math.pi
    s = (c + math.sqrt(c * c + 6.0 * g.b**2)) / 3.0
    return math.sqrt(max(g.b**2 - s * s, 0.0))


def length_from_volume_ml(V: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                          ) -> tuple[float | NDArray[np.float64], int | NDArray[np.int8]]:
    """Invert ``V(L)`` (Eq. 4.4 / 4.12) on the monotone branch ``b / sqrt(3) < L <= b`` (Eq. 6.3).

    For ``t_k = 0`` the cubic ``L^3 - b^2 L + 4 pi n^2 V = 0`` is solved in closed form (its
    largest real root, trigonometric method) and polished by two Newton steps; for ``t_k > 0``
    the thick-wall volume of Eq. 4.12 is inverted with ``brentq``. Volumes outside
    ``[0, V(L_lo)]`` have no length on the branch: the length is clipped to the branch end
    and the flag says so (never NaN).

    Parameters
    ----------
    V : float or array, any shape
        Muscle volume [mL] (finite).

    Returns
    -------
    L : float or array, shape of ``V``
        Length [mm] in ``[L_lo, b]``, ``L_lo`` = :func:`zero_force_length` (``b / sqrt(3)`` for
        ``t_k = 0``).
    flag : int or int8 array, shape of ``V``
        0 on the branch; -1 volume below 0 (clipped to ``L = b``, or for ``t_k > 0`` to the
        length where the inner diameter vanishes); +1 volume above the maximum ``V(L_lo)``
        (clipped to ``L = L_lo``).

    Notes
    -----
    ``dV/dL = 0`` at ``L_lo``, so near the fold a volume error ``dV`` gives a length error of
    order ``sqrt(dV / (3 L_lo / (4 pi n^2)))``: the round trip is exact to 1e-9 mm from about
    0.01 mm above the fold and to about 1e-5 mm at the fold itself.
    """
    g = checked_geometry(geometry)
    Va = np.asarray(V, dtype=float)
    if not np.all(np.isfinite(Va)):
        raise ValueError(f"V must be finite [mL], got {V!r}")
    L_lo = zero_force_length(g)
    V_hi = float(thick_wall_volume_ml(L_lo, g))
    flag = np.where(Va < 0.0, -1, np.where(Va > V_hi, 1, 0)).astype(np.int8)
    Vc = np.clip(Va, 0.0, V_hi) * 1000.0  # mm^3
    if g.t_k == 0.0:
        k = 4.0 * math.pi * g.n**2
        b2 = g.b * g.b
        r = 2.0 * g.b / math.sqrt(3.0)
        # largest root of L^3 - b^2 L + k V = 0: L = r cos(acos(-k V / (2 (b/sqrt3)^3)) / 3)
        arg = np.clip(-k * Vc / (2.0 * (g.b / math.sqrt(3.0)) ** 3), -1.0, 1.0)
        L = r * np.cos(np.arccos(arg) / 3.0)
        for _ in range(2):  # Newton polish: f = L^3 - b^2 L + k V, f' = 3 L^2 - b^2
            fp = 3.0 * L * L - b2
            step = np.where(np.abs(fp) > 1e-6 * b2, (L**3 - b2 * L + k * Vc)
                            / np.where(fp == 0.0, 1.0, fp), 0.0)
            L = np.clip(L - step, L_lo, g.b)
        L_hi = g.b
    else:
        # the inner diameter D - 2 t_k vanishes at L_hi < b: the physical end of the branch
        L_hi = math.sqrt(g.b**2 - (2.0 * g.t_k * g.n * math.pi) ** 2)
        from scipy.optimize import brentq  # loaded where used (~0.2 s)

        L = np.empty_like(Vc)
        for idx in np.ndindex(Vc.shape):
            v = float(Vc[idx])
            if v >= V_hi * 1000.0:
                L[idx] = L_lo
            elif v <= 0.0:
                L[idx] = L_hi
            else:
                L[idx] = brentq(lambda x, v=v: float(thick_wall_volume(x, g)) - v, L_lo, L_hi,
                                xtol=1e-13, rtol=4 * np.finfo(float).eps)
    L = np.where(flag == -1, L_hi, np.where(flag == 1, L_lo, L))
    if L.ndim == 0:
        return float(L), int(flag)
    return L, flag
