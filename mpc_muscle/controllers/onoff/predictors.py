"""Prediction models of predictive On/Off control (Eq. 5.55-5.58): the three valve modes as maps.

Each mode m in :data:`~.modes.MODE_ORDER` maps the model state (deviation variables, SPEC
section 3) one sample ahead, ``x(k+1) = f_m(x(k))``; the search (:mod:`.search`) needs only the
members of :class:`ModePredictor`:

* :class:`LinearPredictor` -- an ARX model (G4, Eq. 5.55, 5.57) as three affine maps
  ``x' = F_m x + g_m``, with affine tables of all 3^L sequences and, for first-order models, a
  reachable-interval lower bound of the remaining cost (closed form when ``p_S = p_D``).
* :class:`HybridPredictor` -- the ARX + Bouc-Wen hybrid (G4 + Bouc-Wen, Eq. 5.56, 5.58),
  state ``[ARX state, w]``, vectorised over nodes, with an interval-propagation bound.

Keep is ``"hold"`` (``l' = l``, w unchanged, 0 V recorded) or ``"zero-input"`` (u = 0 V).
Displacements in mm, voltages in V.
"""

from __future__ import annotations

from typing import Any, Protocol, cast

import numpy as np
from numpy.typing import NDArray

from ...dynamics.arx import ARX
from ...dynamics.boucwen import increment
from ...dynamics.hybrid import HysteresisARX
from .modes import I_DISCHARGE, I_KEEP, I_SUPPLY, MODE_ORDER

__all__ = ["HybridPredictor", "LinearPredictor", "ModePredictor"]

_K, _S, _D = I_KEEP, I_SUPPLY, I_DISCHARGE


class ModePredictor(Protocol):
    """What the sequence search and :class:`~.predictive.PredictiveOnOff` use of a model.

    States are rows ``X (n, nx)`` of deviation states (first entry ``l - y_op`` [mm]); ``r``
    is the remaining reference in deviations [mm], shape ``(R,)``.
    """

    @property
    def nx(self) -> int:
        """State dimension."""
        ...

    @property
    def affine(self) -> bool:
        """Every mode is an affine map of the state: :meth:`tables` returns tables."""
        ...

    @property
    def bounded(self) -> bool:
        """:meth:`reach_bound` can be positive (there is a pruning bound); else it is 0."""
        ...

    @property
    def first_order_maps(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """``(p, q)``, shape ``(3,)`` each, of ``l' = p_m l + q_m``, or None.

        For a first-order affine model (mode order :data:`~.modes.MODE_ORDER`), else None.
        """
        ...

    def tables(self, L: int) -> tuple[NDArray[np.float64], ...] | None:
        """Return the affine prediction of all 3^L sequences of length L, or None.

        See :meth:`LinearPredictor.tables`; None when the model is not affine.
        """
        ...

    def children(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """States after one step with each mode, ``(n, nx) -> (n, 3, nx)``."""
        ...

    def reach(self, X: NDArray[np.float64], r: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.int64] | None]:
        """Return a lower bound of the remaining cost ``(n,)`` [mm^2] and its attainers.

        The second item is the code of a continuation attaining the bound per node (``-1``: not
        attained), or None (see :meth:`LinearPredictor.reach`).
        """
        ...

    def reach_bound(self, X: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
        """Lower bound of ``sum_j (r_j - l_j)^2`` over every continuation, shape ``(n,)``."""
        ...

    def prediction_bound(self, box: NDArray[np.float64], P: int) -> float:
        """Bound of ``|l_j|`` [mm], ``j <= P``, over all sequences from states ``|x| <= box``."""
        ...


class LinearPredictor:
    """ARX model with the three modes as affine maps ``x' = F_m x + g_m`` (deviation state).

    Keep ``"hold"``: ``l' = l`` (the rest of the state shifts, the input history records 0 V);
    ``"zero-input"``: the ARX step with u = 0 V.

    Parameters
    ----------
    arx : ARX
        Nominal model, input the valve voltage [V], output the displacement [mm].
    keep : {"hold", "zero-input"}
        Prediction of Keep.

    Attributes
    ----------
    nx : int
        State dimension ``na + nk + nb - 2`` (the ARX form of SPEC section 3).
    F : ndarray, shape ``(3, nx, nx)``, read-only
        Transition matrix of each mode (mode order :data:`~.modes.MODE_ORDER`).
    g : ndarray, shape ``(3, nx)``, read-only
        Offset of each mode [mm, V]: ``B (u_m - u_op)``.
    """

    #: every mode is affine: :meth:`tables` gives the affine tables
    affine = True

    def __init__(self, arx: ARX, keep: str) -> None:
        self.nx = arx.nx
        A = np.asarray(arx.A, dtype=float)
        B = np.asarray(arx.B, dtype=float)[:, 0]
        F = np.empty((3, self.nx, self.nx))
        g = np.empty((3, self.nx))
        for i, mode in enumerate(MODE_ORDER):
            F[i] = A
            g[i] = B * (mode.voltage - arx.u_op)
        if keep == "hold":
            F[_K, 0, :] = 0.0
            F[_K, 0, 0] = 1.0
            g[_K, 0] = 0.0
        F.setflags(write=False)
        g.setflags(write=False)
        self._F, self._g = F, g
        self._tables: dict[int, tuple[NDArray[np.float64], ...]] = {}
        self._cache: dict[Any, Any] = {}
        # closed-form reachable interval (first-order models, see reach)
        self._reach: tuple[Any, ...] | None = None
        self._maps: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        if self.nx == 1:
            p = F[:, 0, 0]
            q = g[:, 0]
            self._p, self._q = p, q
            self._maps = (p, q)
            a = float(p[_S])
            if 0.0 < a < 1.0 and p[_D] == a:
                if keep == "hold":
                    self._reach = ("hold", a, q[_S] / (1 - a), q[_D] / (1 - a))
                elif p[_K] == a:
                    self._reach = ("affine", a, q.max() / (1 - a), q.min() / (1 - a))
            if self._reach is None and np.all(p >= 0.0):
                self._reach = ("iterate",)

    @property
    def F(self) -> NDArray[np.float64]:
        """Transition matrices of the modes, shape ``(3, nx, nx)`` (read-only)."""
        return self._F

    @property
    def g(self) -> NDArray[np.float64]:
        """Offsets of the modes, shape ``(3, nx)`` [mm, V] (read-only)."""
        return self._g

    @property
    def bounded(self) -> bool:
        """A reachable-interval bound exists (first-order models with increasing maps)."""
        return self._reach is not None

    @property
    def first_order_maps(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """``(p, q)``, shape ``(3,)`` each (read-only), of ``l' = p_m l + q_m``, or None.

        The maps exist when ``nx == 1``, else None.
        """
        return self._maps

    def tables(self, L: int) -> tuple[NDArray[np.float64], ...]:
        """Affine prediction of all 3^L sequences of length L from a state x.

        Returns ``Yf (nx, N L)``, ``y0 (N L,)``, ``Ef (nx, N nx)``, ``e0 (N nx,)`` with
        ``lhat = x @ Yf + y0`` (outputs 1..L of each sequence, lexicographic order) and
        ``x_end = x @ Ef + e0``.
        """
        t = self._tables.get(L)
        if t is not None:
            return t
        nx = self.nx
        M = np.eye(nx)[None]          # (n, nx, nx): x_j = M x0 + v
        v = np.zeros((1, nx))
        Ys, y0s = [], []
        for _ in range(L):
            M = np.einsum("mij,njk->nmik", self._F, M).reshape(-1, nx, nx)
            v = (np.einsum("mij,nj->nmi", self._F, v) + self._g[None]).reshape(-1, nx)
            Ys.append(M[:, 0, :])
            y0s.append(v[:, 0])
        N = 3 ** L
        Y = np.empty((N, L, nx))
        y0 = np.empty((N, L))
        for j in range(L):
            rep = 3 ** (L - 1 - j)     # a level-j node is the prefix of `rep` sequences
            Y[:, j, :] = np.repeat(Ys[j], rep, axis=0)
            y0[:, j] = np.repeat(y0s[j], rep)
        Yf = np.ascontiguousarray(Y.reshape(N * L, nx).T)
        # x_end(n) = M[n] @ x, i.e. (x @ Ef)[n nx + j] = sum_i x_i M[n, j, i]: Ef[i, n nx + j]
        # = M[n, j, i], the rows of every M[n] stacked and transposed (not M transposed)
        Ef = np.ascontiguousarray(M.reshape(N * nx, nx).T)
        t = (Yf, y0.ravel(), Ef, v.ravel())
        self._tables[L] = t
        return t

    def children(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """States after one step with each mode, ``(n, nx) -> (n, 3, nx)``."""
        if self.nx == 1:
            return (X * self._p[None, :] + self._q[None, :])[:, :, None]
        return np.einsum("mij,nj->nmi", self._F, X) + self._g[None]

    def reach_bound(self, X: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
        """Lower bound of ``sum_j (r_j - l_j)^2`` over every continuation, shape ``(n,)``."""
        return self.reach(X, r)[0]

    def prediction_bound(self, box: NDArray[np.float64], P: int) -> float:
        """Bound of ``|l_j|`` [mm], ``j <= P``: ``b' = max_m (|F_m| b + |g_m|)`` from ``box``."""
        b = np.asarray(box, dtype=float)
        Fa, ga = np.abs(self._F), np.abs(self._g)
        top = float(b[0])
        for _ in range(P):
            b = np.max(np.einsum("mij,j->mi", Fa, b) + ga, axis=0)
            top = max(top, float(b[0]))
        return top

    def reach(self, X: NDArray[np.float64], r: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.int64] | None]:
        """Reachable-interval bound of the remaining cost, and the nodes where it is attained.

        For a first-order model whose three maps are increasing, the displacements reachable
        after j more steps lie in ``[m^j(l), M^j(l)]`` with ``M = max_m``, ``m = min_m`` of the
        maps (a composition of increasing maps is maximised by the pointwise-largest map at
        every step); the bound is the squared distance of each r_j from that interval. With
        ``p_S = p_D = a`` in (0, 1) it is closed form: for Keep = hold
        ``M^j(l) = U + a^j min(l - U, 0) + max(l - U, 0)``, U the Supply fixed point (and the
        mirror image below, with the Discharge fixed point). Other models get the bound 0.

        Returns
        -------
        bound : ndarray, shape ``(n,)``
            Lower bound [mm^2].
        completion : ndarray of int, shape ``(n,)``, or None
            Code of the continuation that attains the bound, ``-1`` where it is not attained.
            It is attained when every remaining r_j lies above ``M^j(l)`` (all r_j below
            ``m^j(l)``): then the upper (lower) envelope trajectory, e.g. Supply at every step
            below U, minimises every term at once.
        """
        R = r.size
        n = X.shape[0]
        if R == 0 or self._reach is None:
            return np.zeros(n), None
        l = X[:, 0]
        kind = self._reach[0]
        if kind == "iterate":
            hi = l.copy()
            lo = l.copy()
            his, los = [], []
            p, q = self._p, self._q
            for _ in range(R):
                hi = np.max(np.outer(hi, p) + q, axis=1)
                lo = np.min(np.outer(lo, p) + q, axis=1)
                his.append(hi)
                los.append(lo)
            Hi, Lo = np.stack(his, 1), np.stack(los, 1)
            dh = r - Hi
            dlo = Lo - r
            d = np.maximum(dh, 0.0) + np.maximum(dlo, 0.0)
            return np.einsum("ij,ij->i", d, d), None
        _, a, U, Lw = self._reach
        if n == 1:
            return self._reach_one(float(l[0]), r)
        apow = self._apow(R)
        du = (l - U)[:, None]
        dl = (l - Lw)[:, None]
        if kind == "hold":
            Hi = U + apow * np.minimum(du, 0.0) + np.maximum(du, 0.0)
            Lo = Lw + apow * np.maximum(dl, 0.0) + np.minimum(dl, 0.0)
        else:
            Hi = U + apow * du
            Lo = Lw + apow * dl
        dh = r - Hi
        dlo = Lo - r
        d = np.maximum(dh, 0.0) + np.maximum(dlo, 0.0)
        bound = np.einsum("ij,ij->i", d, d)
        up = dh.min(1) >= 0.0
        down = dlo.min(1) >= 0.0
        if not (up.any() or down.any()):
            return bound, None
        comp = np.full(n, -1, dtype=np.int64)
        allc = self._all_codes(R)
        if kind == "hold":
            # below U Supply raises l; at or above U Keep (identity) is the largest map
            comp[up] = np.where(l[up] < U, allc[_S], allc[_K])
            comp[down] = np.where(l[down] > Lw, allc[_D], allc[_K])
        else:
            comp[up] = allc[int(np.argmax(self._q))]
            comp[down] = allc[int(np.argmin(self._q))]
        return bound, comp

    def _reach_one(self, l: float, r: NDArray[np.float64]
                   ) -> tuple[NDArray[np.float64], NDArray[np.int64] | None]:
        """:meth:`reach` for a single node, in scalar arithmetic (same formulas)."""
        kind, a, U, Lw = cast("tuple[Any, ...]", self._reach)
        du, dl = l - U, l - Lw
        if kind == "hold":
            hu, hc = min(du, 0.0), U + max(du, 0.0)
            lu, lc = max(dl, 0.0), Lw + min(dl, 0.0)
        else:
            hu, hc, lu, lc = du, U, dl, Lw
        up = down = True
        total = 0.0
        aj = 1.0
        for rj in r.tolist():
            aj *= a
            dh = rj - (hc + aj * hu)
            dlo = (lc + aj * lu) - rj
            if dh > 0.0:
                total += dh * dh
                down = False
            elif dlo > 0.0:
                total += dlo * dlo
                up = False
            else:
                up = down = False
        if not (up or down):
            return np.array([total]), None
        allc = self._all_codes(r.size)
        if kind == "hold":
            c = (allc[_S] if l < U else allc[_K]) if up else (allc[_D] if l > Lw else allc[_K])
        else:
            c = allc[int(np.argmax(self._q))] if up else allc[int(np.argmin(self._q))]
        return np.array([total]), np.array([c], dtype=np.int64)

    def _apow(self, R: int) -> NDArray[np.float64]:
        t = self._cache.get(("apow", R))
        if t is None:
            t = cast("tuple[Any, ...]", self._reach)[1] ** np.arange(1, R + 1)
            self._cache[("apow", R)] = t
        return t

    def _all_codes(self, R: int) -> tuple[int, int, int]:
        """Codes of the constant sequences (Keep, Supply, Discharge) of length R."""
        ones = (3 ** R - 1) // 2
        return (0, ones, 2 * ones)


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
        base = xa @ self.A.T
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
            bn = Aa @ b + Ba * ua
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
