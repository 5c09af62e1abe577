"""Prediction models of predictive On/Off control (Eq. 5.55-5.58): the three valve modes as maps.

Each mode m in :data:`~.modes.MODE_ORDER` maps the model state (deviation variables, SPEC
section 3) one sample ahead, ``x(k+1) = f_m(x(k))``; the search (:mod:`.search`) needs only the
members of :class:`ModePredictor`:

* :class:`LinearPredictor` -- an ARX model (G4, Eq. 5.55, 5.57) as three affine maps
  ``x' = F_m x + g_m``, with affine tables of all 3^L sequences and, for first-order models, a
  reachable-interval lower bound of the remaining cost (closed form when ``p_S = p_D``).
* :class:`HybridPredictor` -- the ARX + Bouc-Wen hybrid (G4 + Bouc-Wen, Eq. 5.56, 5.58),
  state ``[ARX state, w]``, vectorised over nodes, with an interval-propagation bound
  (:mod:`.predictors_hybrid`, re-exported here).

Keep is ``"hold"`` (``l' = l``, w unchanged, 0 V recorded) or ``"zero-input"`` (u = 0 V).
Displacements in mm, voltages in V.

The state products are written in a stated order, ``x'_i = ((F_i0 x_0 + F_i1 x_1) + ...) +
g_i`` (:func:`~mpc_muscle._ordered.affine_rows`: numpy elementwise operations, not BLAS or
``einsum``), in the one-step maps, the affine tables and the bounds' sums of squares: the
predictions and costs are the same on every numpy build, and the exported C repeats them.
"""

from __future__ import annotations

from typing import Any, Protocol, cast

import numpy as np
from numpy.typing import NDArray

from ..._ordered import affine_rows, sum_squares
from ...dynamics.arx import ARX
from .modes import I_DISCHARGE, I_KEEP, I_SUPPLY, MODE_ORDER
from .predictors_hybrid import HybridPredictor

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
        # the three maps side by side for affine_rows: x' = x @ Fm + gm, Fm[j, m nx + i] =
        # F[m, i, j], so that children(X)[n, m] = F[m] X[n] + g[m] in the stated order
        self._Fm = np.ascontiguousarray(F.transpose(2, 0, 1).reshape(self.nx, 3 * self.nx))
        self._gm = g.ravel().copy()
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
    def reach_form(self) -> tuple[Any, ...] | None:
        """The closed form of the reachable interval (first-order models), or None.

        ``("hold", a, U, L)`` (Keep holds; Supply and Discharge share the pole ``a``, their
        fixed points ``U`` > ``L`` [mm]), ``("affine", a, U, L)`` (all three modes share ``a``)
        or ``("iterate",)`` (increasing maps, iterated); :meth:`reach` evaluates it.
        """
        return self._reach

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
        ``x_end = x @ Ef + e0``, to be evaluated in the stated order
        (:func:`~mpc_muscle._ordered.affine_rows`, as the search and the exported C do). The
        tables themselves are built with the same ordered products (:meth:`children`).
        """
        t = self._tables.get(L)
        if t is not None:
            return t
        nx = self.nx
        M = np.eye(nx)[None]          # (n, nx, nx): x_j = M x0 + v
        v = np.zeros((1, nx))
        Ys, y0s = [], []
        for _ in range(L):
            # F[m] M[n] column by column and F[m] v[n] + g[m], in the order of children
            M = np.stack([affine_rows(M[:, :, k], self._Fm).reshape(-1, 3, nx)
                          for k in range(nx)], axis=-1).reshape(-1, nx, nx)
            v = self.children(v).reshape(-1, nx)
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
        """States after one step with each mode, ``(n, nx) -> (n, 3, nx)``.

        ``x'_i = ((F_i0 x_0 + F_i1 x_1) + ...) + g_i`` in that order, each operation rounded
        once (the exported C's ``child``).
        """
        return affine_rows(X, self._Fm, self._gm).reshape(X.shape[0], 3, self.nx)

    def reach_bound(self, X: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
        """Lower bound of ``sum_j (r_j - l_j)^2`` over every continuation, shape ``(n,)``."""
        return self.reach(X, r)[0]

    def prediction_bound(self, box: NDArray[np.float64], P: int) -> float:
        """Bound of ``|l_j|`` [mm], ``j <= P``: ``b' = max_m (|F_m| b + |g_m|)`` from ``box``."""
        b = np.asarray(box, dtype=float)
        Fa, ga = np.abs(self._Fm), np.abs(self._gm)
        top = float(b[0])
        for _ in range(P):
            b = np.max(affine_rows(b[None, :], Fa, ga).reshape(3, self.nx), axis=0)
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
            return sum_squares(d), None
        _, _a, U, Lw = self._reach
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
        bound = sum_squares(d)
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
        return cast("NDArray[np.float64]", t)

    def _all_codes(self, R: int) -> tuple[int, int, int]:
        """Codes of the constant sequences (Keep, Supply, Discharge) of length R."""
        ones = (3 ** R - 1) // 2
        return (0, ones, 2 * ones)
