"""The adaptive MPC's per-step rebuild into one fresh array, and its lean law's lazy source.

:func:`~mpc_muscle.qp.box_qp_kernel.rebuild_kernel` returns the seven matrices of a new estimate
(``Psi``, ``S``, ``Theta``, ``H``, ``Theta^T Q E``, ``P_v``, ``F_v``) as seven arrays; handing
each from compiled code to Python costs ~0.5 us, ~4 us of an adaptive step, though the step
itself reads only ``P_v`` and ``F_v`` (the box QP) and the first row of ``A``.
:func:`flat_rebuild_kernel` runs the same compiled parts in the same order
(:func:`~mpc_muscle.qp.box_qp_kernel.fill_arx`, the condensing of
:func:`~mpc_muscle.qp.step_response_kernel.condense_kernel`, the box data of
:func:`~mpc_muscle.qp.step_response_kernel.box_data_kernel`: the same numbers) and copies them
into one new array; :class:`FlatStepResponse` is the
:class:`~mpc_muscle.qp.condensing.StepResponse` of that array, its matrices made (views)
when first read. Each step gets a new array: a law handed out earlier never changes.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._jit import numba_jit
from .box_qp_kernel import compiled_box_qp, fill_arx
from .condensing import StepResponse
from .step_response_kernel import compiled_box_data, compiled_condense

__all__ = ["MODEL_REFUSED", "PRELUDE_REFUSED", "FlatLayout", "FlatStepResponse",
           "compiled_flat_rebuild", "compiled_preview_check", "compiled_rebuild_solve",
           "flat_rebuild_kernel", "preview_check_kernel", "rebuild_solve_kernel"]

Array = NDArray[np.float64]


class FlatLayout:
    """Where each matrix lies in the array of :func:`compiled_flat_rebuild` (row-major).

    Order: ``P_v (Hu, Hu)``, ``F_v (Hu, n_p)``, ``A0 (nx,)``, ``Psi (Hp, nx)``,
    ``S (Hp + 1,)``, ``Theta (Hp, Hu)``, ``H (Hu, Hu)``, ``Theta^T Q E (Hu, n_p)``.
    """

    __slots__ = ("offsets", "shapes", "size")

    NAMES = ("Pv", "Fv", "A0", "Psi", "S", "Theta", "H", "ThQE")

    def __init__(self, Hp: int, Hu: int, nx: int, n_p: int) -> None:
        shapes: tuple[tuple[int, ...], ...] = (
            (Hu, Hu), (Hu, n_p), (nx,), (Hp, nx), (Hp + 1,), (Hp, Hu), (Hu, Hu), (Hu, n_p))
        offsets = [0]
        for s in shapes:
            offsets.append(offsets[-1] + int(np.prod(s)))
        self.shapes = dict(zip(self.NAMES, shapes, strict=True))
        self.offsets = dict(zip(self.NAMES, itertools.pairwise(offsets), strict=True))
        self.size = offsets[-1]

    def view(self, buf: Array, name: str) -> Array:
        """Return the matrix ``name`` in ``buf`` (a view)."""
        a, b = self.offsets[name]
        return buf[a:b].reshape(self.shapes[name])


class FlatStepResponse(StepResponse):
    """:class:`~mpc_muscle.qp.condensing.StepResponse` over one array of the flat rebuild.

    The same attributes (``Psi``, ``S``, ``Theta``, ``H``, ``ThQE``) with the same values as
    the arrays of :func:`~mpc_muscle.qp.box_qp_kernel.rebuild_kernel`; each a view of the
    array, made when first read (frozen: not assignable).
    """

    def __init__(self, buf: Array, layout: FlatLayout) -> None:
        object.__setattr__(self, "_buf", buf)
        object.__setattr__(self, "_layout", layout)

    def _get(self, name: str) -> Array:
        lay: FlatLayout = self.__dict__["_layout"]
        return lay.view(self.__dict__["_buf"], name)

    @cached_property
    def Psi(self) -> Array:
        """``C A^i``, i = 1..Hp, shape ``(Hp, nx)``."""
        return self._get("Psi")

    @cached_property
    def S(self) -> Array:
        """Step response ``S(0) = 0, S(1) .. S(Hp)``, shape ``(Hp + 1,)``."""
        return self._get("S")

    @cached_property
    def Theta(self) -> Array:
        """``Theta_ij = S(i - j)``, shape ``(Hp, Hu)``."""
        return self._get("Theta")

    @cached_property
    def H(self) -> Array:
        """``Theta^T Q Theta + R``, shape ``(Hu, Hu)``."""
        return self._get("H")

    @cached_property
    def ThQE(self) -> Array:
        """``Theta^T Q E``, shape ``(Hu, n_p)``."""
        return self._get("ThQE")


# The compiled parts the kernels below call, set (to numba dispatchers) before they are
# compiled: module globals rather than closure cells, so that numba caches the kernels on disk
# (a closure over dispatchers is compiled again in every process, ~2 s each).
_fill_nb: Any = None
_cond_nb: Any = None
_box_nb: Any = None
_qp_nb: Any = None
_pre_nb: Any = None
_flat_nb: Any = None


def flat_rebuild_kernel(theta: Array, a0_idx: NDArray[np.int64], b0_idx: int, na: int,
                        npu: int, c: Array, Q: Array, R: Array, n_p: int, ix: int, iu: int,
                        Hu: int, A: Array, b: Array, size: int) -> tuple[Array, float, bool]:
    """Return ``(buf, b0, finite)``: the rebuild of ``theta`` into one array (see the module docs).

    :func:`~mpc_muscle.qp.box_qp_kernel.rebuild_kernel`'s parts in its order (compiled only:
    :func:`compiled_flat_rebuild`), their results copied into ``buf`` in the order of
    :class:`FlatLayout`; ``A``, ``b`` of ``theta`` written into the arguments, ``b0 = b[0]``.
    """
    _fill_nb(theta, a0_idx, b0_idx, na, npu, A, b)
    Psi, S, Theta, H, ThQE = _cond_nb(A, b, c, Q, R, n_p, ix, iu, Hu)
    Pv, Fv = _box_nb(H, ThQE, iu)
    ok = bool(np.isfinite(Pv.sum() + Fv.sum()))
    out = np.empty(size)
    k = 0
    for arr in (Pv, Fv):
        for v in arr.ravel():
            out[k] = v
            k += 1
    for v in A[0]:
        out[k] = v
        k += 1
    for v in Psi.ravel():
        out[k] = v
        k += 1
    for v in S:
        out[k] = v
        k += 1
    for v in Theta.ravel():
        out[k] = v
        k += 1
    for arr in (H, ThQE):
        for v in arr.ravel():
            out[k] = v
            k += 1
    return out, b[0], ok


def compiled_flat_rebuild() -> Callable[..., tuple[Array, float, bool]] | None:
    """Return :func:`flat_rebuild_kernel` compiled (now), or None without numba.

    ``(theta, a0_idx, b0_idx, na, npu, c, Q, R, n_p, ix, iu, Hu, A, b, size) ->
    (buf, b0, finite)``: the arguments of :func:`~mpc_muscle.qp.box_qp_kernel.rebuild_kernel`
    plus the array's length (:attr:`FlatLayout.size`); ``finite`` as the rebuild's.
    """
    global _fill_nb, _cond_nb, _box_nb, _flat_nb
    if _flat_nb is None:
        fill = numba_jit(fill_arx, (np.ones(2), np.array([0, 1]), -1, 1, 1, np.zeros((2, 2)),
                                    np.zeros(2)))
        cond, box = compiled_condense(), compiled_box_data()
        if fill is None or cond is None or box is None:
            return None
        _fill_nb, _cond_nb, _box_nb = fill, cond, box
        lay = FlatLayout(3, 1, 2, 7)
        _flat_nb = numba_jit(flat_rebuild_kernel, (
            np.ones(2), np.array([0, 1]), -1, 1, 1, np.array([1.0, 0.0]), np.ones(3),
            np.ones(1), 7, 3, 5, 1, np.zeros((2, 2)), np.zeros(2), lay.size))
    fn: Callable[..., tuple[Array, float, bool]] = _flat_nb
    return fn


def preview_check_kernel(r: Array, Hp: int, max_reference: float) -> bool:
    """Return True when ``r`` has ``Hp`` values or more, each within ``+/- max_reference``.

    (NaN is not within.)

    The preview test of :func:`~mpc_muscle.qp.qp_data_kernel.step_prelude_kernel` (and of
    :func:`~mpc_muscle.controllers.base.reference_into` for a float array), on its own: the
    adaptive MPC checks the preview before its estimator moves.
    """
    if r.shape[0] < Hp:
        return False
    for i in range(Hp):
        v = r[i]
        if not (-max_reference <= v <= max_reference):
            return False
    return True


def compiled_preview_check() -> Callable[..., bool] | None:
    """Return :func:`preview_check_kernel` compiled by numba (now), or None without numba."""
    fn: Callable[..., bool] | None = numba_jit(preview_check_kernel, (np.ones(3), 2, 1e6))
    return fn


def rebuild_solve_kernel(theta: Array, a0_idx: NDArray[np.int64], iw: NDArray[np.int64],
                         fw: Array, c: Array, Q: Array, R: Array, A: Array, b: Array,
                         p: Array, r: Array, lo: Array, hi: Array, key: NDArray[np.int64],
                         v: Array, y: float,
                         u_prev: float) -> tuple[Array, float, int, int, float, int]:
    """Run the MPC's prelude, the flat rebuild and the warm box QP in one (compiled only).

    See :func:`compiled_rebuild_solve`.
    """
    if _pre_nb(p, r, y, u_prev, fw[0], iw[8], iw[1], iw[2], fw[1], fw[2]) != 0:
        return np.empty(0), 0.0, PRELUDE_REFUSED, 0, 0.0, 0
    buf, b0, ok = _flat_nb(theta, a0_idx, iw[0], iw[1], iw[2], c, Q, R, iw[3], iw[4], iw[5],
                           iw[6], A, b, iw[7])
    if not ok:
        return buf, b0, MODEL_REFUSED, 0, 0.0, 0
    Hu = iw[6]
    n_p = iw[3]
    Pv = buf[0: Hu * Hu].reshape((Hu, Hu))
    Fv = buf[Hu * Hu: Hu * Hu + Hu * n_p].reshape((Hu, n_p))
    st, it = _qp_nb(Pv, Fv, p, lo, hi, key, v, fw[3])
    bits = 0
    if Hu <= 62:
        for i in range(Hu):
            if key[i] != 0:
                bits |= 1 << i
    else:
        bits = -1
    return buf, b0, st, it, v[0], bits


#: statuses of the rebuild-and-solve besides box_qp_kernel's: the prelude refused the data
#: (nothing written), the rebuilt data are not finite (``p`` written, nothing solved)
PRELUDE_REFUSED, MODEL_REFUSED = -2, -1




def compiled_rebuild_solve() -> Callable[..., tuple[Array, float, int, int, float, int]] | None:
    """Return the compiled bookkeeping, rebuild and solve of the adaptive MPC's step, or None.

    ``(theta, a0_idx, iw, fw, c, Q, R, A, b, p, r, lo, hi, key, v, y, u_prev) ->
    (buf, b0, status, iterations, v0, bits)`` with ``iw = [b0_idx, na, npu, n_p, ix, iu, Hu,
    size, Hp]`` and ``fw = [y_op, max_reference, max_measurement, tol]``:

    1. :func:`~mpc_muscle.qp.qp_data_kernel.step_prelude_kernel` writes the MPC's ``p`` from
       ``r``, ``y``, ``u_prev``; refused (nothing written): status :data:`PRELUDE_REFUSED`;
    2. the flat rebuild of ``theta`` (:func:`compiled_flat_rebuild`; ``A``, ``b`` written);
       not finite: status :data:`MODEL_REFUSED`, nothing solved;
    3. :func:`~mpc_muscle.qp.box_qp_kernel.box_qp_kernel` on its ``P_v``, ``F_v`` for ``p``
       from the active set ``key`` (status and iterations as that kernel's; ``v0 = v[0]``,
       ``bits`` the bit mask of the active set, -1 beyond 62 moves).
    """
    global _pre_nb, _qp_nb
    from .qp_data_kernel import compiled_step_prelude

    pre, flat, kernels = compiled_step_prelude(), compiled_flat_rebuild(), compiled_box_qp()
    if pre is None or flat is None or kernels is None:
        return None
    _pre_nb, _qp_nb = pre, kernels[0]
    lay = FlatLayout(3, 1, 2, 7)
    iw = np.array([-1, 1, 1, 7, 3, 5, 1, lay.size, 3], dtype=np.int64)
    out: Callable[..., tuple[Array, float, int, int, float, int]] = numba_jit(
        rebuild_solve_kernel, (
            np.ones(2), np.array([0, 1]), iw, np.array([0.0, 1e6, 1e6, 1e-10]),
            np.array([1.0, 0.0]), np.ones(3), np.ones(1), np.zeros((2, 2)), np.zeros(2),
            np.ones(7), np.ones(3), -np.ones(1), np.ones(1), np.zeros(1, dtype=np.int64),
            np.zeros(1), 1.0, 0.0))
    return out
