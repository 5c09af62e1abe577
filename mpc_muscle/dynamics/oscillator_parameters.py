"""Physical parameters of the Bouc-Wen benchmark oscillator and its linearisation about rest.

``m_L y'' + c_L y' + k_L y + z = u``, ``z' = alpha y' - beta (gamma |y'| |z|^(nu-1) z +
delta y' |z|^nu)`` (Noel & Schoukens, doi:10.4121/12967592); the model itself is
:class:`~.oscillator.BoucWenOscillator`.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_array, finite_float, positive_float

__all__ = ["PARAM_NAMES", "PARAM_UNITS", "OscillatorLinearisation", "OscillatorParameters"]

#: Names of the entries of the parameter vector ``p``, in order.
PARAM_NAMES: tuple[str, ...] = ("m_L", "c_L", "k_L", "alpha", "beta", "gamma", "delta", "nu")

#: Units of the entries of ``p`` (``beta`` is in 1/m for ``nu = 1``, N^(1-nu)/m in general).
PARAM_UNITS: tuple[str, ...] = ("kg", "N s/m", "N/m", "N/m", "1/m", "-", "-", "-")


@dataclass(frozen=True)
class OscillatorParameters:
    """Physical parameters of the Bouc-Wen oscillator (defaults: the benchmark's true values).

    ``m_L y'' + c_L y' + k_L y + z = u``,
    ``z' = alpha y' - beta (gamma |y'| |z|^(nu-1) z + delta y' |z|^nu)``.

    Parameters
    ----------
    m_L : float
        Mass [kg], ``> 0``.
    c_L : float
        Viscous damping [N s/m], ``>= 0``.
    k_L : float
        Linear stiffness [N/m], ``>= 0``.
    alpha : float
        Initial stiffness of the hysteretic force, ``dz/dy`` at ``z = 0`` [N/m], ``>= 0``.
    beta : float
        Scale of the hysteresis loop shape [1/m] (for ``nu = 1``; N^(1-nu)/m in general), ``>= 0``.
    gamma, delta : float
        Loop-shape coefficients [-], finite (any sign).
    nu : float
        Exponent [-], ``>= 1`` (``nu >= 1`` keeps ``|z|^(nu-1)`` bounded at ``z = 0``).

    Notes
    -----
    In the Wen form ``z' = A y' - b |y'| |z|^(nu-1) z - g y' |z|^nu`` of SPEC section 3,
    ``A = alpha``, ``b = beta gamma``, ``g = beta delta``. The benchmark values give ``b = 800``,
    ``g = -1100``, so ``b + g < 0``: in the classification of Table 4.1 (Ikhouane et al.) the
    benchmark is class V (a hardening loop, ``z`` grows faster than linearly with ``y``). It is
    not rejected here because this model is not the class-restricted ``BoucWen`` of SPEC
    section 3.
    """

    m_L: float = 2.0
    c_L: float = 10.0
    k_L: float = 5.0e4
    alpha: float = 5.0e4
    beta: float = 1.0e3
    gamma: float = 0.8
    delta: float = -1.1
    nu: float = 1.0

    def __post_init__(self) -> None:
        checked = {
            "m_L": positive_float("m_L", self.m_L, "kg"),
            "c_L": finite_float("c_L", self.c_L, "N s/m", lo=0.0),
            "k_L": finite_float("k_L", self.k_L, "N/m", lo=0.0),
            "alpha": finite_float("alpha", self.alpha, "N/m", lo=0.0),
            "beta": finite_float("beta", self.beta, "1/m", lo=0.0),
            "gamma": finite_float("gamma", self.gamma, "-"),
            "delta": finite_float("delta", self.delta, "-"),
            "nu": finite_float("nu", self.nu, "-", lo=1.0),
        }
        for key, value in checked.items():
            object.__setattr__(self, key, value)

    @classmethod
    def from_vector(cls, p: ArrayLike) -> OscillatorParameters:
        """Build from ``p = [m_L, c_L, k_L, alpha, beta, gamma, delta, nu]``, shape ``(8,)``."""
        v = finite_array("p", p)
        if v.shape != (len(PARAM_NAMES),):
            raise ValueError(f"p must have {len(PARAM_NAMES)} entries {list(PARAM_NAMES)}, "
                             f"got shape {v.shape}")
        return cls(*(float(e) for e in v))

    def as_vector(self) -> NDArray[np.float64]:
        """``p = [m_L, c_L, k_L, alpha, beta, gamma, delta, nu]``, shape ``(8,)``."""
        return np.array(astuple(self), dtype=float)


@dataclass(frozen=True)
class OscillatorLinearisation:
    """Small-amplitude linearisation of the oscillator about rest.

    ``x' = A x + B u``, ``y = C x + D u`` with ``x = [y, y', z]``. The Bouc-Wen terms in
    ``beta`` are of second order or higher (``nu >= 1``), so ``z' = alpha y'`` and the total
    stiffness is ``k_L + alpha``.

    Attributes
    ----------
    A : ndarray, shape ``(3, 3)``
        State matrix [SI].
    B : ndarray, shape ``(3, 1)``
        Input matrix [SI].
    C : ndarray, shape ``(1, 3)``
        Output matrix (displacement) [-].
    D : ndarray, shape ``(1, 1)``
        Feed-through [m/N].
    eigenvalues : ndarray, shape ``(3,)``
        Eigenvalues of ``A`` [rad/s]: the complex pair and a zero (``z - alpha y`` is conserved).
    natural_frequency : float
        Undamped natural frequency ``|lambda| / (2 pi)`` [Hz].
    damping_ratio : float
        ``-Re(lambda) / |lambda|`` [-].
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    D: NDArray[np.float64]
    eigenvalues: NDArray[np.complex128]
    natural_frequency: float
    damping_ratio: float

    def to_lti(self) -> Any:
        """Return the linearisation as a continuous ``scipy.signal.StateSpace``.

        Input force [N], output y [m].
        """
        import scipy.signal as sig

        return sig.StateSpace(self.A, self.B, self.C, self.D)
