"""The warm-started box QP of the adaptive MPC as a compiled kernel (numba).

:func:`box_qp_kernel` runs the primal-dual active-set iteration of
:func:`~mpc_muscle.qp.box_active_set.solve_box_qp` (Kunisch & Rendl 2003), the reference, in
loops: ``min 0.5 v^T P v + q^T v``, ``lo <= v <= hi`` with ``q = F p``, from the active set
``key`` (-1 lower, 0 free, +1 upper; updated in place), each free subsystem solved by Cholesky.
It returns a status instead of handing a cycling (or not positive-definite) problem on: the
caller then solves with the reference, whose primal active-set fallback always terminates.
:func:`rebuild_kernel` is the adaptive MPC's per-step rebuild in one call: the lean condensing
of :func:`~mpc_muscle.qp.step_response_kernel.condense_kernel` followed by the box-QP data of
:func:`~mpc_muscle.qp.step_response_kernel.box_data_kernel`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._jit import numba_jit
from .step_response_kernel import (
    box_data_kernel,
    compiled_box_data,
    compiled_condense,
    condense_kernel,
)

__all__ = ["box_qp_kernel", "compiled_box_qp", "rebuild_kernel"]

Array = NDArray[np.float64]

#: statuses of :func:`box_qp_kernel`
SOLVED, CYCLED, NOT_PD, NONFINITE = 0, 1, 2, 3


# C901 / PLR0912 (36 branches): one numba kernel, the whole active-set loop (add, drop,
# Cholesky up/downdate, cycling and non-finite guards) without allocation per iteration;
# box_active_set.solve_box_qp is the numpy reference it is tested equal to
def box_qp_kernel(P: Array, F: Array, p: Array, lo: Array, hi: Array,  # noqa: C901, PLR0912
                  key: NDArray[np.int64], v: Array, tol: float) -> tuple[int, int]:
    """Solve the box QP for ``q = F p`` into ``v``; return ``(status, iterations)``.

    One function (numba compiles one unit; C901 waived as for the rig's kernel).

    ``key`` (shape ``(n,)``) is the starting active set on entry and the optimum's on exit
    when the status is :data:`SOLVED` (else it is the starting one again).
    """
    n = P.shape[0]
    m = F.shape[1]
    q = np.empty(n)
    s = 0.0
    for i in range(n):
        acc = 0.0
        for j in range(m):
            acc += F[i, j] * p[j]
        q[i] = acc
        s += acc
    if not np.isfinite(s):
        return NONFINITE, 0
    nit = 2 * n + 2
    seen = np.zeros((nit, n), dtype=np.int64)
    free = np.empty(n, dtype=np.int64)
    L = np.empty((n, n))
    rhs = np.empty(n)
    g = np.empty(n)
    for it in range(1, nit + 1):
        # a repeated active set: the iteration cycles
        for t in range(it - 1):
            same = True
            for i in range(n):
                if seen[t, i] != key[i]:
                    same = False
                    break
            if same:
                key[:] = seen[0]     # back to the starting active set, for the reference
                return CYCLED, it
        for i in range(n):
            seen[it - 1, i] = key[i]
        nf = 0
        for i in range(n):
            if key[i] == 0:
                free[nf] = i
                nf += 1
            else:
                v[i] = hi[i] if key[i] > 0 else lo[i]
        if nf > 0:
            # P_FF v_F = -(q_F + P_FA v_A), by Cholesky P_FF = L L^T
            for a in range(nf):
                fa = free[a]
                acc = q[fa]
                for j in range(n):
                    if key[j] != 0:
                        acc += P[fa, j] * v[j]
                rhs[a] = -acc
            for a in range(nf):
                fa = free[a]
                for b in range(a + 1):
                    acc = P[fa, free[b]]
                    for c in range(b):
                        acc -= L[a, c] * L[b, c]
                    if a == b:
                        if not acc > 0.0:
                            key[:] = seen[0]
                            return NOT_PD, it
                        L[a, a] = np.sqrt(acc)
                    else:
                        L[a, b] = acc / L[b, b]
            for a in range(nf):
                acc = rhs[a]
                for c in range(a):
                    acc -= L[a, c] * rhs[c]
                rhs[a] = acc / L[a, a]
            for a in range(nf - 1, -1, -1):
                acc = rhs[a]
                for c in range(a + 1, nf):
                    acc -= L[c, a] * rhs[c]
                rhs[a] = acc / L[a, a]
            for a in range(nf):
                v[free[a]] = rhs[a]
        for i in range(n):
            acc = q[i]
            for j in range(n):
                acc += P[i, j] * v[j]
            g[i] = acc
        ok = True
        for i in range(n):
            si = key[i]
            if si == 0:
                if v[i] > hi[i] + tol:
                    key[i] = 1
                    ok = False
                elif v[i] < lo[i] - tol:
                    key[i] = -1
                    ok = False
            elif si * g[i] > tol:      # wrong-signed multiplier: release the bound
                key[i] = 0
                ok = False
        if ok:
            # the optimum's active set is the one just evaluated
            for i in range(n):
                key[i] = seen[it - 1, i]
            return SOLVED, it
    key[:] = seen[0]
    return CYCLED, nit


def fill_arx(theta: Array, a0_idx: NDArray[np.int64], b0_idx: int, na: int, npu: int,
             A: Array, b: Array) -> None:
    """Write the ARX-form ``A`` and ``b`` of ``theta`` in place (``ARX.fill_matrices``).

    ``A[0, j] = theta[a0_idx[j]]`` where ``a0_idx[j] >= 0``; ``b[0] = theta[b0_idx]`` if
    ``b0_idx >= 0``; the shift rows below (``na`` past outputs, ``npu`` past inputs).
    """
    nx = A.shape[0]
    for i in range(nx):
        b[i] = 0.0
        for j in range(nx):
            A[i, j] = 0.0
    for j in range(nx):
        if a0_idx[j] >= 0:
            A[0, j] = theta[a0_idx[j]]
    for i in range(1, na):
        A[i, i - 1] = 1.0
    for m in range(2, npu + 1):
        A[na + m - 1, na + m - 2] = 1.0
    if b0_idx >= 0:
        b[0] = theta[b0_idx]
    if npu > 0:
        b[na] = 1.0


def rebuild_kernel(theta: Array, a0_idx: NDArray[np.int64], b0_idx: int, na: int, npu: int,
                   c: Array, Q: Array, R: Array, n_p: int, ix: int, iu: int, Hu: int,
                   A: Array, b: Array) -> tuple[Array, Array, Array, Array, Array, Array,
                                                Array, bool]:
    """Rebuild the adaptive MPC's box QP for ``theta`` in one call.

    ``A``, ``b`` of ``theta`` (:func:`fill_arx`, written into the arguments), the lean
    condensing (``condense_kernel``) and the box-QP data (``box_data_kernel``). Returns
    ``(Psi, S, Theta, H, ThQE, P_v, F_v, finite)``.
    """
    fill_arx(theta, a0_idx, b0_idx, na, npu, A, b)
    Psi, S, Theta, H, ThQE = condense_kernel(A, b, c, Q, R, n_p, ix, iu, Hu)
    Pv, Fv = box_data_kernel(H, ThQE, iu)
    return Psi, S, Theta, H, ThQE, Pv, Fv, bool(np.isfinite(Pv.sum() + Fv.sum()))


_rebuild: Any = None   # the compiled rebuild, built over the shared compiled parts


def compiled_box_qp() -> tuple[Callable[..., Any], Callable[..., Any]] | None:
    """Return ``(box_qp_kernel, rebuild_kernel)`` compiled by numba (now), or None without it.

    The rebuild calls the same compiled condensing and box-QP data as
    :mod:`~mpc_muscle.qp.step_response_kernel` (one dispatcher each).
    """
    global _rebuild
    qp = numba_jit(box_qp_kernel, (np.eye(2), np.ones((2, 3)), np.ones(3), -np.ones(2),
                                   np.ones(2), np.zeros(2, dtype=np.int64), np.zeros(2), 1e-10))
    if qp is None:
        return None
    if _rebuild is None:
        fill = numba_jit(fill_arx, (np.ones(2), np.array([0, 1]), -1, 1, 1, np.zeros((2, 2)),
                                    np.zeros(2)))
        rb = numba_jit(_rebuild_compiled(fill, compiled_condense(), compiled_box_data()))
        rb(np.ones(2), np.array([0, 1]), -1, 1, 1, np.array([1.0, 0.0]), np.ones(2),
           np.ones(1), 5, 2, 4, 1, np.zeros((2, 2)), np.zeros(2))
        _rebuild = rb
    return qp, _rebuild


def _rebuild_compiled(fill: Any, cond: Any, box: Any) -> Callable[..., Any]:
    """:func:`rebuild_kernel` over the compiled parts (numba calls compiled functions only)."""
    def rebuild(theta: Array, a0_idx: NDArray[np.int64], b0_idx: int, na: int, npu: int,
                c: Array, Q: Array, R: Array, n_p: int, ix: int, iu: int, Hu: int, A: Array,
                b: Array) -> tuple[Array, Array, Array, Array, Array, Array, Array, bool]:
        fill(theta, a0_idx, b0_idx, na, npu, A, b)
        Psi, S, Theta, H, ThQE = cond(A, b, c, Q, R, n_p, ix, iu, Hu)
        Pv, Fv = box(H, ThQE, iu)
        return Psi, S, Theta, H, ThQE, Pv, Fv, bool(np.isfinite(Pv.sum() + Fv.sum()))
    return rebuild
