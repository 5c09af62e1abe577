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

Modules: :mod:`~mpc_muscle.muscle.geometry` (``MuscleGeometry``, Eq. 4.1, 3.2),
:mod:`~mpc_muscle.muscle.volumes` (V(L) and dV/dL, Eq. 4.4 / 4.12, and their inverse: the one
home of the volume), :mod:`~mpc_muscle.muscle.forces` (Eq. 4.8-4.15, Tondu-Lopez),
:mod:`~mpc_muscle.muscle.equilibrium` (static equilibria, Fig. 1.3, 4.2, 4.3). Every public name
is importable from ``mpc_muscle.muscle``.
"""

from __future__ import annotations

from .._validate import FloatOrArray as FloatOrArray  # the type alias, as in the former module
from . import equilibrium, forces, geometry, volumes
from .equilibrium import *  # noqa: F403
from .forces import *  # noqa: F403
from .geometry import *  # noqa: F403
from .volumes import *  # noqa: F403

__all__ = [*geometry.__all__, *volumes.__all__, *forces.__all__, *equilibrium.__all__]
