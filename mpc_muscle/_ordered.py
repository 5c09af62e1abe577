"""Arithmetic in a stated order, where generated C must reproduce Python to the bit.

numpy's ``a @ b`` hands short vectors to BLAS ``ddot``, whose summation order and use of fused
multiply-adds differ between numpy builds and CPUs (a numpy upgrade moved an MRAC command by
1e-14 V, then 1.4e-9 V after 5,000 adaptive steps). A controller whose C twin must equal it
computes such sums here instead: left to right, one rounded multiply and one rounded add per
term, which is what the emitted C does (``t = t + a[i] * b[i]`` compiled with
``-ffp-contract=off``). Both are IEEE-754 double operations in the same order, so they agree
exactly on every platform that rounds doubles to nearest (x86-64 SSE2, AArch64, Cortex-M7 FPv5).

The vectorised forms (:func:`affine_rows`, :func:`sum_squares`) keep that order across whole
arrays with numpy's elementwise ``multiply`` and ``add``: each element is one correctly rounded
IEEE operation whatever SIMD width numpy picks (numpy never fuses a multiply into an add), so
the result does not depend on the numpy build, the BLAS or the thread count, as ``X @ M``
(BLAS ``dgemm`` / ``dgemv``, with their own order and fused multiply-adds) and ``einsum`` or
``np.sum`` (pairwise or unrolled sums) do.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import numpy as np
from numpy.typing import NDArray

__all__ = ["affine_rows", "dot", "sum_squares"]

Array = NDArray[np.float64]


def dot(a: Sequence[float], b: Sequence[float]) -> float:
    """Return ``sum(a[i] * b[i])`` added left to right from 0.0 (no fused multiply-add)."""
    t = 0.0
    for x, y in zip(a, b, strict=True):
        t += x * y
    return t


def affine_rows(X: Array, M: Array, c: Array | None = None) -> Array:
    """Return ``X @ M + c`` as ``((X[:, 0] M[0] + X[:, 1] M[1]) + ...) + c``, row by row.

    ``X`` shape ``(n, nx)``, ``M`` ``(nx, K)``, ``c`` ``(K,)`` or None (no offset, not even
    ``+ 0.0``); the result ``(n, K)``. Element ``[r, k]`` is ``x0 * M[0, k]``, then ``+ x_i *
    M[i, k]`` for ``i = 1 .. nx-1`` (each product and each sum rounded once), then ``+ c[k]``:
    the C ``(x0 * m0 + x1 * m1) + c`` compiled with ``-ffp-contract=off``. More rows than
    columns are computed column-major (numpy's inner loops then run along the rows) and
    returned as a transposed view: the same operations on the same elements.
    """
    n, nx = X.shape
    if n > M.shape[1]:
        acc = np.multiply.outer(M[0], X[:, 0])
        for i in range(1, nx):
            acc += np.multiply.outer(M[i], X[:, i])
        if c is not None:
            acc += c[:, None]
        return cast("Array", acc.T)
    acc = X[:, 0:1] * M[0]
    for i in range(1, nx):
        acc += X[:, i:i + 1] * M[i]
    if c is not None:
        acc += c
    return cast("Array", acc)


def sum_squares(e: Array) -> Array:
    """Return ``sum_j e[..., j]^2`` added left to right over the last axis (0.0 if empty).

    ``e[..., 0]^2``, then ``+ e[..., j]^2`` for ``j = 1 .. L-1``, every square and sum rounded
    once: the C ``s = e0 * e0; s = s + e1 * e1; ...``.
    """
    L = e.shape[-1]
    if L == 0:
        return np.zeros(e.shape[:-1])
    sq = e * e
    if L == 1:
        return sq[..., 0]
    acc = sq[..., 0] + sq[..., 1]
    for j in range(2, L):
        acc += sq[..., j]
    return acc
