"""The MPC's input-bounded QP in absolute future inputs, rebuilt every step, warm-started.

For a model that changes every step (adaptive MPC) a cache of affine laws per active set
(:class:`~mpc_muscle.qp.box_active_set.BoxActiveSet`) would be invalidated each step. The
condensed QP ``min dU^T H dU - 2 (Theta^T Q E p)^T dU`` with the input bounds on the
cumulative sums ``u(k-1) + L dU`` is a box QP in ``v = u(k-1) 1 + L dU`` (``L`` lower
triangular ones, ``D = L^-1``): ``P_v = D^T P D``, ``F_v = D^T (F_q - P e_0 e_u^T)`` with
``P = 2 H`` and ``F_q = -2 Theta^T Q E``. It is solved exactly by
:func:`~mpc_muscle.qp.box_active_set.solve_box_qp`, warm-started from the last active set.
"""

from __future__ import annotations

import math
from typing import Any, cast

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from .box_active_set import solve_box_qp
from .box_qp_kernel import NONFINITE, SOLVED, compiled_box_qp
from .step_response_kernel import compiled_box_data

__all__ = ["WarmBoxQP", "input_space_qp"]

Array = NDArray[np.float64]


def input_space_qp(P: Any, Fq: Any, iu: int, D: Array | None = None) -> tuple[Any, Any]:
    """``(P_v, F_v)`` of the box QP in ``v = u(k-1) 1 + L dU`` from the move-space ``P, F_q``.

    ``P_v = D^T P D`` (symmetrised), ``F_v = D^T (F_q - P e_0 e_u^T)``, ``D = L^-1``
    (``L`` lower-triangular ones; pass ``D`` to reuse it). numpy arrays, or CasADi ``SX``
    (the C export's symbolic rebuild); the compiled copy is
    :func:`~mpc_muscle.qp.step_response_kernel.box_data_kernel`.
    """
    if D is None:
        inv: Array = np.linalg.inv(np.tril(np.ones(P.shape)))   # Any or Array by numpy version
        D = inv
    Dm: Any = ca.DM(D) if isinstance(P, (ca.SX, ca.MX)) else D
    DTP = Dm.T @ P
    Pv = DTP @ Dm
    Fv = Dm.T @ Fq
    Fv[:, iu] = Fv[:, iu] - DTP[:, 0]
    return 0.5 * (Pv + Pv.T), Fv


class WarmBoxQP:
    """Box QP of an input-bounded MPC in the absolute future inputs (see the module docs).

    Parameters
    ----------
    Hu : int
        Control horizon [samples].
    iu : int
        Index of ``u(k-1)`` in the parameter vector ``p``.
    lo, hi : float
        Input bounds in deviations [V], ``lo < hi``.
    compiled : bool
        Use the compiled kernels (default); False: the numpy references.
    """

    def __init__(self, Hu: int, iu: int, lo: float, hi: float, compiled: bool = True) -> None:
        self.Hu, self.iu = Hu, iu
        self._D = cast(Array, np.linalg.inv(np.tril(np.ones((Hu, Hu)))))
        self._lo = np.full(Hu, lo)
        self._hi = np.full(Hu, hi)
        # active set of the last solve (-1 lower, 0 free, +1 upper) and its active indices
        self._karr = np.zeros(Hu, dtype=np.int64)
        self._keyed = False
        self._active: tuple[int, ...] = ()
        self._v = np.zeros(Hu)
        self._Pv: Array | None = None
        self._Fv: Array | None = None
        # the compiled transformation (equal to input_space_qp, the reference) and the
        # compiled solve (equal to solve_box_qp, the reference), loaded now
        self._kernel = compiled_box_data() if compiled else None
        ck = compiled_box_qp() if compiled else None
        self._qp_kernel = None if ck is None else ck[0]

    @property
    def key(self) -> tuple[int, ...] | None:
        """Active set of the last solve (-1 lower, 0 free, +1 upper), None before any."""
        return tuple(self._karr.tolist()) if self._keyed else None

    @key.setter
    def key(self, value: tuple[int, ...] | None) -> None:
        self._keyed = value is not None
        self._karr[:] = 0 if value is None else value
        self._active = tuple(i for i in range(self.Hu) if self._karr[i] != 0)

    def set_input_space(self, Pv: Array, Fv: Array) -> None:
        """Set the box QP's data ``P_v`` (Hu x Hu, symmetric) and ``F_v`` (Hu x n_p) directly."""
        self._Pv, self._Fv = Pv, Fv

    def set_data(self, H: Array, ThQE: Array) -> None:
        """Set new condensed data ``H`` (Hu x Hu) and ``Theta^T Q E`` (Hu x n_p)."""
        if self._kernel is not None:
            self._Pv, self._Fv = self._kernel(np.array(H, dtype=float),
                                              np.array(ThQE, dtype=float), self.iu)
        else:
            self._Pv, self._Fv = input_space_qp(2.0 * H, -2.0 * ThQE, self.iu, self._D)

    @property
    def had_active(self) -> bool:
        """True when the last solve had an active bound."""
        return bool(self._active)

    def forget_active(self) -> None:
        """Warm-start the next solve from "all free" (the last step took the fast path)."""
        self._karr[:] = 0
        self._keyed = True
        self._active = ()

    def solve(self, p: Array) -> tuple[float, tuple[int, ...], int] | None:
        """``(v_0, active indices, iterations)`` for parameter ``p``; None for non-finite data."""
        if self._Pv is None or self._Fv is None:
            raise RuntimeError("WarmBoxQP.solve before set_data")
        if self._qp_kernel is not None:
            st, it = self._qp_kernel(self._Pv, self._Fv, p, self._lo, self._hi, self._karr,
                                     self._v, 1e-10)
            if st == SOLVED:
                k = self._karr.tolist()
                self._keyed = True
                self._active = tuple(i for i in range(self.Hu) if k[i] != 0)
                return float(self._v[0]), self._active, it
            if st == NONFINITE:
                return None
            # cycling or not positive definite: the reference, which always terminates
        return self.solve_reference(p)

    def solve_reference(self, p: Array) -> tuple[float, tuple[int, ...], int] | None:
        """:meth:`solve` by :func:`~mpc_muscle.qp.box_active_set.solve_box_qp` (numpy)."""
        assert self._Pv is not None
        assert self._Fv is not None
        qv = self._Fv @ p
        if not math.isfinite(qv.sum()):
            return None
        v, key, it = solve_box_qp(self._Pv, qv, self._lo, self._hi, self.key)
        self.key = key
        return float(v[0]), self._active, it
