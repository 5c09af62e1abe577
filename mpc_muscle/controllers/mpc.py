"""Model predictive control with multiple coincident points (section 5.6, Eq. 5.39-5.52).

The cost minimised at every step k is

    V(k) = sum_{i=1..Hp} Q_i (y(k+i|k) - r(k+i))^2 + sum_{i=0..Hu-1} R_i du(k+i|k)^2,

``u(k) = u(k-1) + du(k|k)``, the input held after the control horizon, with the predictions of
the condensed form ``Y = Psi x(k) + Upsilon u(k-1) + Theta dU`` (Eq. 5.43-5.45, see
:mod:`mpc_muscle.qp.condensing`), i.e. ``V = const - G^T dU + dU^T H dU`` with
``H = Theta^T Q Theta + R`` and ``G = 2 Theta^T Q eps`` (Eq. 5.46-5.47). The sum starts at
``i = 1``: Eq. 5.39 starts at ``i = 0``, but ``y(k|k)`` does not depend on the moves.

The QP is solved in the move space ``dU`` (OSQP form ``min 0.5 dU^T (2H) dU - G^T dU``).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg.lapack import dposv as _dposv

from .._validate import finite_float, model_input_bounds, positive_float, positive_int
from ..estimation.outliers import InnovationGate
from ..qp.box_active_set import BoxActiveSet, solve_box_qp
from ..qp.certificate import DualityCertificate
from ..qp.condensing import Condensed, weights
from ..qp.exact_backend import ExactDenseBackend
from ..qp.osqp_backend import OSQPBackend
from ..qp.problem import QPProblem
from ..qp.qpsolvers_backend import QpsolversBackend, available_solvers
from ..qp.solution import QPStatus
from .base import Controller, StepInfo, measurement_value, reference_preview

Array = NDArray[np.float64]

_BIG = 1e30  # OSQP_INFTY: "no bound"
_EXACT = ("active-set", "explicit")
#: An iterative solver's move is accepted when its duality-gap bound is below this [V]
#: (see :mod:`mpc_muscle.qp.certificate`); otherwise the same QP is solved exactly (DAQP).
CERTIFY_TOL = 1e-6


def _model_matrices(model: Any) -> tuple[Array, Array, Array, int]:
    try:
        A = np.asarray(model.A, dtype=float)
        B = np.asarray(model.B, dtype=float).reshape(-1, 1)
        C = np.asarray(model.C, dtype=float).reshape(1, -1)
        na = int(model.na)
    except (AttributeError, TypeError, ValueError):
        raise ValueError("model must be an ARX model (with A, B, C, na, Ts)") from None
    nx = A.shape[0]
    if A.shape != (nx, nx) or B.shape[0] != nx or C.shape[1] != nx or not 1 <= na <= nx:
        raise ValueError("model: inconsistent A, B, C shapes")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise ValueError("model: A and B must be finite")
    return A, B, C, na


def _opt_bound(name: str, v: Any, unit: str) -> float | None:
    return None if v is None else finite_float(name, v, unit)


def _singular_hessian_message(cd: Condensed, R: Array, ev: Array) -> str:
    """Why ``H = Theta^T Q Theta + R`` has no well-defined inverse, for the error message."""
    cond = math.inf if ev[0] <= 0 else float(ev[-1] / ev[0])
    head = (f"Q, R: H = Theta^T Q Theta + R is numerically singular (condition number "
            f"{cond:.3g}, eigenvalues {ev[0]:.3g} .. {ev[-1]:.3g}), so the optimal moves are "
            f"not determined")
    seen = np.sqrt(np.einsum("ij,i,ij->j", cd.Theta, cd.Q, cd.Theta))   # |Q^1/2 Theta_j|
    unseen = [j for j in range(seen.size) if seen[j] <= 1e-9 * max(1.0, float(seen.max()))]
    if unseen:
        return (f"{head}: the moves du(k+{unseen[0]}) .. du(k+{unseen[-1]}) reach no weighted "
                f"output within Hp (input delay or zero Q at the end), so only R = "
                f"{float(np.min(R[unseen])):g} weighs them; shorten Hu to {unseen[0]} or "
                f"raise R")
    if np.any(R == 0.0):
        return f"{head}: some move weights are zero; use R > 0"
    return (f"{head}: the prediction matrix Theta is ill-conditioned (e.g. a near-double "
            f"pole), and R = {float(np.min(R)):g} is too small to regularise it; raise R to "
            f"at least ~{1e-9 * float(ev[-1]):.1g} or shorten Hu")


class MPC(Controller):
    """Condensed-QP MPC on an ARX model (Eq. 5.39-5.52).

    ``V(k) = sum_{i=1..Hp} Q_i (y(k+i|k) - r(k+i))^2 + sum_{i=0..Hu-1} R_i du(k+i|k)^2``,
    ``u(k) = u(k-1) + du(k|k)``, subject to ``u_min <= u(k+j|k) <= u_max`` for ``j < Hu``
    (cumulative sums of dU), optional rate bounds ``du_min <= du(k+j|k) <= du_max`` and optional
    soft output bounds ``y_min - s <= y(k+i|k) <= y_max + s``, ``s >= 0`` with the penalty
    ``soft_weight (s^2 + s)``.

    The controller keeps its own ARX-form state ``[y(k) .. y(k-na+1), u(k-1) ..]`` from the
    measured outputs and its own past commands (before the first step: past outputs y(0), past
    inputs 0 V). With an operating point (``model.y_op``, ``model.u_op``) it works in
    deviations.

    Parameters
    ----------
    model : ARX
        Prediction model (``A``, ``B``, ``C``, ``na``, ``Ts``, optional ``y_op``, ``u_op``).
    Hp : int
        Prediction horizon [samples], ``Hp >= 1``.
    Hu : int, optional
        Control horizon [samples], ``1 <= Hu <= Hp`` (default ``Hp``).
    Q : float or array_like, shape ``(Hp,)``
        Output weights Q(1) .. Q(Hp) [1/mm^2], ``>= 0``, at least one ``> 0`` (a zero removes a
        coincidence point).
    R : float or array_like, shape ``(Hu,)``
        Move weights R(0) .. R(Hu-1) [1/V^2], ``>= 0``.
    u_min, u_max : float
        Input bounds [V], ``u_min < u_max``.
    constrained : bool
        False: the unconstrained law ``dU = H^-1 G / 2`` with the command clipped.
    solver : str
        ``"osqp"`` (stateful OSQP, default), ``"active-set"`` (exact active-set method over a
        lazily built cache of affine laws, input bounds only), ``"explicit"`` (the same with
        all ``3^Hu`` laws built at construction, ``Hu <= 7``), or ``"qpsolvers:<name>"`` /
        ``"<name>"`` for any solver installed for qpsolvers.
    du_min, du_max : float, optional
        Rate bounds [V per sample].
    y_min, y_max : float, optional
        Soft output bounds [mm].
    soft_weight : float
        Penalty of the output-bound slack [1/mm^2 and 1/mm].
    disturbance : bool
        Estimate a constant output disturbance d (``y = G u + d``) and use it in the
        predictions, which makes tracking offset-free; default off, as in the thesis. The
        observer ``d += disturbance_gain / (1 - sum a_i) * (y(k) - y(k|k-1))`` removes the
        fraction ``disturbance_gain`` of the estimation error per step (1: deadbeat, but it
        amplifies measurement noise by ``1 / (1 - sum a_i)``, 47 for G3). An innovation far
        outside the recent ones (:class:`~mpc_muscle.estimation.outliers.InnovationGate`, 6
        sigma, at least 2 mm) is a spike, not a disturbance: it does not move the estimate
        (``info.extra["outlier"]``).
    disturbance_gain : float
        Observer gain fraction in (0, 1] (default 0.2).
    solver_settings : dict, optional
        Passed to the backend (OSQP settings, or qpsolvers options).

    Attributes
    ----------
    info : StepInfo
        Diagnostics of the last step (``status``: ``"fast_path"``, ``"solved"``,
        ``"unconstrained"``, ``"fallback"`` or ``"bad_measurement"``).
    condensed : Condensed
        Prediction and QP matrices.
    """

    def __init__(self, model: Any, Hp: int, Hu: int | None = None, Q: ArrayLike = 1.0,
                 R: ArrayLike = 0.1, u_min: float = -10.0, u_max: float = 10.0,
                 constrained: bool = True, solver: str = "osqp", *,
                 du_min: float | None = None, du_max: float | None = None,
                 y_min: float | None = None, y_max: float | None = None,
                 soft_weight: float = 1e4, disturbance: bool = False,
                 disturbance_gain: float = 0.2,
                 solver_settings: dict[str, Any] | None = None) -> None:
        super().__init__()
        self.model = model
        A, B, C, na = _model_matrices(model)
        self.Ts = positive_float("model.Ts", getattr(model, "Ts", None), "s")
        self.Hp = positive_int("Hp", Hp)
        self.Hu = self.Hp if Hu is None else positive_int("Hu", Hu, maximum=self.Hp)
        self.Q = weights("Q", Q, self.Hp, need_positive=True)
        self.R = weights("R", R, self.Hu)
        self.u_min, self.u_max = model_input_bounds(model, u_min, u_max)
        self.du_min = _opt_bound("du_min", du_min, "V")
        self.du_max = _opt_bound("du_max", du_max, "V")
        if self.du_min is not None and self.du_min > 0:
            raise ValueError(f"du_min must be <= 0 [V] (holding the input must be allowed), "
                             f"got {self.du_min:g}")
        if self.du_max is not None and self.du_max < 0:
            raise ValueError(f"du_max must be >= 0 [V], got {self.du_max:g}")
        self.y_min = _opt_bound("y_min", y_min, "mm")
        self.y_max = _opt_bound("y_max", y_max, "mm")
        if self.y_min is not None and self.y_max is not None and not self.y_min < self.y_max:
            raise ValueError("y_min must be < y_max [mm]")
        self.soft_weight = positive_float("soft_weight", soft_weight)
        if not isinstance(constrained, (bool, np.bool_)):
            raise ValueError(f"constrained must be True or False, got {constrained!r}")
        self.constrained = bool(constrained)
        self.disturbance = bool(disturbance)
        self.disturbance_gain = finite_float("disturbance_gain", disturbance_gain, "-",
                                             lo=0.0, hi=1.0, lo_open=True)
        if not isinstance(solver, str):
            raise ValueError(f"solver must be a string, got {solver!r}")
        self.solver = solver
        self.solver_settings = dict(solver_settings or {})
        self._has_rate = self.du_min is not None or self.du_max is not None
        self._has_soft = self.y_min is not None or self.y_max is not None
        if self.constrained:
            if solver in _EXACT:
                if self._has_rate or self._has_soft:
                    raise ValueError(f"solver={solver!r} handles input bounds only; use "
                                     "solver='osqp' with rate or output bounds")
                if solver == "explicit" and self.Hu > 7:
                    raise ValueError(f"solver='explicit' needs Hu <= 7 (3^Hu regions), got "
                                     f"Hu = {self.Hu}; use solver='active-set'")
            elif solver != "osqp":
                name = solver.split(":", 1)[1] if solver.startswith("qpsolvers:") else solver
                names = available_solvers()
                if name not in names:
                    raise ValueError(f"solver must be 'osqp', 'active-set', 'explicit' or one "
                                     f"of the qpsolvers solvers {names} (as 'qpsolvers:<name>'),"
                                     f" got {solver!r}")
                self._qps_name = name
        self.y_op = float(getattr(model, "y_op", 0.0) or 0.0)
        self.u_op = float(getattr(model, "u_op", 0.0) or 0.0)
        self.na = na
        self.nx = A.shape[0]
        # parameter vector p = [T(k+1..k+Hp) ; x(k) ; u(k-1) ; 1] in deviations
        self._ix = self.Hp
        self._iu = self.Hp + self.nx
        self.n_p = self.Hp + self.nx + 2
        self._p = np.zeros(self.n_p)
        self._p[-1] = 1.0
        self._selT = np.zeros(self.n_p)
        self._selT[: self.Hp] = 1.0
        self._backend: Any = None
        self._box: BoxActiveSet | None = None
        self._solver_stale = False
        self._light = False
        self._pending: tuple[Array, ...] | None = None
        self._pending_K = False
        self._qp_version = 0          # bumped whenever the QP matrices change
        # innovation test of the disturbance observer (a spike would enter d x 1/(1 - sum a))
        self._d_gate = InnovationGate(k=6.0, floor=2.0)
        self._exact_be: ExactDenseBackend | None = None
        self._exact_version = -1
        self._cert: DualityCertificate | None = None
        self._cert_version = -1
        #: steps whose QP the iterative solver did not certify and DAQP solved exactly
        self.exact_completions = 0
        self._build(A, B, C)
        self.reset()

    # -- construction -------------------------------------------------------------------------
    def _build(self, A: Array, B: Array, C: Array) -> None:
        """(Re)build every matrix that depends on the model (also used by update_model)."""
        Hp, Hu, nx, n_p = self.Hp, self.Hu, self.nx, self.n_p
        # validate everything before any state changes: a refused model (an adaptive estimate
        # gone wrong) must leave the controller exactly as it was
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(C))):
            raise ValueError("model: A, B, C must be finite")
        cd = Condensed.build(A, B, C, Hp, Hu, self.Q, self.R)
        H = cd.H
        ev = np.linalg.eigvalsh(H) if np.all(np.isfinite(H)) else np.array([np.nan])
        if not np.all(np.isfinite(ev)) or ev[0] <= 1e-12 * max(1.0, float(ev[-1])):
            raise ValueError(_singular_hessian_message(cd, self.R, ev) if np.all(
                np.isfinite(ev)) else "model: the prediction matrices are not finite")
        sa = float(np.sum(A[0, : self.na]))
        if self.disturbance and abs(1.0 - sa) < 1e-6:
            raise ValueError("disturbance: the model has an integrator (sum of AR "
                             "coefficients = 1); a constant output disturbance is not observable")
        self._solver_stale = False
        self._light = False
        self.condensed = cd
        self._one_m_sa = 1.0 - sa
        self._Ld = self.disturbance_gain / self._one_m_sa if self.disturbance else 0.0
        ey = np.zeros(nx)
        ey[: self.na] = 1.0
        self._wd = 1.0 - cd.Psi @ ey
        self._A0 = np.array(A[0], dtype=float)
        self._B0 = float(B[0, 0])
        # eps = E p, E = [I, -Psi, -Upsilon, 0] (Eq. 5.45)
        E = np.zeros((Hp, n_p))
        E[:, :Hp] = np.eye(Hp)
        E[:, self._ix:self._iu] = -cd.Psi
        E[:, self._iu] = -cd.Upsilon[:, 0]
        O = -E  # predicted output offset (free response) in p-form, without the T part
        O[:, :Hp] = 0.0
        ThQ = cd.Theta.T * cd.Q  # Theta^T Q, shape (Hu, Hp)
        self._Fq = -2.0 * ThQ @ E  # q = -G = Fq p
        self._K = np.linalg.solve(H, ThQ @ E)  # dU_unc = H^-1 G / 2 = K p
        self._K0 = np.ascontiguousarray(self._K[0])
        self._P = 2.0 * H
        L = np.tril(np.ones((Hu, Hu)))
        # hard-form constraint rows c = Cchk p, checked for the fast path: clo <= c <= chi
        rows, lo, hi = [], [], []
        eu = np.zeros(n_p)
        eu[self._iu] = 1.0
        rows.append(L @ self._K + eu)
        lo.append(np.full(Hu, self.u_min - self.u_op))
        hi.append(np.full(Hu, self.u_max - self.u_op))
        if self._has_rate:
            rows.append(self._K)
            lo.append(np.full(Hu, -_BIG if self.du_min is None else self.du_min))
            hi.append(np.full(Hu, _BIG if self.du_max is None else self.du_max))
        if self._has_soft:
            rows.append(cd.Theta @ self._K + O)
            lo.append(np.full(Hp, -_BIG if self.y_min is None else self.y_min - self.y_op))
            hi.append(np.full(Hp, _BIG if self.y_max is None else self.y_max - self.y_op))
        self._Cchk = np.ascontiguousarray(np.vstack(rows))
        self._clo = np.concatenate(lo) - 1e-12
        self._chi = np.concatenate(hi) + 1e-12
        # QP in z = [dU ; s]:  l0 - Lb p <= Aqp z <= u0 - Lb p
        nz = Hu + (1 if self._has_soft else 0)
        Pqp = np.zeros((nz, nz))
        Pqp[:Hu, :Hu] = self._P
        Aq, Lb, l0, u0 = [np.hstack([L, np.zeros((Hu, nz - Hu))])], [np.tile(eu, (Hu, 1))], \
            [lo[0]], [hi[0]]
        if self._has_rate:
            Aq.append(np.hstack([np.eye(Hu), np.zeros((Hu, nz - Hu))]))
            Lb.append(np.zeros((Hu, n_p)))
            l0.append(lo[1])
            u0.append(hi[1])
        self._q_soft = 0.0
        if self._has_soft:
            Pqp[Hu, Hu] = 2.0 * self.soft_weight
            self._q_soft = self.soft_weight
            ymin = -_BIG if self.y_min is None else self.y_min - self.y_op
            ymax = _BIG if self.y_max is None else self.y_max - self.y_op
            one = np.ones((Hp, 1))
            Aq += [np.hstack([cd.Theta, one]), np.hstack([cd.Theta, -one]),
                   np.eye(1, nz, Hu)]
            Lb += [O, O, np.zeros((1, n_p))]
            l0 += [np.full(Hp, ymin), np.full(Hp, -_BIG), np.zeros(1)]
            u0 += [np.full(Hp, _BIG), np.full(Hp, ymax), np.full(1, _BIG)]
        self._Pqp = Pqp
        self._Aqp = np.vstack(Aq)
        self._qp_version += 1
        self._Lb = np.ascontiguousarray(np.vstack(Lb))
        self._l0 = np.concatenate(l0)
        self._u0 = np.concatenate(u0)
        self._nz = nz
        self._qbuf = np.zeros(nz)
        self._qbuf[Hu:] = self._q_soft
        if not self.constrained:
            return
        if self.solver in _EXACT:
            # v = u(k-1) 1 + L dU (absolute future inputs, deviations): a box QP in v
            D = np.linalg.inv(L)
            Pv = D.T @ self._P @ D
            Fv = D.T @ (self._Fq - np.outer(self._P[:, 0], eu))
            self._box = BoxActiveSet(0.5 * (Pv + Pv.T), Fv, lo[0], hi[0],
                                     precompute=self.solver == "explicit")
        else:
            prob = self._problem_now()
            if self._backend is None:
                if self.solver == "osqp":
                    # the slack's weight is ~1e4 times the moves': solve for s sqrt(w)
                    scale = np.ones(nz)
                    if self._has_soft:
                        scale[Hu] = 1.0 / math.sqrt(self.soft_weight)
                    self._backend = OSQPBackend(prob, var_scale=scale, **self.solver_settings)
                else:
                    self._backend = QpsolversBackend(prob, self._qps_name,
                                                     **self.solver_settings)
            else:
                self._backend.update(q=prob.q, l=prob.l, u=prob.u, P=prob.P, A=prob.A)

    def _problem_now(self) -> QPProblem:
        self._materialize()
        p = self._p
        q = self._qbuf.copy()
        q[: self.Hu] = self._Fq @ p
        off = self._Lb @ p
        lo, hi = self._l0 - off, self._u0 - off
        lo[self._l0 <= -_BIG] = -np.inf
        hi[self._u0 >= _BIG] = np.inf
        return QPProblem(P=self._Pqp, q=q, A=self._Aqp, l=lo, u=hi)

    def update_model(self, model: Any) -> None:
        """Replace the prediction model (same orders), keeping the controller's history.

        The prediction matrices are rebuilt and the QP is updated in place (OSQP: new ``P``
        and ``A`` values, same pattern). Used by adaptive MPC.
        """
        A, B, C, na = _model_matrices(model)
        if A.shape[0] != self.nx or na != self.na:
            raise ValueError(f"model must have nx = {self.nx} and na = {self.na} like the "
                             f"current one")
        if not self._fast_rebuild(A, B, C):
            self._build(A, B, C)
        self.model = model

    def _fast_rebuild(self, A: Array, B: Array, C: Array) -> bool:
        """Lean rebuild of the model-dependent matrices for input-bound-only designs.

        The same quantities as :meth:`_build` (checked equal in the tests), computed from the
        output step response by recursion instead of the general block condensing, so that
        adaptive MPC can rebuild every step. Returns False where it does not apply (rate or
        output bounds, disturbance model, non-SISO C, not positive definite H).
        """
        if self._has_rate or self._has_soft or self.disturbance or C.shape[0] != 1:
            return False
        if not (np.isfinite(A).all() and np.isfinite(B).all()):
            return False      # _build refuses it, before changing anything
        Hp, Hu, nx = self.Hp, self.Hu, self.nx
        if getattr(self, "_toep", None) is None:
            i = np.arange(1, Hp + 1)[:, None]
            j = np.arange(Hu)[None, :]
            self._toep = np.maximum(i - j, 0)          # Theta_ij = S(i - j), S(0) = 0
            self._Lfull = np.tril(np.ones((Hu, Hu)))
            self._ThQE = np.zeros((Hu, self.n_p))
        b = B[:, 0]
        # rows C A^k and step response S(k) = sum_{l<k} C A^l B by recursion in Python floats
        # (nx is 1-4 here: cheaper than numpy calls on tiny arrays)
        Al = A.tolist()
        bl = b.tolist()
        cA = [float(v) for v in C[0]]
        rows = []
        Sl = [0.0]
        acc_s = 0.0
        rng = range(nx)
        for _ in range(Hp):
            for i in rng:
                acc_s += cA[i] * bl[i]
            Sl.append(acc_s)
            new = [0.0] * nx
            for i in rng:
                ci = cA[i]
                if ci != 0.0:
                    Ai = Al[i]
                    for j in rng:
                        new[j] += ci * Ai[j]
            cA = new
            rows.append(new)
        Psi = np.array(rows)
        S = np.array(Sl)
        Theta = S[self._toep]
        ThQ = Theta.T * self.Q
        H = ThQ @ Theta
        H.flat[:: Hu + 1] += self.R
        if not np.isfinite(H).all():
            return False
        ThQE = self._ThQE
        ThQE[:, :Hp] = ThQ
        ThQE[:, self._ix:self._iu] = -ThQ @ Psi
        ThQE[:, self._iu] = -ThQ @ S[1:]
        self._A0 = np.array(Al[0])
        self._B0 = bl[0]
        self._one_m_sa = 1.0 - sum(Al[0][: self.na])
        vkey = getattr(self, "_vkey", None)
        if (self.constrained and self.solver in _EXACT and vkey is not None and any(vkey)
                and bool(np.all(self.R > 0))):
            # H >= R > 0, and the last step had active bounds: with a new model every step,
            # the box QP warm-started from that active set costs no more than the fast-path
            # test, so the unconstrained gain K is not needed (derived on demand, see
            # _materialize). After an unconstrained step the fast-path test comes first.
            self._pending = (Psi, S, Theta, H, ThQE)
            self._pending_K = True
            self._set_box_data(H, ThQE)
            return True
        # Cholesky solve (LAPACK dposv): K = H^-1 Theta^T Q E; info > 0 means H is not
        # positive definite (possible only with zero move weights)
        _, K, info = _dposv(H, ThQE, lower=0, overwrite_a=0, overwrite_b=0)
        if info != 0:
            return False
        # what only a QP solve (or a reader of .condensed / last_qp()) needs is derived later
        self._pending = (Psi, S, Theta, H, ThQE)
        self._pending_K = False
        self._K = K
        self._K0 = K[0].copy()
        Cchk = np.cumsum(K, axis=0)                    # L K, L lower-triangular ones
        Cchk[:, self._iu] += 1.0
        self._Cchk = Cchk
        if not self.constrained:
            return True
        # The solver data are refreshed lazily, when a step leaves the fast path: an adaptive
        # controller rebuilds every step but mostly needs no QP.
        self._solver_stale = True
        return True

    def _materialize(self) -> None:
        """Derive the QP matrices deferred by the last lean rebuild (``_pending``)."""
        if self._pending is None:
            return
        Psi, S, Theta, H, ThQE = self._pending
        self._pending = None
        if self._pending_K:
            self._pending_K = False
            K = np.linalg.solve(H, ThQE)
            self._K = K
            self._K0 = K[0].copy()
            self._Cchk = np.cumsum(K, axis=0)
            self._Cchk[:, self._iu] += 1.0
        self._Fq = -2.0 * ThQE
        self._P = 2.0 * H
        self._Pqp[: self.Hu, : self.Hu] = self._P
        self._qp_version += 1
        self._condensed = Condensed(Psi, S[1:, None], Theta, self.Q, self.R, H)

    @property
    def condensed(self) -> Condensed:
        """Prediction and QP matrices of the current model (Eq. 5.43-5.47)."""
        self._materialize()
        return self._condensed

    @condensed.setter
    def condensed(self, value: Condensed) -> None:
        self._pending = None
        self._condensed = value

    def _set_box_data(self, H: Array, ThQE: Array) -> None:
        """Box QP in the absolute future inputs for a model that changes every step.

        No cache of affine laws (it would be invalidated each step): ``v = u(k-1) 1 + L dU``,
        ``P_v = D^T P D``, ``F_v = D^T (F_q - P e_0 e_u^T)``, ``D = L^-1``, with ``P = 2 H`` and
        ``F_q = -2 Theta^T Q E``; solved by :func:`solve_box_qp` warm-started from the last
        active set.
        """
        if getattr(self, "_Dinv", None) is None:
            Hu = self.Hu
            self._Dinv = np.linalg.inv(self._Lfull)
            self._vlo = np.full(Hu, self.u_min - self.u_op)
            self._vhi = np.full(Hu, self.u_max - self.u_op)
            self._vkey: tuple[int, ...] | None = None
            self._free_key = (0,) * Hu
        DT = self._Dinv.T
        DTH = DT @ H
        self._Pv = 2.0 * (DTH @ self._Dinv)
        Fv = -2.0 * (DT @ ThQE)
        Fv[:, self._iu] -= 2.0 * DTH[:, 0]
        self._Fv = Fv
        self._box = None
        self._light = True
        self._solver_stale = False

    def _refresh_solver(self) -> None:
        """Bring the QP solver up to date with the matrices of the last lean rebuild."""
        self._solver_stale = False
        if self.solver in _EXACT:
            if self._pending is not None:
                H, ThQE = self._pending[3], self._pending[4]
            else:
                H, ThQE = 0.5 * self._P, -0.5 * self._Fq
            self._set_box_data(H, ThQE)
        elif self._backend is not None:
            self._materialize()
            self._backend.update(P=self._Pqp)

    def last_qp(self) -> QPProblem:
        """The QP of the last step, in ``z = [dU ; s]`` (``s`` only with output bounds)."""
        return self._problem_now()

    @property
    def last_u_prev(self) -> float:
        """``u(k-1)`` [V] used by the last step (so ``u(k) = last_u_prev + dU[0]``)."""
        return float(self._p[self._iu]) + self.u_op

    # -- Controller ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the history: the next step assumes the plant at rest at its measurement."""
        self._p[:-1] = 0.0
        self._started = False
        self._u_last = 0.0  # absolute [V]; past inputs are 0 before the first step
        self._d = 0.0
        self._d_gate.reset()
        self.info = StepInfo()
        if self._box is not None:
            self._box.last = self._box.unconstrained
        if self._backend is not None:
            self._backend.warm_start(x=np.zeros(self._nz), y=np.zeros(self._Aqp.shape[0]))

    def _hold(self) -> float:
        u = min(max(self._u_last, self.u_min), self.u_max)
        self._u_last = u
        return u

    def step(self, y: float, r: ArrayLike | float) -> float:
        """Command u(k) [V] from the measured output y(k) [mm] and the preview r(k+1..) [mm].

        A non-finite measurement holds the last command (flagged ``"bad_measurement"``);
        the missing output is replaced by the model's one-step prediction in the history.
        """
        p = self._p
        Hp, ix, iu, na = self.Hp, self._ix, self._iu, self.na
        # reference preview: fast paths for a scalar and a long-enough float array
        tr = type(r)
        if tr is float or tr is int:
            if not math.isfinite(r):  # type: ignore[arg-type]
                reference_preview(r, Hp)  # raises, naming r
            p[:Hp] = r
        elif tr is np.ndarray and r.ndim == 1 and r.shape[0] >= Hp:  # type: ignore[union-attr]
            p[:Hp] = r[:Hp]  # type: ignore[index]
            if not math.isfinite(self._selT.dot(p)):
                reference_preview(r, Hp)
        else:
            p[:Hp] = reference_preview(r, Hp)
        yv = measurement_value(y)
        bad = not math.isfinite(yv)
        outlier = False
        if bad and not self._started:
            self.info = StepInfo(status="bad_measurement", fallback=True)
            return self._hold()
        u_prev = self._u_last - self.u_op
        if not self._started:
            yd = yv - self.y_op
            p[ix:ix + na] = yd
            p[ix + na:iu] = -self.u_op
            self._started = True
            self._d = 0.0
        else:
            if bad or self.disturbance:
                # one-step prediction y(k|k-1) from the history still in p (with the
                # current disturbance estimate: the model runs on y - d)
                y_pred = (float(self._A0.dot(p[ix:iu])) + self._B0 * u_prev
                          + self._d * self._one_m_sa)
                if bad:
                    yd = y_pred
                else:
                    yd = yv - self.y_op
                    if self._d_gate.accept(yd - y_pred):
                        self._d += self._Ld * (yd - y_pred)
                    else:   # one spike must not become a disturbance estimate (x 1/(1-sum a))
                        outlier = True
            else:
                yd = yv - self.y_op
            if na == 2:
                p[ix + 1] = p[ix]
            elif na > 2:
                p[ix + 1:ix + na] = p[ix:ix + na - 1]
            p[ix] = yd
            if iu > ix + na:
                if iu > ix + na + 1:
                    p[ix + na + 1:iu] = p[ix + na:iu - 1]
                p[ix + na] = u_prev
        p[iu] = u_prev
        if self.disturbance:
            # Y = Psi (x - d e_y) + ... + d: folded into the reference, T - d (1 - Psi e_y)
            p[:Hp] -= self.y_op
            p[:Hp] -= self._d * self._wd
        elif self.y_op != 0.0:
            p[:Hp] -= self.y_op
        if bad:
            self.info = StepInfo(status="bad_measurement", fallback=True)
            return self._hold()
        u = self._solve(p, u_prev)
        if u != u:  # NaN from an absurd (huge but finite) measurement: hold
            self.info = StepInfo(status="fallback", fallback=True)
            return self._hold()
        if outlier:
            self.info.extra["outlier"] = True
        self._u_last = u
        return u

    def _solve(self, p: Array, u_prev: float) -> float:
        """Move of this step (absolute command [V], clipped); sets :attr:`info`."""
        umin, umax, uop = self.u_min, self.u_max, self.u_op
        if not self.constrained:
            u = u_prev + float(self._K0.dot(p)) + uop
            self.info = StepInfo(status="unconstrained")
            return min(max(u, umin), umax)
        if self._solver_stale:
            c = self._Cchk @ p
            if (c >= self._clo).all() and (c <= self._chi).all():
                if self._light:
                    self._vkey = self._free_key  # warm start of the next box solve
                self.info = StepInfo(status="fast_path", fast_path=True)
                return min(max(u_prev + float(self._K0.dot(p)) + uop, umin), umax)
            self._refresh_solver()
        if self._light:
            t0 = time.perf_counter()
            qv = self._Fv @ p
            if not math.isfinite(qv.sum()):  # non-finite data
                return math.nan
            v, self._vkey, it = solve_box_qp(self._Pv, qv, self._vlo, self._vhi, self._vkey)
            active = tuple(i for i in range(self.Hu) if self._vkey[i] != 0)
            fast = not active  # the unconstrained optimum was feasible
            self.info = StepInfo(status="fast_path" if fast else "solved", iterations=it,
                                 solve_time=time.perf_counter() - t0, fast_path=fast,
                                 active=active)
            return min(max(float(v[0]) + uop, umin), umax)
        box = self._box
        if box is not None:
            t0 = time.perf_counter()
            try:
                v0, reg, it = box.solve_first(p)
            except ValueError:  # non-finite data
                return math.nan
            dt = time.perf_counter() - t0
            fast = not reg.active
            self.info = StepInfo(status="fast_path" if fast else "solved", iterations=it,
                                 solve_time=dt, fast_path=fast, active=reg.active)
            return min(max(v0 + uop, umin), umax)
        c = self._Cchk @ p
        if (c >= self._clo).all() and (c <= self._chi).all():
            self.info = StepInfo(status="fast_path", fast_path=True)
            return min(max(u_prev + float(self._K0.dot(p)) + uop, umin), umax)
        if not np.all(np.isfinite(p)):
            return math.nan
        q = self._qbuf
        q[: self.Hu] = self._Fq @ p
        off = self._Lb @ p
        be = self._backend
        lo, hi = self._l0 - off, self._u0 - off
        be.update_vectors(q, lo, hi)
        sol = be.solve()
        extra: dict[str, Any] = {}
        if sol.status is QPStatus.SOLVED and sol.y is not None:
            err = self._certificate().bound(q, self._Aqp, lo, hi, sol.x, sol.y)
            if err <= CERTIFY_TOL:
                yv = sol.y
                act = tuple(np.flatnonzero(np.abs(yv) > 1e-9).tolist())
                self.info = StepInfo(status="solved", iterations=sol.iterations,
                                     solve_time=sol.solve_time, active=act,
                                     extra={"error_bound": err})
                return min(max(u_prev + float(sol.x[0]) + uop, umin), umax)
            extra["error_bound"] = err
        # not solved, or not accurate enough: the same QP with an exact dense solver
        ex = self._exact_solve(q, lo, hi)
        extra["solver_status"] = sol.status.value
        if ex.status is QPStatus.SOLVED:
            self.exact_completions += 1
            extra["exact_solver"] = ExactDenseBackend.name
            act = () if ex.y is None else tuple(np.flatnonzero(np.abs(ex.y) > 1e-9).tolist())
            self.info = StepInfo(status="solved", iterations=sol.iterations + ex.iterations,
                                 solve_time=sol.solve_time + ex.solve_time, active=act,
                                 extra=extra)
            if hasattr(be, "warm_start"):
                be.warm_start(x=ex.x, y=ex.y)   # the next iterative solve starts here
            return min(max(u_prev + float(ex.x[0]) + uop, umin), umax)
        # both solvers failed: the saturated unconstrained move, flagged
        self.info = StepInfo(status="fallback", iterations=sol.iterations,
                             solve_time=sol.solve_time + ex.solve_time, fallback=True,
                             extra=extra)
        return min(max(u_prev + float(self._K0.dot(p)) + uop, umin), umax)

    def _certificate(self) -> DualityCertificate:
        if self._cert is None or self._cert_version != self._qp_version:
            self._cert = DualityCertificate(self._Pqp)
            self._cert_version = self._qp_version
        return self._cert

    def _exact_solve(self, q: Array, lo: Array, hi: Array) -> Any:
        """The current QP (matrices of the current model) solved by DAQP."""
        if self._exact_be is None:
            self._exact_be = ExactDenseBackend(self._problem_now())
            self._exact_version = self._qp_version
        elif self._exact_version != self._qp_version:
            self._exact_be.update(P=self._Pqp, A=self._Aqp)
            self._exact_version = self._qp_version
        self._exact_be.update_vectors(q, lo, hi)
        return self._exact_be.solve()
