"""Condensed prediction matrices of the multiple-coincident-point MPC (Eq. 5.43-5.47).

For ``x(k+1) = A x(k) + B u(k)``, ``y = C x`` and input moves ``du(k+j|k)``, ``j < Hu``, with
the input held after the control horizon (``du(k+j|k) = 0`` for ``j >= Hu``), Eq. 5.43 gives

    X(k) = Psi x(k) + Upsilon u(k-1) + Theta dU(k),

``X = [x(k+1|k); ..; x(k+Hp|k)]``. Blocks (i = 1..Hp, j = 0..Hu-1):
``Psi_i = A^i``, ``Upsilon_i = sum_{l=0}^{i-1} A^l B``,
``Theta_ij = sum_{l=0}^{i-1-j} A^l B`` (zero when ``i - 1 < j``).

Deviation from the print (Eq. 5.44): the printed Theta ends its last row with ``B``; Eq. 5.43
(and the held input) give ``sum_{l=0}^{Hp-Hu} A^l B``, which is what is built here (they agree
only for ``Hp = Hu``). The output predictions use ``C`` on every block (Eq. 5.45 writes the
error against state predictions, which only makes sense through ``y = C x``), and the
prediction starts at ``k+1`` (Eq. 5.39-5.41 include ``y(k|k)``, which no move can change).

:func:`prediction_matrices` / :func:`output_prediction_matrices` / :func:`qp_matrices` are
the general (multi-input, multi-output) block form. The MPCs' SISO condensing has one home,
:func:`step_response` (numpy or CasADi): :meth:`Condensed.build` (a full law) and
:func:`step_response_condense` (:class:`StepResponseCondenser`, the adaptive MPC's rebuild;
the C export's symbolic rebuild) are views of it; the compiled copy for the per-step rebuild
is :mod:`~mpc_muscle.qp.step_response_kernel`, held equal to it in the tests, as
``Condensed.build`` is to the block form.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import positive_int
from .step_response_kernel import compiled_condense

Array = NDArray[np.float64]


def _check_horizons(Hp: int, Hu: int) -> tuple[int, int]:
    Hp = positive_int("Hp", Hp)
    Hu = positive_int("Hu", Hu)
    if Hu > Hp:
        raise ValueError(f"Hu must be in [1, Hp] = [1, {Hp}], got {Hu}")
    return Hp, Hu


def _check_AB(A: ArrayLike, B: ArrayLike) -> tuple[Array, Array]:
    Am = np.atleast_2d(np.asarray(A, dtype=float))
    Bm = np.asarray(B, dtype=float)
    if Bm.ndim == 1:
        Bm = Bm.reshape(-1, 1)
    nx = Am.shape[0]
    if Am.shape != (nx, nx) or Bm.ndim != 2 or Bm.shape[0] != nx:
        raise ValueError(f"A must be (nx, nx) and B (nx, nu); got {Am.shape} and {Bm.shape}")
    if not (np.all(np.isfinite(Am)) and np.all(np.isfinite(Bm))):
        raise ValueError("A and B must contain only finite values")
    return Am, Bm


def prediction_matrices(A: ArrayLike, B: ArrayLike, Hp: int,
                        Hu: int) -> tuple[Array, Array, Array]:
    """State prediction matrices ``Psi, Upsilon, Theta`` of Eq. 5.43-5.44.

    Parameters
    ----------
    A : array_like, shape ``(nx, nx)``
    B : array_like, shape ``(nx, nu)``
    Hp, Hu : int
        Prediction and control horizons [samples], ``1 <= Hu <= Hp``.

    Returns
    -------
    Psi : ndarray, shape ``(Hp nx, nx)``
    Upsilon : ndarray, shape ``(Hp nx, nu)``
    Theta : ndarray, shape ``(Hp nx, Hu nu)``
    """
    Am, Bm = _check_AB(A, B)
    Hp, Hu = _check_horizons(Hp, Hu)
    nx, nu = Bm.shape
    Psi = np.zeros((Hp * nx, nx))
    # S[i] = sum_{l=0}^{i-1} A^l B, i = 0..Hp (S[0] = 0)
    S = np.zeros((Hp + 1, nx, nu))
    Ap = np.eye(nx)
    for i in range(1, Hp + 1):
        S[i] = S[i - 1] + Ap @ Bm  # adds A^(i-1) B
        Ap = Am @ Ap
        Psi[(i - 1) * nx: i * nx] = Ap
    Upsilon = S[1:].reshape(Hp * nx, nu)
    Theta = np.zeros((Hp * nx, Hu * nu))
    for i in range(1, Hp + 1):
        for j in range(min(i, Hu)):
            Theta[(i - 1) * nx: i * nx, j * nu:(j + 1) * nu] = S[i - j]
    return Psi, Upsilon, Theta


def output_prediction_matrices(A: ArrayLike, B: ArrayLike, C: ArrayLike, Hp: int,
                               Hu: int) -> tuple[Array, Array, Array]:
    """Output prediction ``Y = Psi_y x(k) + Upsilon_y u(k-1) + Theta_y dU``: C on every block.

    Returns matrices of shapes ``(Hp ny, nx)``, ``(Hp ny, nu)``, ``(Hp ny, Hu nu)``, with
    ``Y = [y(k+1|k); ..; y(k+Hp|k)]``.
    """
    Psi, Ups, Th = prediction_matrices(A, B, Hp, Hu)
    Cm = np.atleast_2d(np.asarray(C, dtype=float))
    nx = Psi.shape[1]
    if Cm.shape[1] != nx:
        raise ValueError(f"C must have {nx} columns, got shape {Cm.shape}")
    Cbar = np.kron(np.eye(int(Hp)), Cm)
    return Cbar @ Psi, Cbar @ Ups, Cbar @ Th


def weights(name: str, w: ArrayLike, n: int, *, need_positive: bool = False) -> Array:
    """Per-step weights as a vector of length ``n`` (a scalar is repeated).

    Raises ``ValueError`` naming ``name`` for a wrong length, a negative or non-finite weight,
    or (``need_positive``) all weights zero.
    """
    a: Array = np.atleast_1d(np.asarray(w, dtype=float)).ravel()
    if a.size == 1:
        a = np.full(n, float(a[0]))
    if a.size != n:
        raise ValueError(f"{name} must be a scalar or have {n} entries (one per step), "
                         f"got {a.size}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name} must contain finite weights >= 0")
    if need_positive and not np.any(a > 0):
        raise ValueError(f"{name} must have at least one weight > 0")
    return a


def qp_matrices(Theta: ArrayLike, Q: ArrayLike, R: ArrayLike,
                eps: ArrayLike | None = None) -> tuple[Array, Array | None]:
    """``H = Theta^T Q Theta + R`` and ``G = 2 Theta^T Q eps`` (Eq. 5.47).

    Parameters
    ----------
    Theta : array_like, shape ``(Hp ny, Hu nu)``
        Output move matrix (see :func:`output_prediction_matrices`).
    Q : array_like, shape ``(Hp ny,)`` or ``(Hp ny, Hp ny)``
        Diagonal weights (vector) or full weight matrix.
    R : array_like, shape ``(Hu nu,)`` or ``(Hu nu, Hu nu)``
    eps : array_like, shape ``(Hp ny,)``, optional
        Error ``T - Psi x - Upsilon u(k-1)`` (Eq. 5.45); ``G`` is None when omitted.
    """
    Th = np.asarray(Theta, dtype=float)
    Qm = np.asarray(Q, dtype=float)
    Rm = np.asarray(R, dtype=float)
    Qm = np.diag(Qm) if Qm.ndim == 1 else Qm
    Rm = np.diag(Rm) if Rm.ndim == 1 else Rm
    H = Th.T @ Qm @ Th + Rm
    H = 0.5 * (H + H.T)
    G = None if eps is None else 2.0 * Th.T @ Qm @ np.asarray(eps, dtype=float)
    return H, G


@dataclass(frozen=True)
class Condensed:
    """Output prediction and QP matrices of one MPC design (Eq. 5.43-5.47).

    Attributes
    ----------
    Psi, Upsilon, Theta : ndarray
        Output prediction matrices, shapes ``(Hp, nx)``, ``(Hp, 1)``, ``(Hp, Hu)``.
    Q, R : ndarray
        Diagonal weights, shapes ``(Hp,)`` and ``(Hu,)``.
    H : ndarray, shape ``(Hu, Hu)``
        ``Theta^T Q Theta + R``.
    """

    Psi: Array
    Upsilon: Array
    Theta: Array
    Q: Array
    R: Array
    H: Array

    @classmethod
    def build(cls, A: ArrayLike, B: ArrayLike, C: ArrayLike, Hp: int, Hu: int,
              Q: ArrayLike, R: ArrayLike) -> Condensed:
        """Build for a SISO model with per-step weights ``Q(i)``, ``R(i)``.

        A view of :func:`step_response`, the one condensing of the MPCs (the full law's and
        the lean rebuild's alike), with ``H`` symmetrised; held equal to the general block
        form (:func:`output_prediction_matrices`, :func:`qp_matrices`) in the tests.
        """
        Am, Bm = _check_AB(A, B)
        Hp, Hu = _check_horizons(Hp, Hu)
        Cm = np.atleast_2d(np.asarray(C, dtype=float))
        if Bm.shape[1] != 1 or Cm.shape != (1, Am.shape[0]):
            raise ValueError(f"Condensed.build needs a SISO model: B (nx, 1) and C (1, nx), "
                             f"got {Bm.shape} and {Cm.shape}")
        Qv = weights("Q", Q, Hp, need_positive=True)
        Rv = weights("R", R, Hu)
        Psi, S, Th, H, _ = step_response(Am, Bm, Cm, Qv, Rv, Hu)
        return cls(Psi, S[1:, None], Th, Qv, Rv, 0.5 * (H + H.T))

    def epsilon(self, T: ArrayLike, x: ArrayLike, u_prev: float) -> Array:
        """``eps = T - Psi x - Upsilon u(k-1)`` (Eq. 5.45), shape ``(Hp,)``."""
        return (cast("Array", np.asarray(T, dtype=float) - self.Psi @ np.asarray(x, dtype=float)
                - self.Upsilon[:, 0] * float(u_prev)))

    def G(self, T: ArrayLike, x: ArrayLike, u_prev: float) -> Array:
        """``G = 2 Theta^T Q eps`` (Eq. 5.47), shape ``(Hu,)``."""
        return cast("Array", 2.0 * self.Theta.T @ (self.Q * self.epsilon(T, x, u_prev)))

    def unconstrained(self, T: ArrayLike, x: ArrayLike, u_prev: float) -> Array:
        """``dU = H^-1 G / 2`` (Eq. 5.48), shape ``(Hu,)``."""
        return cast(Array, np.linalg.solve(self.H, 0.5 * self.G(T, x, u_prev)))


@dataclass(frozen=True)
class StepResponse:
    """The condensed matrices of a SISO ARX-form model from its step response (frozen).

    Attributes
    ----------
    Psi : ndarray, shape ``(Hp, nx)``
        ``C A^i``, i = 1..Hp.
    S : ndarray, shape ``(Hp + 1,)``
        Step response ``S(0) = 0, S(1) .. S(Hp)``; ``Upsilon = S[1:]``, ``Theta_ij = S(i - j)``.
    Theta : ndarray, shape ``(Hp, Hu)``
    H : ndarray, shape ``(Hu, Hu)``
        ``Theta^T Q Theta + R``.
    ThQE : ndarray, shape ``(Hu, n_p)``
        ``Theta^T Q E`` with ``eps = E p`` (Eq. 5.45), ``p = [T; x; u(k-1); 1]``.
    """

    Psi: Array
    S: Array
    Theta: Array
    H: Array
    ThQE: Array


class StepResponseCondenser:
    """Lean condensing for models that change every step (the adaptive MPC).

    The matrices of :meth:`Condensed.build` plus ``Theta^T Q E``, by the compiled copy of
    :func:`step_response_condense` (the per-step rebuild's speed: ``nx`` is 1-4 here, where
    numpy calls on tiny arrays cost more than the arithmetic), or by that reference itself.

    Parameters
    ----------
    Hp, Hu : int
        Horizons [samples].
    Q, R : ndarray
        Per-step weights, shapes ``(Hp,)`` and ``(Hu,)``.
    n_p, ix, iu : int
        Parameter layout (see :mod:`~mpc_muscle.qp.mpc_qp`).
    """

    def __init__(self, Hp: int, Hu: int, Q: Array, R: Array, n_p: int, ix: int,
                 iu: int) -> None:
        self.Hp, self.Hu, self.Q, self.R = Hp, Hu, Q, R
        self.n_p, self.ix, self.iu = n_p, ix, iu
        i = np.arange(1, Hp + 1)[:, None]
        j = np.arange(Hu)[None, :]
        self._toep = np.maximum(i - j, 0)          # Theta_ij = S(i - j), S(0) = 0
        # writable copies: numba specialises on read-only arrays (another compiled version)
        self._Qv = np.array(np.broadcast_to(np.asarray(Q, dtype=float), (Hp,)))
        self._Rv = np.array(np.broadcast_to(np.asarray(R, dtype=float), (Hu,)))
        self._kernel: Any = None   # resolved at the first condense (numba loads there)
        self._kernel_tried = False

    def condense(self, A: Array, B: Array, C: Array) -> StepResponse | None:
        """Return the matrices for ``(A, B, C)``; None when they are not finite.

        Compiled (:mod:`~mpc_muscle.qp.step_response_kernel`) when numba imports, else
        :meth:`condense_numpy`, the reference.
        """
        if not self._kernel_tried:
            self.prepare()
        if self._kernel is None:
            return self.condense_numpy(A, B, C)
        Psi, S, Theta, H, ThQE = self._kernel(np.array(A, dtype=float), np.array(B[:, 0]),
                                              np.array(C[0], dtype=float),
                                              self._Qv, self._Rv, self.n_p, self.ix, self.iu,
                                              self.Hu)
        if not np.isfinite(H).all():
            return None
        return StepResponse(Psi, S, Theta, H, ThQE)

    def prepare(self, compiled: bool = True) -> None:
        """Compile (or load) the compiled kernel now, e.g. before a real-time loop starts.

        ``compiled=False`` keeps :meth:`condense_numpy`, the reference, for every condense.
        """
        self._kernel_tried = True
        self._kernel = compiled_condense() if compiled else None

    def condense_numpy(self, A: Array, B: Array, C: Array) -> StepResponse | None:
        """:meth:`condense` with numpy (:func:`step_response_condense`, the reference)."""
        Psi, S, Theta, H, ThQE = step_response_condense(
            A, B, C, self.Q, self.R, self.Hu, self.n_p, self.ix, self.iu)
        if not np.isfinite(H).all():
            return None
        return StepResponse(Psi, S, Theta, H, ThQE)


def step_response(A: Any, B: Any, C: Any, Q: Array, R: Array,
                  Hu: int) -> tuple[Any, Any, Any, Any, Any]:
    """``(Psi, S, Theta, H, Theta^T Q)`` of a SISO ``(A, B, C)`` from its step response.

    The one home of the MPCs' condensing (:meth:`Condensed.build`, :class:`StepResponse`):
    numpy arrays in, numpy out (``S`` shape ``(Hp + 1,)``); CasADi ``SX`` in, ``SX`` out
    (``S`` a column), as the C export's symbolic rebuild uses it. ``Psi_i = C A^i``,
    ``S(i) = sum_{l<i} C A^l B``, ``Theta_ij = S(i - j)``, ``H = Theta^T Q Theta + R``
    (Eq. 5.43-5.47, ``Hp`` the length of ``Q``). The compiled copy is
    :func:`~mpc_muscle.qp.step_response_kernel.condense_kernel`.
    """
    sym = isinstance(A, (ca.SX, ca.MX)) or isinstance(B, (ca.SX, ca.MX))
    Hp = int(np.size(Q))
    cA = C
    S: list[Any] = [0.0]
    rows = []
    for _ in range(Hp):
        S.append(S[-1] + (cA @ B)[0, 0])
        cA = cA @ A
        rows.append(cA)
    Psi = ca.vertcat(*rows) if sym else np.vstack(rows)
    Theta = ca.SX.zeros(Hp, Hu) if sym else np.zeros((Hp, Hu))
    for i in range(Hp):
        for j in range(min(i + 1, Hu)):
            Theta[i, j] = S[i + 1 - j]
    ThQ = Theta.T @ (ca.diag(ca.DM(Q)) if sym else np.diag(Q))
    H = ThQ @ Theta + (ca.diag(ca.DM(R)) if sym else np.diag(R))
    return Psi, (ca.vertcat(*S) if sym else np.array(S)), Theta, H, ThQ


def step_response_condense(A: Any, B: Any, C: Any, Q: Array, R: Array, Hu: int, n_p: int,
                           ix: int, iu: int) -> tuple[Any, Any, Any, Any, Any]:
    """``(Psi, S, Theta, H, Theta^T Q E)``: :func:`step_response` with ``eps = E p``.

    ``eps = T - Psi x(k) - Upsilon u(k-1)`` (Eq. 5.45) for ``p = [T; x(k); u(k-1); 1]``
    (``p[ix:iu]`` the state, ``p[iu]`` the past input); numpy or CasADi as
    :func:`step_response`.
    """
    Psi, S, Theta, H, ThQ = step_response(A, B, C, Q, R, Hu)
    sym = isinstance(Psi, (ca.SX, ca.MX))
    Hp = int(np.size(Q))
    E = ca.SX.zeros(Hp, n_p) if sym else np.zeros((Hp, n_p))
    E[:, :Hp] = np.eye(Hp)
    E[:, ix:iu] = -Psi
    E[:, iu] = -S[1:]
    return Psi, S, Theta, H, ThQ @ E


def check_hessian(cd: Condensed, R: Array) -> None:
    """``ValueError`` (naming the cause) unless ``cd.H`` is finite and positive definite."""
    H = cd.H
    ev = cast(Array, np.linalg.eigvalsh(H)) if np.all(np.isfinite(H)) else np.array([np.nan])
    if not np.all(np.isfinite(ev)):
        raise ValueError("model: the prediction matrices are not finite")
    if ev[0] <= 1e-12 * max(1.0, float(ev[-1])):
        raise ValueError(singular_hessian_message(cd, R, ev))


def singular_hessian_message(cd: Condensed, R: Array, ev: Array) -> str:
    """Why ``H = Theta^T Q Theta + R`` has no well-defined inverse, for an error message."""
    import math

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
