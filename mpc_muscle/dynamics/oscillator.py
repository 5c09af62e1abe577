"""Bouc-Wen hysteretic oscillator of the Noel-Schoukens benchmark, integrated by fixed-step RK4.

The continuous system (Noel & Schoukens, "Hysteretic benchmark with a dynamic nonlinearity",
4TU.ResearchData, doi:10.4121/12967592; Schoukens & Noel, IFAC World Congress 2017, pp. 448-453)
is a single-degree-of-freedom oscillator with a Bouc-Wen restoring force ``z``::

    m_L y'' + c_L y' + k_L y + z = u
    z' = alpha y' - beta (gamma |y'| |z|^(nu-1) z + delta y' |z|^nu)

with force ``u`` [N], displacement ``y`` [m] and hysteretic force ``z`` [N]. The state is
``x = [y, y', z]`` ([m, m/s, N]).

The discrete model (:class:`BoucWenOscillator`) is one classical RK4 step of size ``h`` whose
input is the force at the start, the middle and the end of the step,
``u = [u(t), u(t + h/2), u(t + h)]``; this lets :meth:`BoucWenOscillator.simulate` feed a smooth,
band-limited upsampling of a data-rate force record (the benchmark data are sampled at 750 Hz,
integrated at 15 kHz).

For identification with CasADi + IPOPT the parameter vector
``p = [m_L, c_L, k_L, alpha, beta, gamma, delta, nu]`` is an input of every CasADi Function, and
a smooth ``|x| ~ sqrt(x^2 + eps^2)`` variant is available (``smooth_eps``).

The parameters and the linearisation live in :mod:`~.oscillator_parameters`, the input
interpolation in :mod:`~.upsampling`; both are re-exported here.
"""

from __future__ import annotations

import math
from dataclasses import fields
from functools import cached_property
from typing import Any, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_array, finite_float, one_of, positive_float, positive_int
from .discrete import DiscreteModel
from .oscillator_parameters import (
    PARAM_NAMES,
    PARAM_UNITS,
    OscillatorLinearisation,
    OscillatorParameters,
)
from .upsampling import INTERP_METHODS, half_step_samples, upsample_input

__all__ = ["INTERP_METHODS", "PARAM_NAMES", "PARAM_UNITS", "BoucWenOscillator",
           "OscillatorLinearisation", "OscillatorParameters", "upsample_input"]

# Data-rate intervals per CasADi call in ``simulate``: building ``mapaccum(N)`` grows faster
# than linearly in N (about 9 s for N = 153000), so long records are run in chunks.
_CHUNK = 1000


def _abs_sym(v: Any, eps: float | None) -> Any:
    return ca.fabs(v) if eps is None else ca.sqrt(v * v + eps * eps)


def _abs_num(v: float, eps: float | None) -> float:
    return abs(v) if eps is None else math.sqrt(v * v + eps * eps)


class BoucWenOscillator(DiscreteModel):
    """Bouc-Wen oscillator of the Noel-Schoukens benchmark, one RK4 step per sample.

    Continuous dynamics, state ``x = [y, y', z]`` ([m, m/s, N]), force ``u`` [N]::

        m_L y'' + c_L y' + k_L y + z = u
        z' = alpha y' - beta (gamma |y'| |z|^(nu-1) z + delta y' |z|^nu)

    Discrete step (classical RK4, step ``h = Ts``) with ``u = [u(t), u(t+h/2), u(t+h)]``::

        k1 = f(x, u0), k2 = f(x + h/2 k1, u_mid), k3 = f(x + h/2 k2, u_mid), k4 = f(x + h k3, u1)
        x(t + h) = x + h/6 (k1 + 2 k2 + 2 k3 + k4)

    Parameters
    ----------
    parameters : OscillatorParameters, optional
        Physical parameters (default: the benchmark's true values m_L = 2 kg, c_L = 10 N s/m,
        k_L = 5e4 N/m, alpha = 5e4 N/m, beta = 1e3 1/m, gamma = 0.8, delta = -1.1, nu = 1).
    Ts : float
        RK4 step ``h`` of :attr:`casadi_function` and :meth:`step_numpy` [s] (default 1/15000 s,
        the benchmark's integration rate). :meth:`simulate` uses its own ``fs_data, upsample``.
    smooth_eps : tuple of float, optional
        ``(eps_v, eps_z)`` [m/s, N]: replace ``|y'|`` by ``sqrt(y'^2 + eps_v^2)`` and ``|z|`` by
        ``sqrt(z^2 + eps_z^2)`` so that every derivative exists (for gradient-based fitting).
        Default ``None``: exact ``|.|``.
    name : str
        Name of the CasADi step Function.

    Attributes
    ----------
    nx : int
        3 (``[y, y', z]``).
    nu : int
        3, the input *dimension* ``[u(t), u(t+h/2), u(t+h)]`` (not the Bouc-Wen exponent, which
        is ``parameters.nu``).

    Notes
    -----
    With exact ``|.|`` and ``nu = 1`` (the benchmark), the terms are written
    ``if_else(nu == 1, z, |z|^(nu-1) z)`` and ``if_else(nu == 1, |z|, |z|^nu)`` so that the
    Jacobian of the CasADi Function is finite at ``z = 0`` (``d/dz (|z|^0 z)`` would otherwise
    evaluate ``0 * inf``); at ``y' = 0`` and ``z = 0`` CasADi uses the subgradient 0 of ``|.|``.
    Derivatives with respect to ``nu`` at ``z = 0`` exist only with ``smooth_eps``.
    """

    Ts: float
    nx = 3
    nu = 3

    def __init__(self, parameters: OscillatorParameters | None = None, *,
                 Ts: float = 1.0 / 15000.0, smooth_eps: tuple[float, float] | None = None,
                 name: str = "bw_oscillator_rk4") -> None:
        if parameters is None:
            parameters = OscillatorParameters()
        if not isinstance(parameters, OscillatorParameters):
            raise ValueError("parameters must be an OscillatorParameters, got "
                             f"{type(parameters).__name__}")
        self.parameters = parameters
        self.Ts = positive_float("Ts", Ts, "s")
        if smooth_eps is not None:
            if len(smooth_eps) != 2:
                raise ValueError("smooth_eps must be a pair (eps_v [m/s], eps_z [N]), got "
                                 f"{smooth_eps!r}")
            smooth_eps = (positive_float("smooth_eps[0] (eps_v)", smooth_eps[0], "m/s"),
                          positive_float("smooth_eps[1] (eps_z)", smooth_eps[1], "N"))
        self.smooth_eps = smooth_eps
        self.name = name
        self._p = parameters.as_vector()
        self._p.setflags(write=False)
        self._fn_cache: dict[tuple[str, float, int], ca.Function] = {}

    def __repr__(self) -> str:
        vals = ", ".join(f"{f.name}={getattr(self.parameters, f.name):g}"
                         for f in fields(self.parameters))
        return f"BoucWenOscillator({vals}, Ts={self.Ts:g}, smooth_eps={self.smooth_eps})"

    @property
    def params(self) -> NDArray[np.float64]:
        """``p = [m_L, c_L, k_L, alpha, beta, gamma, delta, nu]``, shape ``(8,)``, SI units."""
        return self._p

    def with_params(self, p: ArrayLike) -> BoucWenOscillator:
        """Return a copy with parameter vector ``p`` (shape ``(8,)``).

        The copy has the same ``Ts`` and ``smooth_eps``.
        """
        return BoucWenOscillator(OscillatorParameters.from_vector(p), Ts=self.Ts,
                                 smooth_eps=self.smooth_eps, name=self.name)

    # -- continuous dynamics ------------------------------------------------------------------
    def _rhs_sym(self, x: Any, u: Any, p: Any) -> Any:
        m, c, k, alpha, beta, gamma, delta, nu = (p[i] for i in range(8))
        v, z = x[1], x[2]
        if self.smooth_eps is None:
            az = ca.fabs(z)
            zn1z = ca.if_else(nu == 1, z, az ** (nu - 1) * z)
            zn = ca.if_else(nu == 1, az, az ** nu)
            av = ca.fabs(v)
        else:
            az = _abs_sym(z, self.smooth_eps[1])
            zn1z = az ** (nu - 1) * z
            zn = az ** nu
            av = _abs_sym(v, self.smooth_eps[0])
        zdot = alpha * v - beta * (gamma * av * zn1z + delta * v * zn)
        return ca.vertcat(v, (u - c * v - k * x[0] - z) / m, zdot)

    def _rhs_num(self, y: float, v: float, z: float, u: float) -> tuple[float, float, float]:
        m, c, k, alpha, beta, gamma, delta, nu = self._pf
        eps = self.smooth_eps
        if eps is None:
            az = abs(z)
            if nu == 1.0:
                zn1z, zn = z, az
            else:
                zn1z, zn = az ** (nu - 1) * z, az ** nu
            av = abs(v)
        else:
            az = _abs_num(z, eps[1])
            zn1z, zn = az ** (nu - 1) * z, az ** nu
            av = _abs_num(v, eps[0])
        zdot = alpha * v - beta * (gamma * av * zn1z + delta * v * zn)
        return v, (u - c * v - k * y - z) / m, zdot

    @cached_property
    def _pf(self) -> tuple[float, ...]:
        return tuple(float(e) for e in self._p)

    def continuous_rhs(self, x: ArrayLike, u: float) -> NDArray[np.float64]:
        """Time derivative ``x' = f_c(x, u)`` with the model's parameters (numpy).

        Parameters
        ----------
        x : array_like, shape ``(3,)``
            State ``[y, y', z]`` [m, m/s, N].
        u : float
            Force [N].

        Returns
        -------
        xdot : ndarray, shape ``(3,)``
            ``[y', y'', z']`` [m/s, m/s^2, N/s].
        """
        xa = finite_array("x", x)
        if xa.shape != (3,):
            raise ValueError(f"x must have shape (3,) [m, m/s, N], got {xa.shape}")
        uf = finite_float("u", u, "N")
        return np.array(self._rhs_num(float(xa[0]), float(xa[1]), float(xa[2]), uf))

    @cached_property
    def continuous_function(self) -> ca.Function:
        """``casadi.Function(name + '_rhs', [x(3), u(1), p(8)], [xdot(3)])``, built once."""
        x = ca.SX.sym("x", 3)
        u = ca.SX.sym("u")
        p = ca.SX.sym("p", len(PARAM_NAMES))
        return ca.Function(self.name + "_rhs", [x, u, p], [self._rhs_sym(x, u, p)],
                           ["x", "u", "p"], ["xdot"])

    # -- RK4 step -----------------------------------------------------------------------------
    def _rk4_sym(self, x: Any, u0: Any, um: Any, u1: Any, p: Any, h: float) -> Any:
        k1 = self._rhs_sym(x, u0, p)
        k2 = self._rhs_sym(x + (h / 2) * k1, um, p)
        k3 = self._rhs_sym(x + (h / 2) * k2, um, p)
        k4 = self._rhs_sym(x + h * k3, u1, p)
        return x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)

    def step_expression(self, x: ca.SX, u: ca.SX, p: ca.SX) -> ca.SX:
        """Return one symbolic RK4 step of size ``Ts``: ``x(t + Ts)`` [m, m/s, N], ``(3, 1)``.

        ``x = [y, y', z]`` ``(3, 1)``, ``u = [u(t), u(t + Ts/2), u(t + Ts)]`` [N] ``(3, 1)``,
        ``p`` ``(8, 1)`` as :attr:`params` (SI units).
        """
        return cast("ca.SX", self._rk4_sym(x, u[0], u[1], u[2], p, self.Ts))

    def step_numpy(self, x: NDArray[np.float64], u: Any) -> NDArray[np.float64]:
        """One RK4 step of size ``Ts`` with the model's parameters.

        Parameters
        ----------
        x : ndarray, shape ``(3,)``
            State ``[y, y', z]`` at ``t`` [m, m/s, N].
        u : float or array_like, shape ``(3,)``
            ``[u(t), u(t + Ts/2), u(t + Ts)]`` [N]; a scalar is held over the step.

        Returns
        -------
        x_next : ndarray, shape ``(3,)``
            State at ``t + Ts``.
        """
        ua = np.asarray(u, dtype=float).ravel()
        if ua.size == 1:
            u0 = um = u1 = float(ua[0])
        elif ua.size == 3:
            u0, um, u1 = float(ua[0]), float(ua[1]), float(ua[2])
        else:
            raise ValueError(f"u must be a scalar or [u(t), u(t+h/2), u(t+h)] [N], "
                             f"got shape {np.shape(u)}")
        return np.array(self._rk4_num(float(x[0]), float(x[1]), float(x[2]),
                                      u0, um, u1, self.Ts))

    def _rk4_num(self, y: float, v: float, z: float, u0: float, um: float, u1: float,
                 h: float) -> tuple[float, float, float]:
        f = self._rhs_num
        h2 = h / 2
        a1, b1, c1 = f(y, v, z, u0)
        a2, b2, c2 = f(y + h2 * a1, v + h2 * b1, z + h2 * c1, um)
        a3, b3, c3 = f(y + h2 * a2, v + h2 * b2, z + h2 * c2, um)
        a4, b4, c4 = f(y + h * a3, v + h * b3, z + h * c3, u1)
        h6 = h / 6
        return (y + h6 * (a1 + 2 * a2 + 2 * a3 + a4),
                v + h6 * (b1 + 2 * b2 + 2 * b3 + b4),
                z + h6 * (c1 + 2 * c2 + 2 * c3 + c4))

    # -- data-rate simulation -----------------------------------------------------------------
    def data_rate_function(self, fs_data: float = 750.0, upsample: int = 20) -> ca.Function:
        """``upsample`` RK4 steps of one data interval as a CasADi Function.

        ``casadi.Function(name + '_x{upsample}', [x(3), U(2 upsample + 1), p(8)], [x_next(3)])``
        with step ``h = 1 / (fs_data upsample)`` and ``U[j] = u(t + j h / 2)``, ``j = 0 ..
        2 upsample`` (start, middles and ends of the sub-steps) [N]. Roll it out with
        ``mapaccum`` for a data-rate identification NLP.

        Parameters
        ----------
        fs_data : float
            Data sampling rate [Hz].
        upsample : int
            RK4 steps per data interval.
        """
        fs = positive_float("fs_data", fs_data, "Hz")
        r = positive_int("upsample", upsample)
        return self._data_rate_function(fs, r)

    def _data_rate_function(self, fs: float, r: int) -> ca.Function:
        key = ("data", fs, r)
        if key not in self._fn_cache:
            self._fn_cache[key] = self._build_data_rate_function(fs, r)
        return self._fn_cache[key]

    def _build_data_rate_function(self, fs: float, r: int) -> ca.Function:
        h = 1.0 / (fs * r)
        x = ca.SX.sym("x", 3)
        U = ca.SX.sym("U", 2 * r + 1)
        p = ca.SX.sym("p", len(PARAM_NAMES))
        xk = x
        for j in range(r):
            xk = self._rk4_sym(xk, U[2 * j], U[2 * j + 1], U[2 * j + 2], p, h)
        return ca.Function(f"{self.name}_x{r}", [x, U, p], [xk], ["x", "U", "p"], ["x_next"])

    def _chunk_function(self, fs: float, r: int) -> ca.Function:
        key = ("chunk", fs, r)
        if key in self._fn_cache:
            return self._fn_cache[key]
        F = self._data_rate_function(fs, r).mapaccum(f"{self.name}_x{r}_chunk", _CHUNK)
        x0 = ca.MX.sym("x0", 3)
        U = ca.MX.sym("U", 2 * r + 1, _CHUNK)
        p = ca.MX.sym("p", len(PARAM_NAMES))
        fn = ca.Function(F.name(), [x0, U, p], [F(x0, U, ca.repmat(p, 1, _CHUNK))],
                         ["x0", "U", "p"], ["X"])
        self._fn_cache[key] = fn
        return fn

    def simulate_states(self, u: ArrayLike, fs_data: float = 750.0, upsample: int = 20,
                        interp: str = "fft", x0: ArrayLike | None = None,
                        backend: str = "casadi", *, periodic: bool = False,
                        warmup_periods: int = 0) -> NDArray[np.float64]:
        """States at the data rate for a data-rate force record (see :meth:`simulate`).

        Returns
        -------
        X : ndarray, shape ``(N, 3)``
            ``[y, y', z]`` at ``t = k / fs_data`` [m, m/s, N], ``k = 0 .. N-1`` (of the last
            period when ``warmup_periods > 0``).
        """
        uu = finite_array("u", u, "N", min_len=2)
        fs = positive_float("fs_data", fs_data, "Hz")
        r = positive_int("upsample", upsample)
        one_of("interp", interp, INTERP_METHODS)
        one_of("backend", backend, ("casadi", "numpy"))
        n_warm = positive_int("warmup_periods", warmup_periods, minimum=0)
        if n_warm > 0 and not periodic:
            raise ValueError("warmup_periods > 0 needs periodic=True (the record is repeated)")
        xs = self._as_state(x0)
        N = uu.size
        cols = half_step_samples(uu, r, interp, periodic=periodic, periods=n_warm + 1)
        n_int = cols.shape[0]  # periodic: N (n_warm + 1), else N - 1
        X = np.empty((n_int + 1, 3))
        X[0] = xs
        if backend == "numpy":
            h = 1.0 / (fs * r)
            x = (float(xs[0]), float(xs[1]), float(xs[2]))
            for k in range(n_int):
                row = cols[k]
                for j in range(r):
                    x = self._rk4_num(*x, row[2 * j], row[2 * j + 1], row[2 * j + 2], h)
                X[k + 1] = x
        else:
            self._run_casadi(cols, xs, fs, r, X)
        return X[n_int - N:n_int] if periodic else X[:N]

    def _run_casadi(self, cols: NDArray[np.float64], x0: NDArray[np.float64], fs: float,
                    r: int, X: NDArray[np.float64]) -> None:
        n_int = cols.shape[0]
        n_pad = -n_int % _CHUNK
        # C-order (n, 2r+1) memory is CasADi's column-major (2r+1, n): zero-copy buffers.
        U = np.ascontiguousarray(np.concatenate([cols, np.repeat(cols[-1:], n_pad, axis=0)])
                                 if n_pad else cols)
        buf, f_eval = self._chunk_function(fs, r).buffer()
        p = np.ascontiguousarray(self._p, dtype=float)
        xk = np.array(x0, dtype=float)
        res = np.empty((_CHUNK, 3))
        # casadi's .pyi makes ``size`` required (the SWIG wrapper takes it from the buffer) and
        # numpy's stubs for Python 3.10 do not declare ndarray a Buffer: stub problems only.
        buf.set_arg(2, memoryview(p))  # type: ignore[call-arg, arg-type, unused-ignore]
        buf.set_res(0, memoryview(res))  # type: ignore[call-arg, arg-type, unused-ignore]
        for c in range(U.shape[0] // _CHUNK):
            blk = U[c * _CHUNK:(c + 1) * _CHUNK]
            buf.set_arg(0, memoryview(xk))  # type: ignore[call-arg, arg-type, unused-ignore]
            buf.set_arg(1, memoryview(blk))  # type: ignore[call-arg, arg-type, unused-ignore]
            f_eval()
            lo = c * _CHUNK
            hi = min(lo + _CHUNK, n_int)
            X[lo + 1:hi + 1] = res[:hi - lo]
            xk = res[-1].copy()
        if not np.all(np.isfinite(X)):
            raise FloatingPointError("the simulation diverged (non-finite state); check the "
                                     "parameters, the input amplitude and upsample")

    def simulate(self, u: ArrayLike, fs_data: float = 750.0, upsample: int = 20,
                 interp: str = "fft", x0: ArrayLike | None = None, backend: str = "casadi",
                 *, periodic: bool = False, warmup_periods: int = 0) -> NDArray[np.float64]:
        """Free-run displacement at the data rate for a data-rate force record.

        The force ``u(k / fs_data)`` is interpolated onto the half-step grid of an RK4
        integration with step ``h = 1 / (fs_data upsample)`` (15 kHz for the defaults), and the
        displacement is returned at the data instants ``t = k / fs_data`` (point samples of the
        fine trajectory; the benchmark's FIR decimation filter is not modelled).

        Parameters
        ----------
        u : array_like, shape ``(N,)``
            Force samples [N] at ``t = k / fs_data``, ``N >= 2``.
        fs_data : float
            Data sampling rate [Hz] (benchmark: 750 Hz).
        upsample : int
            RK4 steps per data interval (benchmark: 20, i.e. 15 kHz).
        interp : {"fft", "spline", "zoh"}
            Input interpolation, see :func:`upsample_input`. ``"fft"`` and ``"spline"`` are
            smooth; ``"zoh"`` holds ``u(k)`` over each data interval.
        x0 : array_like, shape ``(3,)``, optional
            Initial state ``[y, y', z]`` [m, m/s, N] (default rest). With ``warmup_periods`` it
            is the state at the start of the first warm-up period.
        backend : {"casadi", "numpy"}
            ``"casadi"``: chunked ``mapaccum`` of :meth:`data_rate_function` (about 0.2 us per
            RK4 step); ``"numpy"``: a Python loop (about 5 us per step, for short records).
        periodic : bool
            ``u`` is one period of a periodic input (``u(N / fs_data) = u(0)``).
        warmup_periods : int
            With ``periodic``, simulate this many extra periods first and return the last one
            (periodic steady state; the benchmark's multisine validation record is one
            steady-state period).

        Returns
        -------
        y : ndarray, shape ``(N,)``
            Displacement [m] at ``t = k / fs_data``.
        """
        return self.simulate_states(u, fs_data, upsample, interp, x0, backend,
                                    periodic=periodic, warmup_periods=warmup_periods)[:, 0]

    # -- linear analysis ----------------------------------------------------------------------
    def linearisation(self) -> OscillatorLinearisation:
        """Small-amplitude linearisation about rest, with natural frequency and damping.

        ``A = [[0, 1, 0], [-k_L/m_L, -c_L/m_L, -1/m_L], [0, alpha, 0]]``; its non-zero
        eigenvalues are those of a mass-spring-damper with stiffness ``k_L + alpha``. For the
        benchmark: 35.59 Hz, damping ratio 1.12 %.

        Returns
        -------
        OscillatorLinearisation
            Matrices, eigenvalues [rad/s], natural frequency [Hz] and damping ratio [-].
        """
        P = self.parameters
        A = np.array([[0.0, 1.0, 0.0],
                      [-P.k_L / P.m_L, -P.c_L / P.m_L, -1.0 / P.m_L],
                      [0.0, P.alpha, 0.0]])
        B = np.array([[0.0], [1.0 / P.m_L], [0.0]])
        C = np.array([[1.0, 0.0, 0.0]])
        D = np.zeros((1, 1))
        lam = np.linalg.eigvals(A)
        # Drop the structural zero eigenvalue (z - alpha y is conserved by the linear model).
        dyn = lam[np.argsort(np.abs(lam))][1:]
        wn = float(np.sqrt(np.prod(np.abs(dyn))))
        zeta = float(-np.sum(dyn.real) / (2.0 * wn)) if wn > 0 else math.nan
        return OscillatorLinearisation(A, B, C, D, lam, wn / (2.0 * math.pi), zeta)
