"""Arithmetic in a stated order, where generated C must reproduce Python to the bit.

numpy's ``a @ b`` hands short vectors to BLAS ``ddot``, whose summation order and use of fused
multiply-adds differ between numpy builds and CPUs (a numpy upgrade moved an MRAC command by
1e-14 V, then 1.4e-9 V after 5,000 adaptive steps). A controller whose C twin must equal it
computes such sums here instead: left to right, one rounded multiply and one rounded add per
term, which is what the emitted C does (``t = t + a[i] * b[i]`` compiled with
``-ffp-contract=off``). Both are IEEE-754 double operations in the same order, so they agree
exactly on every platform that rounds doubles to nearest (x86-64 SSE2, AArch64, Cortex-M7 FPv5).
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["dot"]


def dot(a: Sequence[float], b: Sequence[float]) -> float:
    """Return ``sum(a[i] * b[i])`` added left to right from 0.0 (no fused multiply-add)."""
    t = 0.0
    for x, y in zip(a, b, strict=True):
        t += x * y
    return t
