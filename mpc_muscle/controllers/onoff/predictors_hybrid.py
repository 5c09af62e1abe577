"""The Bouc-Wen hybrid as a mode predictor of predictive On/Off control (Eq. 5.56-5.58).

:class:`HybridPredictor` is G4 + Bouc-Wen behind the
:class:`~.predictors.ModePredictor` protocol: state ``[ARX state, w]``, the three modes
vectorised over nodes, an interval-propagation bound of the remaining cost. The ARX product
``A x`` is written in a stated order (:func:`~mpc_muscle._ordered.affine_rows`, no BLAS), the
order of the exported C (:mod:`mpc_muscle.codegen.emitters.onoff_hybrid`). Re-exported by
:mod:`.predictors`. Displacements in mm, voltages in V.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..._ordered import affine_rows
from ...dynamics.boucwen import increment
from ...dynamics.hybrid import HysteresisARX
from .modes import I_DISCHARGE, I_KEEP, I_SUPPLY, MODE_ORDER

__all__ = ["HybridPredictor"]

_K, _S, _D = I_KEEP, I_SUPPLY, I_DISCHARGE


class HybridPredictor:
    """G4 + Bouc-Wen (Eq. 5.56-5.58), vectorised over nodes; state ``[arx state, w]``.

    ``l' = (ARX step of l) + a_1 (1 - alpha) (w - l)`` and ``w' = w + dw(w, l' - l)``
    (Eq. 5.58); Keep ``"hold"`` keeps l and w (``dl = 0``) and records 0 V.

    Parameters
    ----------
    model : HysteresisARX
        Nominal hybrid, input the valve voltage [V], output the displacement [mm].
    keep : {"hold", "zero-input"}
        Prediction of Keep.
    w_max : float, optional
        Bound of the predicted |w| [mm]; default ``model.boucwen.bibo_bound()``.

    Attributes
    ----------
    nx : int
        State dimension ``arx.nx + 1`` (w last) [mm, V].
    """

    #: not affine: no tables, the search steps through :meth:`children`
    affine = False
    #: no closed-form scalar maps
    first_order_maps = None

    def __init__(self, model: HysteresisARX, keep: str, w_max: float | None = None) -> None:
        arx = model.arx
        self.nx = model.nx
        #: bound of |w| [mm], by default the Bouc-Wen model's from w(0) = 0 (its Table 4.1
        #: class, ``BoucWen.bibo_bound``): every predicted w is kept within it (the forward
        #: difference could leave it)
        self.w_max = model.boucwen.bibo_bound() if w_max is None else float(w_max)
        self.hold = keep == "hold"
        self.A = np.asarray(arx.A, dtype=float)
        self._At = np.ascontiguousarray(self.A.T)
        self.B = np.asarray(arx.B, dtype=float)[:, 0]
        self.u = np.array([m.voltage - arx.u_op for m in MODE_ORDER])
        self.c = float(arx.theta[0]) * (1.0 - model.alpha)
        bw = model.boucwen
        self.bw = (bw.A_bw, bw.beta, bw.gamma, bw.n, bw.form)
        self._reach: tuple[float, float, float] | None = None
        a1 = float(arx.theta[0])
        if (arx.na == 1 and arx.nx == 1 and bw.n == 1.0 and bw.form == "wen"
                and a1 >= 0.0):
            # l' = c1 l + c2 w + b u
            self._reach = (a1 * model.alpha, self.c, float(self.B[0]))

    @property
    def bounded(self) -> bool:
        """An interval bound exists (first-order ARX part, ``n = 1``, Wen form, ``a_1 >= 0``)."""
        return self._reach is not None

    def children(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """States after one step with each mode, ``(n, nx) -> (n, 3, nx)``."""
        n = X.shape[0]
        xa = X[:, :-1]
        w = X[:, -1]
        base = affine_rows(xa, self._At)       # (A x)_i in the stated order, no BLAS
        out = np.empty((n, 3, self.nx))
        A_, beta, gamma, nn, form = self.bw
        for i in range(3):
            xn = base + self.B[None, :] * self.u[i]
            if i == _K and self.hold:
                xn[:, 0] = xa[:, 0]
                out[:, i, :-1] = xn
                out[:, i, -1] = w
                continue
            l_next = xn[:, 0] + self.c * (w - xa[:, 0])
            xn[:, 0] = l_next
            out[:, i, :-1] = xn
            out[:, i, -1] = np.clip(w + increment(w, l_next - xa[:, 0], A_, beta, gamma, nn,
                                                  form, np.abs), -self.w_max, self.w_max)
        return out

    def tables(self, L: int) -> None:
        """No affine tables (the hybrid is not affine)."""
        return None

    def prediction_bound(self, box: NDArray[np.float64], P: int) -> float:
        """Bound of ``|l_j|`` [mm], ``j <= P``, from states ``|x| <= box`` (``|w| <= w_max``).

        ``|l'| <= (|A| b)_0 + |B_0| |u| + |c| (w_max + |l|)``, the rest by ``|A| b + |B| |u|``.
        """
        b = np.asarray(box, dtype=float)[:-1]
        Aa, Ba, ua = np.abs(self.A), np.abs(self.B), float(np.max(np.abs(self.u)))
        top = float(b[0])
        for _ in range(P):
            bn = affine_rows(b[None, :], Aa.T)[0] + Ba * ua
            bn[0] += abs(self.c) * (self.w_max + b[0])
            bn[0] = max(bn[0], b[0])          # Keep = hold (conservative otherwise)
            b = bn
            top = max(top, float(b[0]))
        return top

    def reach(self, X: NDArray[np.float64], r: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], None]:
        """:meth:`reach_bound`; it is never attained by a known continuation (None)."""
        return self.reach_bound(X, r), None

    def reach_bound(self, X: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
        """Conservative lower bound by interval propagation of the box ``[l] x [w]``.

        ``l' = c1 l + c2 w + b u`` (c1, c2 >= 0) is monotone in the box; the increment
        ``dl = l' - l`` is affine, extended to contain 0 (Keep); ``w' = w + A dl - beta |dl| w
        - gamma dl |w|`` is bilinear on each sign quadrant of ``(w, dl)``, so its extremes over
        the box are among the 3 x 3 grid of the box corners and the zero crossings. The
        reachable ``(l, w)`` stay in the propagated box, hence the bound is valid (not tight).
        """
        R = r.size
        n = X.shape[0]
        if R == 0 or self._reach is None:
            return np.zeros(n)
        c1, c2, b = self._reach
        A_, beta, gamma = self.bw[0], self.bw[1], self.bw[2]
        bu = b * self.u
        if self.hold:
            bu = bu[[_S, _D]]
        bmin, bmax = float(bu.min()), float(bu.max())
        llo = X[:, 0].copy()
        lhi = llo.copy()
        wlo = X[:, -1].copy()
        whi = wlo.copy()
        total = np.zeros(n)
        c1m = c1 - 1.0
        for j in range(R):
            # displacement increment of Supply / Discharge (or zero-input Keep)
            if c1m >= 0:
                dlo = c1m * llo + c2 * wlo + bmin
                dhi = c1m * lhi + c2 * whi + bmax
            else:
                dlo = c1m * lhi + c2 * wlo + bmin
                dhi = c1m * llo + c2 * whi + bmax
            nlo = c1 * llo + c2 * wlo + bmin
            nhi = c1 * lhi + c2 * whi + bmax
            if self.hold:
                dlo = np.minimum(dlo, 0.0)
                dhi = np.maximum(dhi, 0.0)
                nlo = np.minimum(nlo, llo)
                nhi = np.maximum(nhi, lhi)
            W = np.stack([wlo, np.clip(0.0, wlo, whi), whi], 1)[:, :, None]
            Dl = np.stack([dlo, np.clip(0.0, dlo, dhi), dhi], 1)[:, None, :]
            Fw = W + A_ * Dl - beta * np.abs(Dl) * W - gamma * Dl * np.abs(W)
            Fw = Fw.reshape(n, 9)
            wlo = np.clip(Fw.min(1), -self.w_max, self.w_max)    # as children: w clipped
            whi = np.clip(Fw.max(1), -self.w_max, self.w_max)
            llo, lhi = nlo, nhi
            d = np.maximum(r[j] - lhi, 0.0) + np.maximum(llo - r[j], 0.0)
            total += d * d
        return total
