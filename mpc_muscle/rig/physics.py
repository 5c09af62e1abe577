"""The virtual rig's substep integration as one kernel on arrays, compiled with numba.

:func:`advance` integrates one sample period (``n_sub`` substeps) of the physics described in
:mod:`mpc_muscle.rig.plant`: it reads and updates the state vector ``s`` (indices ``S_*``) and
reads the constants ``c`` (indices ``C_*``, set by the rig from its parameters, sample period,
valves and load). Written once, it runs two ways:

* interpreted (``physics="python"``): the reference, state kept in Python floats;
* compiled by numba (``physics="compiled"``, the default when numba imports): the same source,
  ``njit(cache=True)`` without fast-math, so the same IEEE operations in the same order
  (tests/test_rig_physics.py holds the two to 1e-9 mm over 10^4 random steps).

Chosen by measurement (``benchmarks/bench_rig.py``, docs/performance.md): the loop is
sequential in time with branches (valve seating, end stops, dead band), so a vectorised form
has nothing to vectorise over for one rig, and CasADi code generation needs a C compiler at run
time and evaluates both sides of every ``if_else``; numba needs no compiler (wheels) and compiles
once per machine (cached). Without numba the interpreted kernel runs, after one warning.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._jit import numba_jit, numba_module

__all__ = ["NC", "NS", "advance", "compiled_advance"]

# state vector s
S_X1, S_X2, S_X1C, S_X2C, S_L, S_V, S_W, S_VF, S_P, S_Y, S_VY, S_NET, S_VOL1, S_VOL2, \
    S_PCMD = range(15)
NS = 15
# constants c
(C_B2, C_NPI, C_TK2, C_L0, C_DT, C_C, C_PS, C_K1, C_K2, C_DPL, C_AV, C_AREG, C_DTA, C_W,
 C_LOADED, C_DTAL, C_WL, C_KHG, C_E2, C_QH, C_G1, C_C0, C_KC, C_KS, C_DAMP, C_LMAX, C_LMIN,
 C_KST, C_CST, C_F0, C_F1, C_INV_WMAX, C_A, C_BETA, C_GAMMA, C_PRESSURE_MODE,
 C_ISO, C_K1V, C_K2V) = range(39)
NC = 39

#: pi / 4 as the rig has always used it (V = pi/4 L d^2); tests hold it to muscle.volume_and_area
_QPI = 0.785398163397448


# C901 / PLR0912 (29 branches): the rig's substep loop, one function run interpreted or
# compiled by numba and tested bit-identical; split, the two would have to stay equal in pieces
def advance(s: NDArray[np.float64], c: NDArray[np.float64],  # noqa: C901, PLR0912
            n_sub: int) -> tuple[float, float]:
    """Integrate ``n_sub`` substeps; update ``s``; return forward volumes PV1, PV2 [mm^3].

    One function on purpose (the rig's hot loop, state in locals); see
    :mod:`mpc_muscle.rig.plant` for the model and units.
    """
    b2, npi, tk2, L0 = float(c[C_B2]), float(c[C_NPI]), float(c[C_TK2]), float(c[C_L0])
    dt, C, ps = float(c[C_DT]), float(c[C_C]), float(c[C_PS])
    K1, K2, dpl = float(c[C_K1]), float(c[C_K2]), float(c[C_DPL])
    # valve orifices in series with their lines (0: the line alone, scaled by the opening)
    K1v, K2v = float(c[C_K1V]), float(c[C_K2V])
    av, areg, dta, W = float(c[C_AV]), float(c[C_AREG]), float(c[C_DTA]), float(c[C_W])
    loaded = c[C_LOADED] > 0.0
    dtaL, WL, khg, e2 = float(c[C_DTAL]), float(c[C_WL]), float(c[C_KHG]), float(c[C_E2])
    qh, g1, c0 = float(c[C_QH]), float(c[C_G1]), float(c[C_C0])
    kc, ks, cdamp = float(c[C_KC]), float(c[C_KS]), float(c[C_DAMP])
    lmax, lmin, kst, cst = float(c[C_LMAX]), float(c[C_LMIN]), float(c[C_KST]), float(c[C_CST])
    f0, f1, inv_wmax = float(c[C_F0]), float(c[C_F1]), float(c[C_INV_WMAX])
    A, beta, gamma = float(c[C_A]), float(c[C_BETA]), float(c[C_GAMMA])
    pressure_mode = c[C_PRESSURE_MODE] > 0.0
    iso = c[C_ISO] > 0.0
    x1, x2, x1c, x2c = float(s[S_X1]), float(s[S_X2]), float(s[S_X1C]), float(s[S_X2C])
    l, v, w, Vf, p = float(s[S_L]), float(s[S_V]), float(s[S_W]), float(s[S_VF]), float(s[S_P])
    y, vy, net, pcmd = float(s[S_Y]), float(s[S_VY]), float(s[S_NET]), float(s[S_PCMD])
    fwd1 = fwd2 = sum1 = sum2 = 0.0
    for _ in range(n_sub):
        # geometry at the start of the substep: muscle.volume_and_area (Eq. 4.12) inlined
        L = L0 - l
        sq = math.sqrt(b2 - L * L)
        di = sq / npi - tk2
        V = _QPI * L * di * di
        S = -_QPI * di * (di - 2.0 * L * L / (npi * sq))
        if pressure_mode:
            p += (pcmd - p) * areg  # ideal regulator; it supplies whatever flow is needed
            Vnew = V + C * p
            dV = Vnew - Vf
            Vf = Vnew
            net += dV
            if dV > 0.0:
                fwd1 += dV
            else:
                fwd2 -= dV
            kh = 0.0
        else:
            x1 += (x1c - x1) * av
            x2 += (x2c - x2) * av
            # a closing valve seats (closes fully) once the lag brings it to 1 % open
            if x1 < 0.01 and x1c == 0.0:
                x1 = 0.0
            if x2 < 0.01 and x2c == 0.0:
                x2 = 0.0
            p = (Vf - V) / C
            gs = 0.0
            q1 = q2 = 0.0
            if x1 > 0.0:
                d = ps - p
                ad = abs(d) + dpl
                r = math.sqrt(ad)
                if K1v > 0.0:  # valve (K1v x1) in series with the supply line (K1)
                    kv = K1v * x1
                    k1 = kv * K1 / math.sqrt(kv * kv + K1 * K1)
                else:
                    k1 = K1 * x1
                q1 = k1 * d / r
                gs = k1 * (0.5 * abs(d) + dpl) / (ad * r)
            if x2 > 0.0:
                ad = abs(p) + dpl
                r = math.sqrt(ad)
                if K2v > 0.0:  # valve (K2v x2) in series with the drain line (K2)
                    kv = K2v * x2
                    k2 = kv * K2 / math.sqrt(kv * kv + K2 * K2)
                else:
                    k2 = K2 * x2
                q2 = k2 * p / r
                gs += k2 * (0.5 * abs(p) + dpl) / (ad * r)
            if gs > 0.0:
                # linearly implicit in p: q(p + dp) ~ q(p) - gs dp, dp = dV / C
                fac = dt / (1.0 + dt * gs / C)
                d1 = q1 * fac
                d2 = q2 * fac
                q = d1 - d2
                Vf += q
                net += q
                sum1 += d1
                sum2 += d2
                if d1 > 0.0:
                    fwd1 += d1
                if d2 > 0.0:
                    fwd2 += d2
                p = (Vf - V) / C
            kh = S * S / C  # hydraulic spring of the closed volume [N/mm]
        if iso:
            continue
        # force balance (upwards = contracting), explicit part
        F = p * S - W - (f0 + f1 * (p if p > 0.0 else 0.0)) * w * inv_wmax
        if l >= 0.0:  # the rubber's restoring force (load.rubber_force inlined)
            F -= kc * l
            k = kh + kc
        else:
            F -= ks * l
            k = kh + ks
        cc = cdamp
        if l > lmax:
            F -= kst * (l - lmax)
            k += kst
            cc += cst
        elif l < lmin:
            F += kst * (lmin - l)
            k += kst
            cc += cst
        if loaded:
            # two DOF, linearly implicit in the hanger's damping (and stiffness if stiff):
            # M dv = dt (F - T' - cc v' - k dt v'), m dv_y = dt (T' - m g), with
            # T' = k_h (l - y) + hc (v' - v_y'); v_y' eliminated (qh, g1, c0)
            T = khg * (l - y)
            r2 = vy + dtaL * (T - WL)
            v = (v + dta * (F - T) + g1 * r2) / (c0 + dta * (cc + dt * k))
            vy = (r2 + e2 * v) * qh
            y += dt * vy
        else:
            # linearly implicit in damping and stiffness: M dv = dt (F - cc v' - k dt v')
            v = (v + dta * F) / (1.0 + dta * (cc + dt * k))
        dl = dt * v
        l += dl
        # Bouc-Wen increment, Wen form n = 1 (dynamics.boucwen.increment)
        w += A * dl - beta * abs(dl) * 1.0 * w - gamma * dl * abs(w)
    if not iso:
        # V(L) where the last substep ended (each substep recomputes p from V at its top)
        L = L0 - l
        sq = math.sqrt(b2 - L * L)
        di = sq / npi - tk2
        V = _QPI * L * di * di
        if pressure_mode:
            Vnew = V + C * p
            dV = Vnew - Vf
            Vf = Vnew
            net += dV
            if dV > 0.0:
                fwd1 += dV
            else:
                fwd2 -= dV
        else:
            p = (Vf - V) / C  # consistent with the new length (V_f unchanged by the motion)
    if pressure_mode:  # the regulator's flow: in when positive, out when negative
        sum1, sum2 = fwd1, fwd2
    s[S_X1], s[S_X2] = x1, x2
    s[S_L], s[S_V], s[S_W], s[S_VF], s[S_P] = l, v, w, Vf, p
    s[S_Y], s[S_VY], s[S_NET] = y, vy, net
    s[S_VOL1] += sum1
    s[S_VOL2] += sum2
    return fwd1, fwd2


_warned = False


def compiled_advance() -> Callable[..., Any] | None:
    """Return :func:`advance` compiled by numba (``None``, after one warning, without numba).

    Compiled at the first call of a process and cached on disk (numba ``cache=True``), so
    later processes load it in milliseconds.
    """
    global _warned
    if numba_module() is None:
        if not _warned:
            _warned = True
            warnings.warn("numba is not available; the virtual rig runs its interpreted "
                          "physics (about 10x slower)", RuntimeWarning, stacklevel=3)
        return None
    # compile (or load from the cache) now, not in a rig's first step: a real-time loop
    # must not pay it in its first period (measured: a 0.28 s overrun)
    c = np.zeros(NC)
    c[C_ISO] = 1.0  # n_sub = 0 and no tail: nothing is computed
    jitted: Callable[..., Any] | None = numba_jit(advance, (np.zeros(NS), c, 0), nogil=True)
    return jitted
