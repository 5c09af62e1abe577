"""Discrete-time dynamics as a named CasADi Function with a fast numpy path.

Every model of the toolkit is ``x(k+1) = f(x(k), u(k); p)``, ``y(k) = h(x(k))``. The symbolic
``f`` is built once as ``casadi.Function(name, [x, u, p], [x_next])`` so that it can be rolled out
with ``mapaccum``, differentiated, used inside an NLP or exported to C; the numpy path
(:meth:`DiscreteModel.step_numpy`) is what simulations use, because a Python-float step is
faster than a CasADi call for these small models.
"""

from __future__ import annotations

import abc
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_array, one_of


class DiscreteModel(abc.ABC):
    """Base class of discrete models ``x(k+1) = f(x(k), u(k); p)``, ``y(k) = h(x(k))``.

    Subclasses define the symbolic step :meth:`step_expression`, the numeric step
    :meth:`step_numpy`, the parameter vector :attr:`params` and (if not the first state) the
    output map.

    Attributes
    ----------
    name : str
        Name of the CasADi Function.
    Ts : float or None
        Sampling period [s]; every subclass but :class:`~.boucwen.BoucWen` (whose period is
        optional) narrows it to ``float``.
    nx, nu : int
        State and input dimensions.
    """

    name: str = "model"
    Ts: float | None
    nx: int
    nu: int = 1

    # -- to implement -------------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def params(self) -> NDArray[np.float64]:
        """Parameter vector p used by the CasADi Function, shape ``(np,)``."""

    @abc.abstractmethod
    def step_expression(self, x: ca.SX, u: ca.SX, p: ca.SX) -> ca.SX:
        """Symbolic one-step map; ``x`` ``(nx, 1)``, ``u`` ``(nu, 1)``, ``p`` ``(np, 1)``."""

    @abc.abstractmethod
    def step_numpy(self, x: NDArray[np.float64], u: Any) -> NDArray[np.float64]:
        """Numeric one-step map with the model's own parameters; ``x`` shape ``(nx,)``."""

    def output_numpy(self, x: NDArray[np.float64]) -> float:
        """Output ``y = h(x)``; the first state unless a subclass says otherwise."""
        return float(x[0])

    def _h_sym(self, x: ca.SX, p: ca.SX) -> ca.SX:
        return x[0]

    # -- provided -----------------------------------------------------------------------------
    @cached_property
    def casadi_function(self) -> ca.Function:
        """``casadi.Function(name, [x, u, p], [x_next])``, built once."""
        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u", self.nu)
        p = ca.SX.sym("p", len(self.params))
        return ca.Function(self.name, [x, u, p], [self.step_expression(x, u, p)],
                           ["x", "u", "p"], ["x_next"])

    @cached_property
    def casadi_output(self) -> ca.Function:
        """``casadi.Function(name + '_h', [x, p], [y])``."""
        x = ca.SX.sym("x", self.nx)
        p = ca.SX.sym("p", len(self.params))
        return ca.Function(self.name + "_h", [x, p], [self._h_sym(x, p)], ["x", "p"], ["y"])

    def mapaccum(self, n_steps: int) -> ca.Function:
        """Return the ``n_steps`` rollout ``casadi.Function`` ``(x0, U, P) -> X``.

        ``U`` has shape ``(nu, n_steps)``, ``P`` shape ``(np, n_steps)`` (one column per step, so
        time-varying parameters are possible) and ``X`` holds ``x(1) .. x(n_steps)`` as columns.
        """
        return self.casadi_function.mapaccum(self.name + f"_roll{n_steps}", int(n_steps))

    def _as_input(self, u: ArrayLike) -> NDArray[np.float64]:
        U = finite_array("u", u, ndim=None)
        if U.ndim == 1:
            U = U.reshape(-1, 1) if self.nu == 1 else U.reshape(1, -1)
        if U.ndim != 2 or U.shape[1] != self.nu:
            raise ValueError(f"u must have shape (N,) or (N, {self.nu}), got {np.shape(u)}")
        return U

    def _as_state(self, x0: ArrayLike | None) -> NDArray[np.float64]:
        if x0 is None:
            return np.zeros(self.nx)
        x = finite_array("x0", x0, ndim=1)
        if x.shape != (self.nx,):
            raise ValueError(f"x0 must have shape ({self.nx},), got {x.shape}")
        return x

    def rollout(self, u: ArrayLike, x0: ArrayLike | None = None,
                backend: str = "numpy") -> NDArray[np.float64]:
        """Free-run state trajectory.

        Parameters
        ----------
        u : array_like, shape ``(N,)`` or ``(N, nu)``
            Inputs ``u(0) .. u(N-1)`` in the model's input unit.
        x0 : array_like, shape ``(nx,)``, optional
            Initial state ``x(0)`` (default zeros).
        backend : {"numpy", "casadi"}
            ``"numpy"`` steps :meth:`step_numpy`; ``"casadi"`` evaluates :meth:`mapaccum`.

        Returns
        -------
        X : ndarray, shape ``(N + 1, nx)``
            States ``x(0) .. x(N)``.
        """
        U = self._as_input(u)
        x = self._as_state(x0)
        N = U.shape[0]
        if backend == "casadi":
            if N == 0:
                return x.reshape(1, -1)
            P = np.tile(self.params.reshape(-1, 1), (1, N))
            Xc = np.asarray(self.mapaccum(N)(x, U.T, P))
            return np.vstack([x, Xc.T])
        one_of("backend", backend, ("numpy", "casadi"))
        X = np.empty((N + 1, self.nx))
        X[0] = x
        u_arg = U[:, 0] if self.nu == 1 else U
        for k in range(N):
            X[k + 1] = self.step_numpy(X[k], u_arg[k])
        return X
