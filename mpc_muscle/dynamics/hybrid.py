"""Hysteresis-ARX hybrid model (Eq. 4.19-4.26, 5.56).

The lag-1 output term of the ARX model is replaced by a mix of the elastic displacement and the
Bouc-Wen hysteretic variable::

    l(k) = a_1 {alpha l(k-1) + (1 - alpha) w(k-1)} + a_2 l(k-2) + .. + b_1 u(k-nk) + ..
    w(k) = w(k-1) + A dl - beta |dl| |w(k-1)|^(n-1) w(k-1) - gamma dl |w(k-1)|^n,
    dl = l(k) - l(k-1)

The printed Eq. 4.25 subtracts phi_hys while Eq. 4.26 defines it with a minus sign; the
consistent reading (Eq. 4.18) is that the term is added, as above (SPEC section 3).
``alpha = 1`` reproduces the plain ARX exactly.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_array, finite_float, same_Ts
from .arx import ARX
from .boucwen import BoucWen, increment
from .discrete import DiscreteModel


class HysteresisARX(DiscreteModel):
    """ARX model with Bouc-Wen hysteresis in its lag-1 term (Eq. 4.25, 5.56).

    Parameters
    ----------
    arx : ARX
        Nominal linear model (``y_op``, ``u_op`` apply: the hysteresis acts on deviations).
    boucwen : BoucWen
        Hysteresis; its ``Ts`` (if set) must equal ``arx.Ts``.
    alpha : float
        Weight of the elastic term, ``0 <= alpha <= 1`` (1: no hysteresis).

    Notes
    -----
    State ``x(k) = [arx state (l(k) .. l(k-na+1), past inputs), w(k)]`` in deviations from the
    operating point; ``nx = arx.nx + 1``. The CasADi parameter vector is
    ``p = [theta, alpha, A, beta, gamma, n]``.
    """

    Ts: float

    def __init__(self, arx: ARX, boucwen: BoucWen, alpha: float = 1.0, *,
                 name: str = "hysteresis_arx") -> None:
        if not isinstance(arx, ARX):
            raise ValueError(f"arx must be an ARX model, got {type(arx).__name__}")
        if not isinstance(boucwen, BoucWen):
            raise ValueError(f"boucwen must be a BoucWen model, got {type(boucwen).__name__}")
        if boucwen.Ts is not None:
            same_Ts("arx", arx.Ts, "boucwen", boucwen.Ts)
        self.arx = arx
        self.boucwen = boucwen
        self.alpha = finite_float("alpha", alpha, "-", lo=0.0, hi=1.0)
        self.Ts = arx.Ts
        self.name = name
        self.nx = arx.nx + 1
        self.nu = 1
        self.y_op = arx.y_op
        self.u_op = arx.u_op
        self._a1 = float(arx.theta[0])

    # convenient pass-throughs so a hybrid can stand where an ARX is read
    @property
    def na(self) -> int:
        """Number of AR coefficients of the linear part, ``arx.na``."""
        return self.arx.na

    @property
    def nb(self) -> int:
        """Number of input coefficients of the linear part, ``arx.nb``."""
        return self.arx.nb

    @property
    def nk(self) -> int:
        """Input delay of the linear part in samples, ``arx.nk``."""
        return self.arx.nk

    @property
    def theta(self) -> NDArray[np.float64]:
        """ARX parameters ``[a_1 .. a_na, b_1 .. b_nb]`` of the linear part, ``(na + nb,)``."""
        return self.arx.theta

    @property
    def is_stable(self) -> bool:
        """Stability of the linear part (the hysteresis is BIBO for class I)."""
        return self.arx.is_stable

    def small_signal_arx(self) -> ARX:
        """Return the linearisation about ``w = l`` at rest as an ARX model.

        There ``dw = A dl``, so the lag-1 coefficient becomes ``a_1 (alpha + (1 - alpha) A)``
        (valid while ``|w|`` is far below its Bouc-Wen bound).

        Its poles tell whether small excursions grow: e.g. Table 5.3 with G4 gives
        0.9276 (0.98 + 0.02 * 10) = 1.095 > 1, an unstable free run.
        """
        th = self.arx.theta.copy()
        th[0] = self._a1 * (self.alpha + (1.0 - self.alpha) * self.boucwen.A_bw)
        return self.arx.with_theta(th)

    @property
    def params(self) -> NDArray[np.float64]:
        """Parameter vector ``p = [theta, alpha, A, beta, gamma, n]``, shape ``(na + nb + 5,)``."""
        bw = self.boucwen
        return np.concatenate([self.arx.theta, [self.alpha, bw.A_bw, bw.beta, bw.gamma, bw.n]])

    def step_expression(self, x: ca.SX, u: ca.SX, p: ca.SX) -> ca.SX:
        """Return the symbolic step ``x(k+1)`` (Eq. 4.25, 5.56, deviations), shape ``(nx, 1)``.

        ``x = [arx state, w]`` ``(nx, 1)``, ``u`` ``(1, 1)``, ``p`` ``(na + nb + 5, 1)`` as
        :attr:`params`.
        """
        nth = self.arx.na + self.arx.nb
        xa = x[: self.arx.nx]
        w = x[self.arx.nx]
        alpha, A, beta, gamma = p[nth], p[nth + 1], p[nth + 2], p[nth + 3]
        n = self.boucwen.n if self.boucwen.n == 1.0 else p[nth + 4]
        xn = self.arx.step_expression(xa, u, p[:nth])
        l_next = xn[0] + p[0] * (1 - alpha) * (w - xa[0])
        w_next = w + increment(w, l_next - xa[0], A, beta, gamma, n, self.boucwen.form, ca.fabs)
        rest = [xn[i] for i in range(1, self.arx.nx)]
        return ca.vertcat(l_next, *rest, w_next)

    def step_numpy(self, x: NDArray[np.float64], u: Any) -> NDArray[np.float64]:
        """Return ``x(k+1)`` for ``x(k) = [arx state, w(k)]`` and ``u(k)`` (deviations).

        ``x`` shape ``(nx,)``, ``u`` a scalar [input unit]; the result has shape ``(nx,)``.
        """
        xa = x[:-1]
        w = float(x[-1])
        xn = self.arx.step_numpy(xa, u)
        # a_1 {alpha l + (1 - alpha) w} = a_1 l + a_1 (1 - alpha)(w - l): zero correction at alpha=1
        l_next = xn[0] + self._a1 * (1.0 - self.alpha) * (w - float(xa[0]))
        xn[0] = l_next
        w_next = w + self.boucwen.increment(w, l_next - float(xa[0]))
        return np.concatenate([xn, [w_next]])

    def simulate(self, u: ArrayLike, y0: float | None = None, w0: float = 0.0,
                 return_w: bool = False) -> Any:
        """Free-run simulation from rest.

        Parameters
        ----------
        u : array_like, shape ``(N,)``
            Input u(0) .. u(N-1) [input unit, e.g. MPa for G1, V for G4].
        y0 : float, optional
            Initial displacement [mm] (at rest: past outputs equal y0, past inputs ``u_op``).
        w0 : float
            Initial hysteretic variable w(0) [mm] (deviation).
        return_w : bool
            Also return w(0) .. w(N-1).

        Returns
        -------
        y : ndarray, shape ``(N,)``
            Displacement l(0) .. l(N-1) [mm]; also ``w`` when ``return_w``.
        """
        U = finite_array("u", u) - self.u_op
        N = U.size
        y_start = self.y_op if y0 is None else finite_float("y0", y0, "mm")
        w = finite_float("w0", w0, "mm")
        arx = self.arx
        na, nb, nk = arx.na, arx.nb, arx.nk
        a = [float(v) for v in arx.theta[:na]]
        b = [float(v) for v in arx.theta[na:]]
        a1 = a[0]
        c = a1 * (1.0 - self.alpha)
        bw = self.boucwen
        A, beta, gamma, n, form = bw.A_bw, bw.beta, bw.gamma, bw.n, bw.form
        yd = [y_start - self.y_op] * na  # newest first: l(k), l(k-1), ...
        y = np.empty(N)
        ws = np.empty(N)
        ul = U.tolist()
        for k in range(N):
            y[k] = yd[0]
            ws[k] = w
            # l(k+1) = sum a_i l(k+1-i) + sum b_j u(k+2-nk-j) + c (w(k) - l(k))
            acc = c * (w - yd[0])
            for i in range(na):
                acc += a[i] * yd[i]
            for j in range(1, nb + 1):
                idx = k + 1 - nk - j + 1
                if idx >= 0:
                    acc += b[j - 1] * ul[idx]
            w += increment(w, acc - yd[0], A, beta, gamma, n, form)
            yd.insert(0, acc)
            yd.pop()
        y += self.y_op
        return (y, ws) if return_w else y

    def __repr__(self) -> str:
        return f"HysteresisARX({self.arx!r}, {self.boucwen!r}, alpha={self.alpha:g})"
