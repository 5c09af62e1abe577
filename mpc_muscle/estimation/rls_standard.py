"""The arithmetic of one standard / forgetting RLS update (Eq. 5.20-5.23), numpy and compiled.

:class:`~mpc_muscle.estimation.rls.RLS` splits a sample into two halves around its outlier
test: :func:`innovation` (``P phi``, ``lambda + phi^T P phi`` and the a-priori error) and
:func:`correct` (Eq. 5.22 and 5.20 and the covariance guards, in place). Each exists as numpy
(the reference) and as a numba-compiled loop (``compiled()``, loaded when an estimator is
built): for the 3-4 parameters of the thesis models the numpy calls on tiny arrays cost
~10 us a sample, the loops ~1 us. The tests hold the two together.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._jit import numba_jit

__all__ = ["COVARIANCE_RESET", "OK", "TRACE_RESCALED", "TRACE_RESET", "compiled", "correct",
           "innovation"]

Array = NDArray[np.float64]

#: outcomes of :func:`correct` (RLSInfo statuses "ok", "trace_reset", "trace_rescaled",
#: "covariance_reset")
OK, TRACE_RESET, TRACE_RESCALED, COVARIANCE_RESET = 0, 1, 2, 3
#: trace(P) beyond this is a covariance blow-up (wind-up without excitation): P is reset to P0.
P_BLOWUP = 1e100


def innovation(P: Array, theta: Array, phi: Array, y: float, lam: float,
               Pphi: Array) -> tuple[float, float]:
    """Write ``P phi`` into ``Pphi``; return ``(lambda + phi^T P phi, y - phi^T theta)``."""
    Pphi[:] = P.dot(phi)
    return lam + float(phi.dot(Pphi)), y - float(phi.dot(theta))


def correct(P: Array, theta: Array, Pphi: Array, den: float, eps: float, lam: float,
            inv_lam: float, check_trace: bool, max_trace: float, on_reset: bool,
            P0: Array) -> int:
    """Apply Eq. 5.22 and 5.20 in place (``den > 0``); return the outcome code.

    With forgetting, ``P`` is divided by ``lambda``, then bounded: ``trace(P) > max_trace``
    resets it to ``P0`` (``on_reset``) or rescales it to the bound (``check_trace``); without
    a bound, a trace beyond :data:`P_BLOWUP` resets it.
    """
    theta += Pphi * (eps / den)                                                  # (5.22)
    v = Pphi * (1.0 / math.sqrt(den))
    P -= v[:, None] * v             # exactly symmetric: v_i v_j == v_j v_i       (5.20)
    if lam == 1.0:
        return OK
    P *= inv_lam
    tr = P.trace()
    if check_trace:
        if tr > max_trace:
            if on_reset:
                P[...] = P0
                return TRACE_RESET
            P *= max_trace / tr
            return TRACE_RESCALED
    elif not tr <= P_BLOWUP:
        # max_trace = inf: without excitation P grows like lambda^-k and would overflow
        # (4,071 samples at lambda = 0.84); re-initialise it before it does
        P[...] = P0
        return COVARIANCE_RESET
    return OK


def _innovation_loops(P: Array, theta: Array, phi: Array, y: float, lam: float,
                      Pphi: Array) -> tuple[float, float]:
    n = phi.shape[0]
    den = 0.0
    pt = 0.0
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += P[i, j] * phi[j]
        Pphi[i] = acc
        den += phi[i] * acc
        pt += phi[i] * theta[i]
    return lam + den, y - pt


def _correct_loops(P: Array, theta: Array, Pphi: Array, den: float, eps: float, lam: float,
                   inv_lam: float, check_trace: bool, max_trace: float, on_reset: bool,
                   P0: Array) -> int:
    n = theta.shape[0]
    g = eps / den
    s = 1.0 / math.sqrt(den)
    for i in range(n):
        theta[i] += Pphi[i] * g
    for i in range(n):
        vi = Pphi[i] * s
        for j in range(n):
            P[i, j] -= vi * (Pphi[j] * s)
    if lam == 1.0:
        return OK
    tr = 0.0
    for i in range(n):
        for j in range(n):
            P[i, j] *= inv_lam
        tr += P[i, i]
    if check_trace:
        if tr > max_trace:
            if on_reset:
                P[:, :] = P0
                return TRACE_RESET
            f = max_trace / tr
            for i in range(n):
                for j in range(n):
                    P[i, j] *= f
            return TRACE_RESCALED
    elif not tr <= P_BLOWUP:
        P[:, :] = P0
        return COVARIANCE_RESET
    return OK


def compiled() -> tuple[Callable[..., Any], Callable[..., Any]] | None:
    """Return the compiled ``(innovation, correct)`` (compiled or loaded now), None without numba.

    Same arguments and results as :func:`innovation` and :func:`correct`.
    """
    P, th, w = np.eye(2), np.zeros(2), np.zeros(2)
    inn = numba_jit(_innovation_loops, (P, th, np.ones(2), 1.0, 1.0, w))
    if inn is None:
        return None
    cor = numba_jit(_correct_loops, (P, th, w, 2.0, 0.5, 0.9, 1.0 / 0.9, True, 10.0, False,
                                     np.eye(2)))
    return inn, cor
