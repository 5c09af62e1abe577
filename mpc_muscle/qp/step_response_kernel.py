"""The adaptive MPC's lean condensing and box-QP data as compiled kernels (numba).

:func:`condense_kernel` computes what :meth:`~mpc_muscle.qp.condensing.StepResponseCondenser.
condense` computes with numpy (``Psi``, the step response ``S``, ``Theta``, ``H``,
``Theta^T Q E``) in plain loops; compiled by numba it takes ~1.5 us instead of ~22 us on the
thesis G3 (Hp = Hu = 5), which the adaptive MPC pays every step. The numpy version stays the
reference (and the path without numba); tests/test_condensing.py holds the two together.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._jit import numba_jit

__all__ = ["box_data_kernel", "compiled_box_data", "compiled_condense", "condense_kernel"]

Array = NDArray[np.float64]


def condense_kernel(A: Array, b: Array, c: Array, Q: Array, R: Array, n_p: int, ix: int,
                    iu: int, Hu: int) -> tuple[Array, Array, Array, Array, Array]:
    """Return ``(Psi, S, Theta, H, ThQE)`` for ``x+ = A x + b u``, ``y = c x`` (SISO).

    Shapes: ``A (nx, nx)``, ``b (nx,)``, ``c (nx,)``, ``Q (Hp,)``, ``R (Hu,)``; the results as
    in :class:`~mpc_muscle.qp.condensing.StepResponse`.
    """
    nx = A.shape[0]
    Hp = Q.shape[0]
    Psi = np.zeros((Hp, nx))
    S = np.zeros(Hp + 1)
    cA = c.copy()
    acc = 0.0
    for k in range(Hp):
        for i in range(nx):
            acc += cA[i] * b[i]
        S[k + 1] = acc
        new = np.zeros(nx)
        for i in range(nx):
            ci = cA[i]
            if ci != 0.0:
                for j in range(nx):
                    new[j] += ci * A[i, j]
        cA = new
        Psi[k, :] = new
    Theta = np.zeros((Hp, Hu))
    for i in range(Hp):
        for j in range(Hu):
            d = i + 1 - j
            Theta[i, j] = S[d] if d > 0 else 0.0
    H = np.zeros((Hu, Hu))
    for j in range(Hu):
        for m in range(Hu):
            s = 0.0
            for i in range(Hp):
                s += Theta[i, j] * Q[i] * Theta[i, m]
            H[j, m] = s
        H[j, j] += R[j]
    ThQE = np.zeros((Hu, n_p))
    for j in range(Hu):
        for i in range(Hp):
            tq = Theta[i, j] * Q[i]
            ThQE[j, i] = tq
            for m in range(nx):
                ThQE[j, ix + m] -= tq * Psi[i, m]
            ThQE[j, iu] -= tq * S[i + 1]
    return Psi, S, Theta, H, ThQE


def box_data_kernel(H: Array, ThQE: Array, iu: int) -> tuple[Array, Array]:
    """Return ``(P_v, F_v)`` of :func:`~mpc_muscle.qp.box_warm.input_space_qp` in loops.

    For ``P = 2 H`` and ``F_q = -2 Theta^T Q E``. ``D = L^-1`` is the first-difference matrix:
    row ``i`` of ``D^T X`` is ``X_i - X_{i+1}`` (the last row ``X_last``).
    """
    n = H.shape[0]
    m = ThQE.shape[1]
    P = 2.0 * H
    DTP = np.empty((n, n))
    Fv = np.empty((n, m))
    for i in range(n):
        for j in range(n):
            DTP[i, j] = P[i, j] - P[i + 1, j] if i + 1 < n else P[i, j]
        for j in range(m):
            a = -2.0 * ThQE[i, j]
            Fv[i, j] = a - (-2.0 * ThQE[i + 1, j]) if i + 1 < n else a
    Pv = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            Pv[i, j] = DTP[i, j] - DTP[i, j + 1] if j + 1 < n else DTP[i, j]
    for i in range(n):
        Fv[i, iu] -= DTP[i, 0]
    S = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            S[i, j] = 0.5 * (Pv[i, j] + Pv[j, i])
    return S, Fv


def compiled_condense() -> Callable[..., Any] | None:
    """Return :func:`condense_kernel` compiled by numba, or None without numba.

    No warning then: the numpy condensing runs, as fast as it always was.
    """
    jitted: Callable[..., Any] | None = numba_jit(
        condense_kernel,
        (np.zeros((1, 1)), np.zeros(1), np.ones(1), np.ones(1), np.ones(1), 4, 1, 2, 1))
    return jitted


def compiled_box_data() -> Callable[..., Any] | None:
    """Return :func:`box_data_kernel` compiled by numba, or None without numba."""
    jitted: Callable[..., Any] | None = numba_jit(box_data_kernel,
                                                  (np.ones((2, 2)), np.ones((2, 3)), 1))
    return jitted
