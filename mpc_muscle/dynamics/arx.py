"""ARX models in the thesis regression convention, as discrete state-space dynamics.

``y(k) = theta^T phi(k)``, ``phi(k) = [y(k-1) .. y(k-na), u(k-nk) .. u(k-nk-nb+1)]`` (SPEC
section 1), so the AR coefficients in theta have the opposite sign of the denominator
coefficients of ``G(z) = num(z) / den(z)``.

The state is the "ARX form" of SPEC section 3 (Eq. 5.50 for G3): the last ``na`` outputs and the
past inputs that ``y(k+1)`` still depends on,
``x(k) = [y(k) .. y(k-na+1), u(k-1) .. u(k-nk-nb+2)]``, built from measured signals only.
"""

from __future__ import annotations

import math
from functools import cached_property
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_array, finite_float, positive_float, positive_int
from ..exceptions import ModelError
from . import arx_interop
from .arx_layout import ThetaLayout, theta_layout
from .discrete import DiscreteModel

if TYPE_CHECKING:  # scipy.signal costs ~0.5 s to import, CasADi ~0.1 s: loaded where used
    import casadi as ca
    import scipy.signal as sig


class ARXHistory:
    """The ARX-form state of SPEC section 3 kept from measured outputs and applied inputs.

    ``x(k) = [y(k) .. y(k-na+1), u(k-1) .. u(k-nk-nb+2)]`` in deviations from the model's
    operating point. Every controller that predicts with an ARX model keeps one: before the
    first measurement it knows nothing; :meth:`start` puts the plant at rest at the first
    measurement (past outputs ``y(0)``, past inputs 0 V: SPEC section 11); :meth:`push` moves
    to the next sample.

    Parameters
    ----------
    model : ARX
        Orders and operating point.
    out : ndarray, shape ``(nx,)``, optional
        Storage to keep ``x`` in (e.g. a slice of a controller's parameter vector, so the
        state is written where the QP reads it); default a new array.
    """

    __slots__ = ("n_past_u", "na", "started", "u_op", "x", "y_op")

    def __init__(self, model: ARX, out: NDArray[np.float64] | None = None) -> None:
        self.na, self.n_past_u = model.na, model.n_past_u
        self.y_op, self.u_op = model.y_op, model.u_op
        nx = self.na + self.n_past_u
        if out is not None and out.shape != (nx,):
            raise ValueError(f"out must have shape ({nx},), got {out.shape}")
        self.x: NDArray[np.float64] = np.zeros(nx) if out is None else out
        self.started = False

    def reset(self) -> None:
        """Forget the history; the next sample is the first one."""
        self.started = False

    def start(self, yd: float) -> None:
        """Start at rest at the first measurement ``y(0) - y_op = yd`` [output unit, deviation].

        Past outputs ``yd``, past inputs 0 (absolute), i.e. ``-u_op`` in deviations.
        """
        na = self.na
        self.x[:na] = yd
        self.x[na:] = -self.u_op
        self.started = True

    def push(self, yd: float, ud_prev: float) -> None:
        """Advance to the next sample.

        ``y(k) - y_op = yd`` and the input applied from k-1 to k, ``u(k-1) - u_op = ud_prev``
        [deviations].
        """
        x, na, npu = self.x, self.na, self.n_past_u
        if na == 2:
            x[1] = x[0]
        elif na > 2:
            x[1:na] = x[: na - 1].copy()
        x[0] = yd
        if npu > 0:
            if npu > 1:
                x[na + 1: na + npu] = x[na: na + npu - 1].copy()
            x[na] = ud_prev


class ARX(DiscreteModel):
    """ARX model ``y(k) = sum_i a_i y(k-i) + sum_j b_j u(k-nk-j+1)`` (Eq. 4.18, 5.2, 5.50).

    Parameters
    ----------
    theta : array_like, shape ``(na + nb,)``
        ``[a_1 .. a_na, b_1 .. b_nb]``: AR coefficients (sign of the regression, i.e. minus the
        denominator coefficients) then input coefficients [output unit / input unit].
    na, nb : int
        Numbers of AR and input coefficients (``na >= 1``, ``nb >= 1``).
    nk : int
        Input delay in samples (``nk >= 1``: the models are strictly proper).
    Ts : float
        Sampling period [s].
    y_op, u_op : float
        Operating point: ``y - y_op = G (u - u_op)`` (SPEC section 2); default 0.
    name : str
        Name of the CasADi Function.
    input_unit, output_unit : str
        Units, for display (default V and mm).

    Notes
    -----
    State space: ``x(k+1) = A x(k) + B (u(k) - u_op)``, ``y(k) = C x(k) + y_op`` with the
    ARX-form state of deviations; with no operating point the state holds the signals themselves.
    """

    Ts: float
    #: signal names (python-control's ``input_labels`` / ``output_labels``)
    input_name: str = "u"
    output_name: str = "y"

    def __init__(self, theta: ArrayLike, na: int, nb: int, nk: int, Ts: float,
                 *, y_op: float = 0.0, u_op: float = 0.0, name: str = "arx",
                 input_unit: str = "V", output_unit: str = "mm") -> None:
        self.na = positive_int("na", na)
        self.nb = positive_int("nb", nb)
        self.nk = positive_int("nk", nk)
        self.Ts = positive_float("Ts", Ts, "s")
        th = finite_array("theta", theta)
        if th.shape != (self.na + self.nb,):
            raise ValueError(f"theta must have na + nb = {self.na + self.nb} entries, "
                             f"got {th.size}")
        if np.all(th[self.na:] == 0.0):
            raise ModelError("theta: the input coefficients b_1 .. b_nb are all zero "
                             "(the model has no input)")
        self.theta = th
        self.theta.setflags(write=False)
        self.y_op = finite_float("y_op", y_op, output_unit)
        self.u_op = finite_float("u_op", u_op, input_unit)
        self.name = name
        self.input_unit = input_unit
        self.output_unit = output_unit
        self.n_past_u = max(self.nk + self.nb - 2, 0)
        self.nx = self.na + self.n_past_u
        self.nu = 1
        self._a = [float(v) for v in th[: self.na]]
        self._b = [float(v) for v in th[self.na:]]

    # -- constructors -------------------------------------------------------------------------
    @classmethod
    def from_tf(cls, num: ArrayLike, den: ArrayLike, Ts: float, **kwargs: Any) -> ARX:
        """Build from ``G(z) = num(z) / den(z)``, coefficients in descending powers of z.

        Parameters
        ----------
        num, den : array_like
            Numerator and denominator coefficients (scipy / MATLAB convention). ``den[0]``
            must be non-zero; the model must be strictly proper (``deg num < deg den``).
        Ts : float
            Sampling period [s].
        **kwargs
            Passed to :class:`ARX` (``y_op``, ``u_op``, ``name``, units).
        """
        n = finite_array("num", num, min_len=1)
        d = finite_array("den", den, min_len=2)
        if d[0] == 0.0:
            raise ValueError("den: the leading coefficient den[0] must be non-zero "
                             "(descending powers of z)")
        n = np.trim_zeros(n, "f")
        if n.size == 0:
            raise ModelError("num: all numerator coefficients are zero")
        if n.size >= d.size:
            raise ModelError(f"num: the model must be strictly proper (deg num < deg den), "
                             f"got deg num = {n.size - 1}, deg den = {d.size - 1}")
        na = d.size - 1
        d = d / d[0]
        n = n / np.asarray(den, dtype=float)[0]
        # numerator in powers of z^-1: num padded to length na + 1 gives [n_0 .. n_na]
        padded = np.concatenate([np.zeros(d.size - n.size), n])
        nz = np.nonzero(padded)[0]
        nk = int(nz[0])
        nb = int(nz[-1]) - nk + 1
        theta = np.concatenate([0.0 - d[1:], padded[nk: nk + nb]]) + 0.0  # no -0.0
        return cls(theta, na, nb, nk, Ts, **kwargs)

    @classmethod
    def from_theta(cls, theta: ArrayLike, na: int, nb: int, nk: int, Ts: float,
                   **kwargs: Any) -> ARX:
        """Build from the regression vector ``theta = [a_1 .. a_na, b_1 .. b_nb]``."""
        return cls(theta, na, nb, nk, Ts, **kwargs)

    @classmethod
    def from_dlti(cls, system: sig.dlti | Any, **kwargs: Any) -> ARX:
        """Build from a SISO ``scipy.signal.dlti`` (any representation) or python-control system."""
        return arx_interop.arx_from_dlti(cls, system, **kwargs)

    @classmethod
    def from_control(cls, system: Any, na: int | None = None, nb: int | None = None,
                     nk: int | None = None, y_op: float | None = None,
                     u_op: float | None = None, name: str | None = None, **kwargs: Any) -> ARX:
        """Build from a discrete SISO python-control system (:func:`.arx_interop.from_control`)."""
        return arx_interop.from_control(cls, system, na, nb, nk, y_op, u_op, name, **kwargs)

    def with_theta(self, theta: ArrayLike) -> ARX:
        """Return a copy with new parameters (same orders, Ts, operating point)."""
        return ARX(theta, self.na, self.nb, self.nk, self.Ts, y_op=self.y_op, u_op=self.u_op,
                   name=self.name, input_unit=self.input_unit, output_unit=self.output_unit)

    # -- transfer function and analysis ---------------------------------------------------------
    @property
    def a(self) -> NDArray[np.float64]:
        """AR coefficients ``[a_1 .. a_na]`` (regression sign), shape ``(na,)``."""
        return cast("NDArray[np.float64]", self.theta[: self.na].copy())

    @property
    def b(self) -> NDArray[np.float64]:
        """Input coefficients ``[b_1 .. b_nb]``, shape ``(nb,)``."""
        return cast("NDArray[np.float64]", self.theta[self.na:].copy())

    @property
    def den(self) -> NDArray[np.float64]:
        """Denominator (descending powers of z) ``z^n - a_1 z^(n-1) - ..``, n = max(na, nk+nb-1)."""
        n = max(self.na, self.nk + self.nb - 1)
        d = np.zeros(n + 1)
        d[0] = 1.0
        d[1: self.na + 1] = -self.theta[: self.na]
        return d

    @property
    def num(self) -> NDArray[np.float64]:
        """Numerator, descending powers of z, same length as :attr:`den`."""
        n = max(self.na, self.nk + self.nb - 1)
        c = np.zeros(n + 1)
        c[self.nk: self.nk + self.nb] = self.theta[self.na:]
        return c

    @cached_property
    def poles(self) -> NDArray[np.complex128]:
        """Poles of ``G(z)`` (roots of the AR polynomial), sorted by decreasing modulus."""
        p = np.roots(np.concatenate([[1.0], -self.theta[: self.na]]))
        p = p[np.argsort(-np.abs(p), kind="stable")]
        return cast(NDArray[np.complex128],
                    p if np.any(np.abs(p.imag) > 0) else p.real.astype(complex))

    @property
    def is_stable(self) -> bool:
        """True when every pole lies strictly inside the unit circle."""
        return bool(np.all(np.abs(self.poles) < 1.0))

    @property
    def dc_gain(self) -> float:
        """Static gain ``G(1) = sum b / (1 - sum a)`` [output unit / input unit].

        ``inf`` (signed) for a model with a pole at z = 1.
        """
        s = 1.0 - sum(self._a)
        g = sum(self._b)
        if s == 0.0:
            return math.copysign(math.inf, g)
        return g / s

    def reach(self, u_min: float, u_max: float) -> tuple[float, float]:
        """Steady outputs for constant inputs in ``[u_min, u_max]`` [input unit], ``(lo, hi)``.

        ``y_op + G(1) (u - u_op)`` at the bounds [output unit]; ``(-inf, inf)`` for a model
        that is not stable (no steady state, or an integrator that reaches everything).
        """
        lo_u = finite_float("u_min", u_min, self.input_unit)
        hi_u = finite_float("u_max", u_max, self.input_unit, lo=lo_u)
        g = self.dc_gain
        if not self.is_stable or not math.isfinite(g):
            return -math.inf, math.inf
        a, b = self.y_op + g * (lo_u - self.u_op), self.y_op + g * (hi_u - self.u_op)
        return (a, b) if a <= b else (b, a)

    def step_response(self, n_steps: int) -> NDArray[np.float64]:
        """Unit-step response ``S(1) .. S(n_steps)`` of the deviation model, ``(n_steps,)``."""
        n_steps = positive_int("n_steps", n_steps)
        import scipy.signal as sig

        step = sig.lfilter(self.num, self.den, np.ones(n_steps + 1))
        return cast("NDArray[np.float64]", step[1:])

    def to_dlti(self) -> sig.dlti:
        """``scipy.signal.dlti`` transfer function ``num / den`` with ``dt = Ts``."""
        import scipy.signal as sig

        return sig.dlti(np.trim_zeros(self.num, "f"), self.den, dt=self.Ts)

    def to_control(self) -> Any:
        """``control.TransferFunction``, ``dt = Ts`` (:func:`.arx_interop.to_control`)."""
        return arx_interop.to_control(self)

    # -- state space (ARX form) -----------------------------------------------------------------
    @cached_property
    def A(self) -> NDArray[np.float64]:
        """ARX-form state matrix, shape ``(nx, nx)``."""
        A = np.zeros((self.nx, self.nx))
        B = np.zeros((self.nx, 1))
        self.fill_matrices(self.theta, A, B)
        A.setflags(write=False)
        return A

    @cached_property
    def B(self) -> NDArray[np.float64]:
        """ARX-form input matrix, shape ``(nx, 1)``."""
        A = np.zeros((self.nx, self.nx))
        B = np.zeros((self.nx, 1))
        self.fill_matrices(self.theta, A, B)
        B.setflags(write=False)
        return B

    @cached_property
    def theta_layout(self) -> ThetaLayout:
        """Where theta enters the ARX-form ``A`` and ``B`` (:class:`.arx_layout.ThetaLayout`)."""
        return theta_layout(self.na, self.nb, self.nk)

    def fill_matrices(self, theta: ArrayLike, A: NDArray[np.float64],
                      B: NDArray[np.float64]) -> None:
        """Write the ARX-form ``A`` ``(nx, nx)`` and ``B`` ``(nx, 1)`` of ``theta``, in place.

        ``theta`` has the same orders as this model; the result goes into the given arrays. The
        shift structure (ones below the first row) is written too, so the arrays need
        not be prepared; the adaptive MPC calls this every step with a fresh estimate.
        """
        A[...] = 0.0
        B[...] = 0.0
        self.theta_layout.write(np.asarray(theta, dtype=float), A, B)

    def regressor(self, x: ArrayLike, u: float) -> NDArray[np.float64]:
        """Return ``phi`` with ``y(k+1) = theta^T phi``, shape ``(na + nb,)``.

        Built from the ARX-form state ``x(k)`` and the input ``u(k)`` (deviations):
        ``[y(k) .. y(k-na+1), u(k+1-nk) .. u(k+2-nk-nb)]``.
        """
        xv = np.asarray(x, dtype=float)
        na, nb, nk = self.na, self.nb, self.nk
        us = np.concatenate([[float(u)], xv[na:]])   # u(k), u(k-1), ..
        return np.concatenate([xv[:na], us[nk - 1: nk - 1 + nb]])

    @cached_property
    def C(self) -> NDArray[np.float64]:
        """Output matrix, shape ``(1, nx)``: ``y(k) = x_0(k)``."""
        C = np.zeros((1, self.nx))
        C[0, 0] = 1.0
        C.setflags(write=False)
        return C

    def state_from_history(self, y_past: ArrayLike, u_past: ArrayLike) -> NDArray[np.float64]:
        """ARX-form state of deviations from measured signals.

        Parameters
        ----------
        y_past : array_like, shape ``(na,)``
            ``[y(k), y(k-1), .., y(k-na+1)]`` [output unit].
        u_past : array_like, shape ``(n_past_u,)``
            ``[u(k-1), .., u(k-nk-nb+2)]`` [input unit].
        """
        yp = finite_array("y_past", y_past)
        up = finite_array("u_past", u_past)
        if yp.shape != (self.na,) or up.shape != (self.n_past_u,):
            raise ValueError(f"y_past must have {self.na} and u_past {self.n_past_u} entries")
        return np.concatenate([yp - self.y_op, up - self.u_op])

    # -- DiscreteModel ------------------------------------------------------------------------
    @property
    def params(self) -> NDArray[np.float64]:
        """Parameter vector ``theta = [a_1 .. a_na, b_1 .. b_nb]``, shape ``(na + nb,)``."""
        return np.asarray(self.theta, dtype=float)

    def step_expression(self, x: ca.SX, u: ca.SX, p: ca.SX | ca.DM) -> ca.SX:
        """Return the symbolic ARX-form step ``x(k+1)`` (deviations), shape ``(nx, 1)``.

        ``x`` ``(nx, 1)``, ``u`` ``(1, 1)``, ``p = theta`` ``(na + nb, 1)``, symbolic or numeric
        (a ``casadi.DM`` for fixed parameters).
        """
        na, nb, nk = self.na, self.nb, self.nk
        y_next: ca.SX | float = 0
        for i in range(na):
            y_next = y_next + p[i] * x[i]
        for j in range(1, nb + 1):
            lag = j + nk - 2  # y(k+1) uses u(k - lag)
            src = u[0] if lag == 0 else x[na + lag - 1]
            y_next = y_next + p[na + j - 1] * src
        rows = [y_next] + [x[i] for i in range(na - 1)]
        if self.n_past_u > 0:
            rows += [u[0]] + [x[na + m] for m in range(self.n_past_u - 1)]
        import casadi as ca

        return ca.vertcat(*rows)

    def step_numpy(self, x: NDArray[np.float64], u: Any) -> NDArray[np.float64]:
        """One step ``x(k+1) = A x(k) + B u(k)`` (deviation variables)."""
        return self.A @ x + self.B[:, 0] * float(u)

    # -- simulation -----------------------------------------------------------------------------
    def simulate(self, u: ArrayLike, y0: ArrayLike | float | None = None,
                 u0: ArrayLike | float | None = None) -> NDArray[np.float64]:
        """Free-run simulation ``y(0) .. y(N-1)`` for inputs ``u(0) .. u(N-1)``.

        Parameters
        ----------
        u : array_like, shape ``(N,)``
            Input [input unit].
        y0 : float or array_like, optional
            Initial outputs: a scalar (the plant at rest at that output) or
            ``[y(0), y(-1), .., y(-na+1)]``. Default ``y_op``.
        u0 : float or array_like, optional
            Past inputs ``[u(-1), .., u(-nk-nb+1)]`` or a scalar (default ``u_op``: at rest).

        Returns
        -------
        y : ndarray, shape ``(N,)``
            ``y(k)`` [output unit]; ``y(0)`` equals the initial output.

        Notes
        -----
        With a scalar ``y0`` the past outputs ``y(-1) .. y(-na+1)`` equal ``y0`` too and the past
        inputs equal ``u0``: the rest state assumed by every controller (SPEC section 11).
        """
        U = finite_array("u", u)
        N = U.size
        yp = self._past(y0, self.na, "y0", self.y_op)
        up = self._past(u0, self.nk + self.nb - 1, "u0", self.u_op)
        y = np.empty(N)
        if N == 0:
            return y
        # y(0) is given; y(1) .. y(N-1) by lfilter started at k = 1 with initial conditions
        # from y(0), y(-1), .. and u(0), u(-1), .. (deviation variables).
        n = self.den.size - 1
        y_hist = np.concatenate([yp - self.y_op, np.full(max(n - yp.size, 0), yp[-1] - self.y_op)])
        u_hist = np.concatenate([[U[0] - self.u_op], up - self.u_op])
        u_hist = np.concatenate([u_hist, np.zeros(max(n - u_hist.size, 0))])[:n]
        import scipy.signal as sig

        zi = sig.lfiltic(self.num, self.den, y_hist[:n], u_hist)
        y[0] = yp[0]
        if N > 1:
            y[1:] = sig.lfilter(self.num, self.den, U[1:] - self.u_op, zi=zi)[0] + self.y_op
        return y

    def predict_one_step(self, u: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """One-step-ahead prediction ``yhat(k) = theta^T phi(k)`` from measured ``y`` and ``u``.

        The first ``max(na, nk + nb - 1)`` samples lack a full regressor and are returned equal
        to the measurement.
        """
        U = finite_array("u", u) - self.u_op
        Y = finite_array("y", y) - self.y_op
        if U.shape != Y.shape:
            raise ValueError(f"u and y must have the same length, got {U.size} and {Y.size}")
        num = np.concatenate([[0.0], self.theta[: self.na]])
        import scipy.signal as sig

        yhat = sig.lfilter(num, [1.0], Y) + sig.lfilter(self.num, [1.0], U)
        start = max(self.na, self.nk + self.nb - 1)
        yhat[:start] = Y[:start]
        return cast("NDArray[np.float64]", yhat + self.y_op)

    @staticmethod
    def _past(v: ArrayLike | float | None, n: int, name: str, default: float
              ) -> NDArray[np.float64]:
        if v is None:
            return np.full(max(n, 1), default)
        a: NDArray[np.float64] = np.atleast_1d(np.asarray(v, dtype=float))
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite")
        if a.size == 1:
            return np.full(max(n, 1), float(a[0]))
        if a.size != n:
            raise ValueError(f"{name} must be a scalar or have {n} entries, got {a.size}")
        return a

    def __repr__(self) -> str:
        return (f"ARX(na={self.na}, nb={self.nb}, nk={self.nk}, Ts={self.Ts:g}, "
                f"theta={np.array2string(self.theta, precision=5)})")
