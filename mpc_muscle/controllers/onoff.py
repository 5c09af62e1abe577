"""On/Off valve control (section 5.8): conventional relays and predictive On/Off control.

The valve pair has three modes (Table 5.5, :class:`~mpc_muscle.valve_mode.ValveMode`): Supply
(+10 V), Discharge (-10 V) and Keep (both valves closed). Displacements are in mm, times in s.

* :class:`RelayOnOff` -- relay around the reference with lower / upper thresholds: two-state
  (Supply below the lower threshold, Discharge above the upper one, previous mode in between) or
  three-state (Keep inside the band).
* :class:`PredictiveOnOff` -- Eq. 5.55-5.59: predict the displacement with a nominal model (G4 or
  G4 + Bouc-Wen) for all 3^P mode sequences and apply the first mode of the sequence minimising
  ``J = sum_{i=1..P} (r(k+i) - lhat(k+i))^2`` (+ optional penalties), either by vectorised
  enumeration or by an exact branch-and-bound.
* :func:`supply_time`, :func:`switches` -- the Table 5.4 metrics of a mode sequence.

Tie-breaking (both methods): among sequences of equal computed cost the one that comes first in
lexicographic order with the mode order ``KEEP < SUPPLY < DISCHARGE`` (first step most
significant) is chosen, i.e. Keep is preferred. The two methods compute the cost along different
(equally exact) arithmetic paths, so sequences whose costs differ only by rounding (~1e-15
relative) may be resolved differently; the optimal cost agrees to rounding.
"""

from __future__ import annotations

import math
import time
from typing import Any, Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_float, positive_int
from ..dynamics.arx import ARX
from ..dynamics.boucwen import increment
from ..dynamics.hybrid import HysteresisARX
from ..estimation.outliers import InnovationGate
from ..valve_mode import ValveMode
from .base import Controller, StepInfo, measurement_value, reference_preview

__all__ = ["MODE_ORDER", "PredictiveOnOff", "RelayOnOff", "ValveMode", "supply_time",
           "switches"]

#: Fixed mode order used to index sequences and to break ties (lexicographic, Keep first).
MODE_ORDER: tuple[ValveMode, ValveMode, ValveMode] = (ValveMode.KEEP, ValveMode.SUPPLY,
                                                      ValveMode.DISCHARGE)
_K, _S, _D = 0, 1, 2
KEEP_MODELS = ("hold", "zero-input")
METHODS = ("auto", "enumerate", "bnb")
#: Largest horizon per method for a first-order linear model, whose reachable-interval bound is
#: exact (3^13 = 1.6 million sequences per step for the enumeration, ~4 ms; the bound keeps
#: branch-and-bound at a few thousand nodes up to P = 16).
MAX_HORIZON = {"enumerate": 13, "bnb": 16, "auto": 16}
#: Largest horizon of any method for models whose bound is weak or absent (ARX with more than
#: one state: 13; the Bouc-Wen hybrid: 12): their worst case is the full tree of 3^P sequences,
#: measured 74 ms (G3, P = 13) and 29 ms / +25 MB (G4 + Bouc-Wen, P = 12) per step, against
#: 0.86 s and 512 MB at P = 16 for the hybrid.
MAX_HORIZON_LINEAR = 13
MAX_HORIZON_HYBRID = 12
#: ``method="auto"``: horizons up to this use the enumeration (faster while tracking) ...
AUTO_ENUMERATE_UP_TO = 7
#: ... and from this on branch-and-bound always; in between (first-order models) branch-and-bound
#: only when the reference is out of reach at the root (then it resolves in one node).
AUTO_BNB_FROM = 11
#: Levels per vectorised block in the branch-and-bound.
_BLOCK = 4
#: Relative slack of the pruning test, so that rounding in the bound never prunes the optimum.
_PRUNE_RTOL = 1e-10


# -- metrics -----------------------------------------------------------------------------------
def supply_time(modes: Iterable[Any], Ts: float) -> float:
    """Total Supply ("On") time of a mode sequence [s] (Table 5.4).

    Parameters
    ----------
    modes : iterable of ValveMode (or mode names / +10, -10, 0 V), shape ``(N,)``
        Mode applied in each sample interval.
    Ts : float
        Sampling period [s].
    """
    Ts = finite_float("Ts", Ts, "s", lo=0.0, lo_open=True)
    return Ts * sum(1 for m in modes if ValveMode.coerce(m) is ValveMode.SUPPLY)


def switches(modes: Iterable[Any], initial: Any = None) -> int:
    """Number of valve switchings (changes of mode between consecutive samples).

    Parameters
    ----------
    modes : iterable of ValveMode (or mode names / +10, -10, 0 V), shape ``(N,)``
    initial : ValveMode, optional
        Mode before the first sample; a change from it counts as a switch (default: not counted).
    """
    prev = None if initial is None else ValveMode.coerce(initial)
    n = 0
    for m in modes:
        mode = ValveMode.coerce(m)
        if prev is not None and mode is not prev:
            n += 1
        prev = mode
    return n


# -- conventional relays -----------------------------------------------------------------------
class RelayOnOff(Controller):
    """Conventional On/Off relay around the reference (section 5.8).

    With ``e = r(k+1) - l(k)`` [mm] and ``band = (below, above)``:

    * two-state (default): Supply when ``l < r - below``, Discharge when ``l > r + above``, else
      the previous mode (hysteresis between the lower and upper thresholds; at the first step
      inside the band: Supply if ``e >= 0`` else Discharge);
    * ``three_state=True``: Supply below, Discharge above, Keep inside the band.

    Parameters
    ----------
    band : float or (float, float)
        Half-width of the band [mm] (``>= 0``), or ``(below, above)`` distances of the lower and
        upper thresholds from the reference [mm].
    three_state : bool
        Keep inside the band instead of the previous mode.
    Ts : float
        Sampling period [s] (for logging only).

    ``step(y, r)`` returns a :class:`ValveMode`; a non-finite measurement returns ``KEEP`` (safe
    state) and is flagged in :attr:`info`.
    """

    def __init__(self, band: float | tuple[float, float] = 1.0, *, three_state: bool = False,
                 Ts: float = 0.1) -> None:
        super().__init__()
        if isinstance(band, (tuple, list)):
            if len(band) != 2:
                raise ValueError(f"band must be a number or (below, above) [mm], got {band!r}")
            below, above = band
        else:
            below = above = band
        self.below = finite_float("band", below, "mm", lo=0.0)
        self.above = finite_float("band", above, "mm", lo=0.0)
        self.three_state = bool(three_state)
        self.Ts = finite_float("Ts", Ts, "s", lo=0.0, lo_open=True)
        self.reset()

    def reset(self) -> None:
        self._prev: ValveMode | None = None
        self.info = StepInfo()

    def step(self, y: float, r: ArrayLike | float) -> ValveMode:
        """Mode applied from k to k+1 given l(k) [mm] and the preview r(k+1 ..) [mm]."""
        ref = float(reference_preview(r, 1)[0])
        yv = measurement_value(y)
        if not math.isfinite(yv):
            self._prev = ValveMode.KEEP
            self.info = StepInfo(status="bad_measurement", fallback=True,
                                 extra={"mode": ValveMode.KEEP})
            return ValveMode.KEEP
        l = yv
        if l < ref - self.below:
            mode = ValveMode.SUPPLY
        elif l > ref + self.above:
            mode = ValveMode.DISCHARGE
        elif self.three_state:
            mode = ValveMode.KEEP
        elif self._prev in (ValveMode.SUPPLY, ValveMode.DISCHARGE):
            mode = self._prev
        else:
            mode = ValveMode.SUPPLY if ref - l >= 0 else ValveMode.DISCHARGE
        self._prev = mode
        self.info = StepInfo(status="ok", extra={"mode": mode, "error": ref - l})
        return mode


# -- prediction models -------------------------------------------------------------------------
class _LinearPredictor:
    """ARX model with the three modes as affine maps ``x' = F_m x + g_m`` (deviation state).

    Keep ``"hold"``: ``l' = l`` (the rest of the state shifts, the input history records 0 V);
    ``"zero-input"``: the ARX step with u = 0 V.
    """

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
        self.F, self.g = F, g
        self._tables: dict[int, tuple[NDArray[np.float64], ...]] = {}
        self._cache: dict[Any, Any] = {}
        # closed-form reachable interval (first-order models, see _reach_bound)
        self._reach = None
        if self.nx == 1:
            p = F[:, 0, 0]
            q = g[:, 0]
            self._p, self._q = p, q
            a = float(p[_S])
            if 0.0 < a < 1.0 and p[_D] == a:
                if keep == "hold":
                    self._reach = ("hold", a, q[_S] / (1 - a), q[_D] / (1 - a))
                elif p[_K] == a:
                    self._reach = ("affine", a, q.max() / (1 - a), q.min() / (1 - a))
            if self._reach is None and np.all(p >= 0.0):
                self._reach = ("iterate",)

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
            M = np.einsum("mij,njk->nmik", self.F, M).reshape(-1, nx, nx)
            v = (np.einsum("mij,nj->nmi", self.F, v) + self.g[None]).reshape(-1, nx)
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
        return np.einsum("mij,nj->nmi", self.F, X) + self.g[None]

    def reach_bound(self, X: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
        """Lower bound of ``sum_j (r_j - l_j)^2`` over every continuation, shape ``(n,)``."""
        return self.reach(X, r)[0]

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
        kind, a, U, Lw = self._reach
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
            t = self._reach[1] ** np.arange(1, R + 1)
            self._cache[("apow", R)] = t
        return t

    def _all_codes(self, R: int) -> tuple[int, int, int]:
        """Codes of the constant sequences (Keep, Supply, Discharge) of length R."""
        ones = (3 ** R - 1) // 2
        return (0, ones, 2 * ones)


class _HybridPredictor:
    """G4 + Bouc-Wen (Eq. 5.56-5.58), vectorised over nodes; state ``[arx state, w]``."""

    def __init__(self, model: HysteresisARX, keep: str) -> None:
        arx = model.arx
        self.nx = model.nx
        self.hold = keep == "hold"
        self.A = np.asarray(arx.A, dtype=float)
        self.B = np.asarray(arx.B, dtype=float)[:, 0]
        self.u = np.array([m.voltage - arx.u_op for m in MODE_ORDER])
        self.c = float(arx.theta[0]) * (1.0 - model.alpha)
        bw = model.boucwen
        self.bw = (bw.A_bw, bw.beta, bw.gamma, bw.n, bw.form)
        self._reach = None
        a1 = float(arx.theta[0])
        if (arx.na == 1 and arx.nx == 1 and bw.n == 1.0 and bw.form == "wen"
                and a1 >= 0.0):
            # l' = c1 l + c2 w + b u
            self._reach = (a1 * model.alpha, self.c, float(self.B[0]))

    def children(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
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
            out[:, i, -1] = w + increment(w, l_next - xa[:, 0], A_, beta, gamma, nn, form,
                                          np.abs)
        return out

    def tables(self, L: int) -> None:
        return None

    def reach(self, X: NDArray[np.float64], r: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], None]:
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
            wlo, whi = Fw.min(1), Fw.max(1)
            llo, lhi = nlo, nhi
            d = np.maximum(r[j] - lhi, 0.0) + np.maximum(llo - r[j], 0.0)
            total += d * d
        return total


# -- predictive On/Off -------------------------------------------------------------------------
class PredictiveOnOff(Controller):
    """Predictive On/Off control (section 5.8, Eq. 5.55-5.59, Table 5.5).

    At each step every mode sequence ``m(k) .. m(k+P-1)`` in {Keep, Supply, Discharge}^P is
    predicted with the nominal model and scored by

        J = sum_{i=1..P} (r(k+i) - lhat(k+i))^2                                    (Eq. 5.59)
            + switch_penalty * (number of mode changes, the first one from the mode applied
              at k-1) + supply_penalty * (number of Supply steps);

    the first mode of the best sequence is applied (receding horizon).

    Parameters
    ----------
    model : ARX or HysteresisARX
        Nominal model, input the valve voltage [V], output the displacement [mm]: G4
        (``mm.catalog.load("thesis-g4")``, Eq. 5.55, 5.57) or G4 + Bouc-Wen
        (``"thesis-g4-bw"``, Eq. 5.56, 5.58, Table 5.3). For the hybrid the hysteretic variable
        w is estimated from the measured displacements (Eq. 5.58).
    horizon : int
        Prediction horizon P [samples] (thesis: 4, i.e. 81 candidates). Limits, so that the
        worst case of one step stays bounded (every method is exact, so its worst case is
        the full tree of 3^P sequences unless a bound prunes it): first-order ARX 13 for
        ``"enumerate"``, 16 for ``"bnb"`` / ``"auto"`` (exact reachable-interval bound);
        ARX with more states 13; Bouc-Wen hybrid 12 (29 ms per step at P = 12).
    keep : {"hold", "zero-input"}
        Prediction of Keep: ``"hold"`` (default) ``l(k+1) = l(k)`` -- both valves closed,
        water incompressible, and w unchanged since dl = 0; ``"zero-input"``: the model with
        u = 0 V.
    method : {"auto", "enumerate", "bnb"}
        ``"enumerate"``: all 3^P sequences, vectorised (affine tables for the linear model);
        ``"bnb"``: exact branch-and-bound over blocks of levels (see :meth:`_solve_bnb`);
        ``"auto"`` (default): the faster of the two for the model and the regime, as
        measured (``benchmarks/bench_onoff.py``): the enumeration up to P = 7 and for the
        hybrid; branch-and-bound from P = 11, and for P = 8-10 when the reference is out of
        reach (first-order models: the bound is attained at the root) or the model has
        more than one state. All three return the same optimum.
    switch_penalty : float
        Cost per valve switch [mm^2], ``>= 0``.
    supply_penalty : float
        Cost per Supply step [mm^2], ``>= 0``.

    Notes
    -----
    ``step(y, r)`` returns a :class:`ValveMode`; diagnostics in :attr:`info`
    (``info.extra``: ``mode``, ``voltage``, ``cost`` [mm^2], ``nodes`` (tree nodes, i.e. partial
    sequences, whose cost was evaluated), ``method`` (the one used), ``sequence``;
    ``info.iterations`` = nodes, ``info.solve_time`` [s]). A non-finite measurement (or one
    beyond 1e6 mm) returns ``KEEP``
    (safe state) with ``info.status = "bad_measurement"`` and ``info.fallback = True``. Ties:
    see the module docstring.
    """

    def __init__(self, model: ARX | HysteresisARX, horizon: int = 4, keep: str = "hold",
                 method: str = "auto", *, switch_penalty: float = 0.0,
                 supply_penalty: float = 0.0) -> None:
        super().__init__()
        if not isinstance(model, (ARX, HysteresisARX)):
            raise ValueError(f"model must be an ARX or HysteresisARX, got {type(model).__name__}")
        if keep not in KEEP_MODELS:
            raise ValueError(f"keep must be one of {KEEP_MODELS}, got {keep!r}")
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        self._hybrid = isinstance(model, HysteresisARX)
        self._pred: _LinearPredictor | _HybridPredictor = (
            _HybridPredictor(model, keep) if self._hybrid else _LinearPredictor(model, keep))
        self.horizon = positive_int("horizon", horizon, minimum=1)
        limit, why = self._horizon_limit(method)
        if self.horizon > limit:
            raise ValueError(f"horizon must be an integer in [1, {limit}] for method="
                             f"{method!r} with {why}: the exact search visits up to 3^P mode "
                             f"sequences per step, got {self.horizon}")
        self.model = model
        self.keep = keep
        self.method = method
        self.switch_penalty = finite_float("switch_penalty", switch_penalty, "mm^2", lo=0.0)
        self.supply_penalty = finite_float("supply_penalty", supply_penalty, "mm^2", lo=0.0)
        self.Ts = model.Ts
        self._arx = model.arx if isinstance(model, HysteresisARX) else model
        self.nx = model.nx
        # pen[prev, m]: penalty of applying m after prev
        pen = self.switch_penalty * (1.0 - np.eye(3))
        pen[:, _S] += self.supply_penalty
        self._pen = pen if (self.switch_penalty > 0 or self.supply_penalty > 0) else None
        self._pen_tables: dict[int, NDArray[np.float64]] = {}
        #: jump test of the measured change that drives the hybrid's w (Eq. 5.58): 3 sigma of
        #: recent |dl|, at least 12 mm (rig: mean |dl| 3.4 mm, max 9.3 mm at Ts = 0.1 s)
        self._jump_gate = InnovationGate(k=3.0, floor=12.0, persist=2)
        P = self.horizon
        self._blocks = [_BLOCK] * (P // _BLOCK) + ([P % _BLOCK] if P % _BLOCK else [])
        self._fast1 = not self._hybrid and self.nx == 1
        if not self._hybrid:
            flat = min(P, 6)
            self._enum_blocks = [flat] + [1] * (P - flat)
        else:
            self._enum_blocks = [1] * P
        self.reset()

    def _horizon_limit(self, method: str) -> tuple[int, str]:
        """Largest horizon of ``method`` for this model, and the reason (for the message)."""
        if self._hybrid:
            return MAX_HORIZON_HYBRID, "a Bouc-Wen hybrid model (interval bound only)"
        if self._pred.nx > 1:
            return MAX_HORIZON_LINEAR, f"a {self._pred.nx}-state ARX model (no pruning bound)"
        if self._pred._reach is None:
            return MAX_HORIZON_LINEAR, "this first-order model (no reachable-interval bound)"
        return MAX_HORIZON[method], "a first-order ARX model"

    def _method_for(self, x: NDArray[np.float64], r: NDArray[np.float64]) -> str:
        """The exact method that is faster for this step (``method="auto"``, see above)."""
        if self.method != "auto":
            return self.method
        P = self.horizon
        if P <= AUTO_ENUMERATE_UP_TO or self._hybrid:
            return "enumerate"
        if P >= AUTO_BNB_FROM or self.nx > 1:
            return "bnb"
        # first-order: saturated (the bound is attained at the root) -> one node
        _, comp = self._pred.reach(x.reshape(1, self.nx), r)
        return "bnb" if comp is not None and comp[0] >= 0 else "enumerate"

    def _search(self, x: NDArray[np.float64], r: NDArray[np.float64], prev: int,
                warm: list[list[int]] | None = None) -> tuple[float, int, int]:
        self._used = self._method_for(x, r)
        if self._used == "enumerate":
            return self._solve_enumerate(x, r, prev)
        return self._solve_bnb(x, r, prev, warm)

    # -- state -----------------------------------------------------------------------------
    def reset(self) -> None:
        self._x: NDArray[np.float64] | None = None
        self._x_prev: NDArray[np.float64] | None = None
        self._outlier = False
        self._jump_gate.reset()
        self._prev = _K          # "past inputs are 0": the valves were closed
        self._seq: list[int] | None = None   # best sequence of the previous step
        self.info = StepInfo()

    def _update_state(self, y: float) -> None:
        arx = self._arx
        ly = y - arx.y_op
        if self._x is None:
            x = np.concatenate([np.full(arx.na, ly), np.full(arx.n_past_u, 0.0 - arx.u_op)])
            if self._hybrid:
                x = np.concatenate([x, [0.0]])
            self._x = x
            return
        x = self._x
        dl = ly - x[0]
        self._outlier = False
        if self._hybrid and not self._jump_gate.accept(dl):
            # a jump no muscle makes in one sample (the rig: at most ~9 mm per 0.1 s): one
            # spike would drive w far off (+20 mm: w -158 -> -1573, then Keep forever), so
            # the model's own prediction for the applied mode stands in for the measurement
            base = self._x_prev if self._x_prev is not None else x
            self._x = self._pred.children(base.reshape(1, -1))[0, self._prev].copy()
            self._outlier = True
            return
        if arx.na > 1:
            x[1:arx.na] = x[: arx.na - 1].copy()
        x[0] = ly
        if self._hybrid:
            bw = self.model.boucwen
            x[-1] = x[-1] + bw.increment(float(x[-1]), dl)  # Eq. 5.58, from measurements

    def _record_input(self, mode_idx: int) -> None:
        arx = self._arx
        # x(k) before its input slots move on: what the model predicts x(k+1) from
        self._x_prev = None if self._x is None else self._x.copy()
        if arx.n_past_u > 0 and self._x is not None:
            s = arx.na
            x = self._x
            x[s + 1: s + arx.n_past_u] = x[s: s + arx.n_past_u - 1].copy()
            x[s] = MODE_ORDER[mode_idx].voltage - arx.u_op
        self._prev = mode_idx

    # -- step ------------------------------------------------------------------------------
    def step(self, y: float, r: ArrayLike | float) -> ValveMode:
        """Mode applied from k to k+1 given l(k) [mm] and the preview r(k+1) .. r(k+P) [mm]."""
        t0 = time.perf_counter()
        P = self.horizon
        ref = reference_preview(r, P)
        yv = measurement_value(y)
        if not math.isfinite(yv):                   # non-finite or beyond 1e6 mm
            self._record_input(_K)
            self._seq = None
            self.info = StepInfo(status="bad_measurement", fallback=True,
                                 solve_time=time.perf_counter() - t0,
                                 extra={"mode": ValveMode.KEEP, "voltage": 0.0,
                                        "cost": math.nan, "nodes": 0, "sequence": ()})
            return ValveMode.KEEP
        self._update_state(yv)
        assert self._x is not None
        rd = ref - self._arx.y_op
        warm = None
        if self._seq is not None:
            warm = [self._seq[1:] + [m] for m in range(3)]
        J, code, nodes = self._search(self._x, rd, self._prev, warm)
        seq = _decode(code, P)
        self._seq = seq
        mode = MODE_ORDER[seq[0]]
        self._record_input(seq[0])
        self.info = StepInfo(status="ok", iterations=nodes, solve_time=time.perf_counter() - t0,
                             extra={"mode": mode, "voltage": mode.voltage, "cost": J,
                                    "nodes": nodes, "method": self._used,
                                    "outlier": self._outlier,
                                    "sequence": tuple(MODE_ORDER[i] for i in seq)})
        return mode

    def solve(self, x: ArrayLike, r: ArrayLike, prev: ValveMode = ValveMode.KEEP
              ) -> tuple[tuple[ValveMode, ...], float, int]:
        """Optimal sequence for a given model state, without changing the controller.

        Parameters
        ----------
        x : array_like, shape ``(nx,)``
            Model state in deviation variables (``[l(k) - y_op, ..]``, plus ``w`` for the
            hybrid) [mm, V].
        r : array_like, shape ``(P,)``
            Reference r(k+1) .. r(k+P) [mm].
        prev : ValveMode
            Mode applied from k-1 to k (for the switch penalty).

        Returns
        -------
        sequence, cost, nodes
        """
        X = np.asarray(x, dtype=float).reshape(self.nx)
        rd = reference_preview(r, self.horizon) - self._arx.y_op
        p = MODE_ORDER.index(ValveMode.coerce(prev))
        J, code, nodes = self._search(X, rd, p)
        return tuple(MODE_ORDER[i] for i in _decode(code, self.horizon)), J, nodes

    # -- search ----------------------------------------------------------------------------
    def _pen_table(self, L: int) -> NDArray[np.float64]:
        """Penalty of every length-L sequence after each previous mode, shape ``(3, 3^L)``."""
        t = self._pen_tables.get(L)
        if t is None:
            assert self._pen is not None
            t = np.zeros((3, 1))
            last = np.arange(3)[:, None] * np.ones((1, 1), dtype=int)
            for _ in range(L):
                t = (t[:, :, None] + self._pen[last][:, :, :]).reshape(3, -1)
                last = np.tile(np.arange(3), (3, t.shape[1] // 3))
            self._pen_tables[L] = t
        return t

    def _expand(self, X: NDArray[np.float64], g: NDArray[np.float64],
                last: NDArray[np.intp], code: NDArray[np.int64], r: NDArray[np.float64],
                L: int) -> tuple[NDArray[np.float64], ...]:
        """All 3^L continuations of each node: states, costs, last modes, codes."""
        n = X.shape[0]
        nx = self.nx
        tab = self._pred.tables(L)
        if tab is not None:
            Yf, y0, Ef, e0 = tab
            N = 3 ** L
            lhat = (X @ Yf + y0).reshape(n, N, L)
            e = r - lhat
            gc = g[:, None] + np.einsum("nsl,nsl->ns", e, e)
            if self._pen is not None:
                gc += self._pen_table(L)[last]
            Xc = (X @ Ef + e0).reshape(n * N, nx)
            lastc = np.tile(np.arange(N) % 3, n)
            codec = (code[:, None] * N + np.arange(N)).ravel()
            return Xc, gc.ravel(), lastc, codec
        for j in range(L):
            C = self._pred.children(X)
            e = r[j] - C[:, :, 0]
            gc = g[:, None] + e * e
            if self._pen is not None:
                gc += self._pen[last]
            X = C.reshape(-1, nx)
            g = gc.ravel()
            last = np.tile(np.arange(3), C.shape[0])
            code = (code[:, None] * 3 + np.arange(3)).ravel()
        return X, g, last, code

    def _solve_enumerate(self, x: NDArray[np.float64], r: NDArray[np.float64],
                         prev: int) -> tuple[float, int, int]:
        """All 3^P sequences; the index of a leaf is its code (lexicographic order)."""
        P = self.horizon
        nodes = (3 ** (P + 1) - 3) // 2
        if self._fast1:
            pred = self._pred
            L0 = self._enum_blocks[0]
            Yf, y0, _, _ = pred.tables(L0)
            N = 3 ** L0
            lhat = (Yf[0] * x[0] + y0).reshape(N, L0)
            e = r[:L0] - lhat
            g = np.einsum("ij,ij->i", e, e)
            if self._pen is not None:
                g += self._pen_table(L0)[prev]
            if L0 < P:
                # beyond the flat block the children are stored mode-major (index m n + parent):
                # contiguous inner loops; the lexicographic code is restored for the minimum
                Xl = self._enum_states(x[0], L0)
                p, q = pred._p[:, None], pred._q[:, None]
                pen_t = None if self._pen is None else self._pen.T[:, :, None]
                for j in range(L0, P):
                    Xc = p * Xl
                    Xc += q
                    e = r[j] - Xc
                    e *= e
                    if pen_t is None or j == L0:
                        e += g
                        if pen_t is not None:   # parents' last mode: lexicographic, index % 3
                            e += self._pen.T[:, np.arange(g.size) % 3]
                    else:
                        n3 = g.size // 3
                        e = e.reshape(3, 3, n3)
                        e += pen_t
                        e += g.reshape(3, n3)
                    g = e.ravel()
                    Xl = Xc.ravel()
                gmin = g.min()
                idx = np.flatnonzero(g == gmin)
                codes = [_enum_code(int(i), L0, P) for i in idx]
                return float(gmin), min(codes), nodes
            i = int(np.argmin(g))  # first minimum: the lexicographically first sequence
            return float(g[i]), i, nodes
        X = x.reshape(1, self.nx)
        g = np.zeros(1)
        last = np.array([prev])
        code = np.zeros(1, dtype=np.int64)
        depth = 0
        for L in self._enum_blocks:
            X, g, last, code = self._expand(X, g, last, code, r[depth:depth + L], L)
            depth += L
        i = int(np.argmin(g))
        return float(g[i]), int(code[i]), nodes

    def _enum_states(self, l: float, L: int) -> NDArray[np.float64]:
        """Displacements after each of the 3^L sequences of length L (first-order model)."""
        _, _, Ef, e0 = self._pred.tables(L)
        return Ef[0] * l + e0

    def _eval_seqs(self, x: NDArray[np.float64], seqs: list[list[int]], r: NDArray[np.float64],
                   prev: int) -> list[float]:
        """Exact costs of a few given sequences (mode indices), step by step."""
        out = []
        pen = self._pen
        if self._fast1:
            p = self._pred._p.tolist()
            q = self._pred._q.tolist()
            rl = r.tolist()
            for seq in seqs:
                l = float(x[0])
                J = 0.0
                pm = prev
                for m, rj in zip(seq, rl):
                    l = p[m] * l + q[m]
                    e = rj - l
                    J += e * e
                    if pen is not None:
                        J += pen[pm, m]
                    pm = m
                out.append(J)
            return out
        for seq in seqs:
            X = x.reshape(1, self.nx)
            J = 0.0
            pm = prev
            for m, rj in zip(seq, r):
                X = self._pred.children(X)[:, m, :]
                J += float((rj - X[0, 0]) ** 2)
                if pen is not None:
                    J += pen[pm, m]
                pm = m
            out.append(J)
        return out

    def _dive(self, X: NDArray[np.float64], g: NDArray[np.float64], last: NDArray[np.intp],
              code: NDArray[np.int64], r: NDArray[np.float64], depth: int,
              bi: int) -> tuple[float, int, int]:
        """Greedy completion of one node, choosing the child with the smallest bound."""
        nodes = 0
        P = self.horizon
        for L in self._blocks[bi:]:
            X, g, last, code = self._expand(X, g, last, code, r[depth:depth + L], L)
            nodes += g.size
            depth += L
            if depth == P:
                m = g.min()
                return float(m), int(code[g == m].min()), nodes
            lb = g + self._pred.reach_bound(X, r[depth:])
            i = int(np.argmin(lb))
            X, g, last, code = X[i:i + 1], g[i:i + 1], last[i:i + 1], code[i:i + 1]
        raise AssertionError("unreachable")  # pragma: no cover

    def _solve_bnb(self, x: NDArray[np.float64], r: NDArray[np.float64], prev: int,
                   warm: list[list[int]] | None = None) -> tuple[float, int, int]:
        """Exact branch-and-bound over blocks of (up to 4) levels.

        The tree of mode sequences is cut into blocks; all 3^L continuations of every
        surviving node are evaluated at once (affine tables for the linear model). A node is
        pruned when its cost so far plus the reachable-interval bound of the remaining cost
        (:meth:`_LinearPredictor.reach`) exceeds the incumbent (by more than a 1e-10 relative
        slack for rounding); a node whose bound is attained (all remaining references outside
        the reachable interval on one side) is resolved without expansion. Penalties are
        bounded below by 0. The incumbent comes from the warm-start sequences (the previous
        step's best sequence shifted, with each final mode) or, without them, a greedy dive
        (best-bound child, block by block). The result is exact: only nodes whose every
        completion costs more than an available sequence are discarded.
        """
        P = self.horizon
        pred = self._pred
        X = x.reshape(1, self.nx)
        g = np.zeros(1)
        last = np.array([prev])
        code = np.zeros(1, dtype=np.int64)
        inc_J, inc_code = math.inf, -1
        if warm:
            for seq, J in zip(warm, self._eval_seqs(x, warm, r, prev)):
                c = _encode(seq)
                if J < inc_J or (J == inc_J and c < inc_code):
                    inc_J, inc_code = J, c
        nodes = 1
        depth = 0
        dived = warm is not None and len(warm) > 0
        for bi, L in enumerate(self._blocks + [0]):
            rem = P - depth
            bound, comp = pred.reach(X, r[depth:])
            lb = g + bound
            resolved = None
            if comp is not None:
                mask = comp >= 0
                if mask.any():
                    cj = lb[mask]
                    cm = comp[mask]
                    if self._pen is not None:
                        mode = cm // ((3 ** rem - 1) // 2)  # constant completions only
                        extra = self._pen[last[mask], mode] + self.supply_penalty * (
                            rem - 1) * (mode == _S)
                        cj = cj + extra
                        resolved = mask.copy()
                        resolved[mask] = extra == 0.0
                    else:
                        resolved = mask
                    cc = code[mask] * 3 ** rem + cm
                    m = float(cj.min())
                    c = int(cc[cj == m].min())
                    if m < inc_J or (m == inc_J and c < inc_code):
                        inc_J, inc_code = m, c
            if not dived and depth > 0:
                dived = True
                i = int(np.argmin(lb))
                dJ, dc, dn = self._dive(X[i:i + 1], g[i:i + 1], last[i:i + 1], code[i:i + 1],
                                        r, depth, bi)
                nodes += dn
                if dJ < inc_J or (dJ == inc_J and dc < inc_code):
                    inc_J, inc_code = dJ, dc
            keep = lb <= inc_J + _PRUNE_RTOL * (1.0 + abs(inc_J))
            if resolved is not None:
                keep &= ~resolved
            if not keep.all():
                X, g, last, code = X[keep], g[keep], last[keep], code[keep]
            if g.size == 0:
                break
            X, g, last, code = self._expand(X, g, last, code, r[depth:depth + L], L)
            nodes += g.size
            depth += L
            if depth == P:
                m = float(g.min())
                c = int(code[g == m].min())
                if m < inc_J or (m == inc_J and c < inc_code):
                    inc_J, inc_code = m, c
                break
        return inc_J, inc_code, nodes


def _enum_code(i: int, L0: int, P: int) -> int:
    """Lexicographic code of enumeration index i: a lexicographic prefix of L0 levels, then
    mode-major levels (the level-j mode is digit j - L0 from the least significant)."""
    N0 = 3 ** L0
    c, i = i % N0, i // N0
    for _ in range(P - L0):
        i, m = divmod(i, 3)
        c = 3 * c + m
    return c


def _encode(seq: Sequence[int]) -> int:
    c = 0
    for m in seq:
        c = 3 * c + m
    return c


def _decode(code: int, P: int) -> list[int]:
    """Mode indices (MODE_ORDER) of a sequence code, first step first."""
    out = [0] * P
    for j in range(P - 1, -1, -1):
        code, out[j] = divmod(code, 3)
    return out


def sequence_cost(model: ARX | HysteresisARX, x: Sequence[float], modes: Sequence[Any],
                  r: ArrayLike, keep: str = "hold", prev: Any = ValveMode.KEEP,
                  switch_penalty: float = 0.0, supply_penalty: float = 0.0) -> float:
    """Cost (Eq. 5.59 + penalties) of one mode sequence from a model state, step by step.

    Parameters
    ----------
    model : ARX or HysteresisARX
    x : array_like, shape ``(nx,)``
        Model state in deviation variables [mm, V] (plus w [mm] for the hybrid).
    modes : sequence of ValveMode, shape ``(P,)``
    r : array_like, shape ``(P,)``
        Reference r(k+1) .. r(k+P) [mm].
    """
    if keep not in KEEP_MODELS:
        raise ValueError(f"keep must be one of {KEEP_MODELS}, got {keep!r}")
    seq = [ValveMode.coerce(m) for m in modes]
    rr = reference_preview(r, len(seq))
    xs = np.array(x, dtype=float)
    J = 0.0
    p = ValveMode.coerce(prev)
    for m, rj in zip(seq, rr):
        xn = model.step_numpy(xs, m.voltage - model.u_op)
        if m is ValveMode.KEEP and keep == "hold":
            xn[0] = xs[0]
            if isinstance(model, HysteresisARX):
                xn[-1] = xs[-1]
        xs = xn
        J += (rj - (xs[0] + model.y_op)) ** 2
        J += switch_penalty * (m is not p) + supply_penalty * (m is ValveMode.SUPPLY)
        p = m
    return float(J)
