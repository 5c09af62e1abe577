"""Bouc-Wen hysteresis (Eq. 4.21, 4.24, Appendix A) and its Table 4.1 classification.

Standard Wen form (default, ``form="wen"``)::

    dw = A dl - beta |dl| |w|^(n-1) w - gamma dl |w|^n

The thesis prints Eq. 4.21/4.24/4.26 without the factor ``w`` in the beta term
(``beta |dl| |w|^(n-1)``); that printed form is available as ``form="printed"`` for comparison.
Table 4.1 and the BIBO results of Ikhouane et al. hold for the Wen form (SPEC section 3).
Discretisation is the forward difference of Eq. 4.22/4.24 with ``dl = l(k+1) - l(k)``.
"""

from __future__ import annotations

import math
import warnings
from typing import Any, Callable, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_array, finite_float, one_of
from ..exceptions import HysteresisClassWarning, ModelError
from .discrete import DiscreteModel

FORMS = ("wen", "printed")

#: Table 4.1 of the thesis (after Ikhouane and Rodellar): class -> conditions.
CLASS_CONDITIONS = {
    "I": "A > 0, beta + gamma > 0, beta - gamma >= 0",
    "II": "A > 0, beta - gamma < 0, beta >= 0",
    "III": "A < 0, beta - gamma > 0, beta + gamma >= 0",
    "IV": "A = 0, beta + gamma > 0, beta - gamma >= 0",
    "V": "none of I-IV",
}


def bibo_class(A: float, beta: float, gamma: float) -> str:
    """Table 4.1 class ``"I"`` .. ``"V"`` of the Bouc-Wen parameters ``A, beta, gamma``."""
    if A > 0 and beta + gamma > 0 and beta - gamma >= 0:
        return "I"
    if A > 0 and beta - gamma < 0 and beta >= 0:
        return "II"
    if A < 0 and beta - gamma > 0 and beta + gamma >= 0:
        return "III"
    if A == 0 and beta + gamma > 0 and beta - gamma >= 0:
        return "IV"
    return "V"


def increment(w: Any, dl: Any, A: Any, beta: Any, gamma: Any, n: Any, form: str = "wen",
              abs_fn: Callable[[Any], Any] = abs) -> Any:
    """Bouc-Wen increment ``dw`` for a displacement increment ``dl`` (Eq. 4.24).

    Works on floats, numpy arrays and CasADi symbols (pass ``abs_fn=ca.fabs`` or a smooth
    absolute value for symbols).

    Parameters
    ----------
    w : float
        Hysteretic variable w(k) [output unit].
    dl : float
        ``l(k+1) - l(k)`` [output unit], or the rate dl/dt for the continuous form.
    A, beta, gamma, n : float
        Bouc-Wen parameters (``beta``, ``gamma`` in 1 / output unit^n... for n = 1, 1/mm).
    form : {"wen", "printed"}
        ``"wen"``: ``- beta |dl| |w|^(n-1) w``; ``"printed"``: ``- beta |dl| |w|^(n-1)``
        (Eq. 4.24 as printed).
    """
    aw = abs_fn(w)
    if isinstance(n, (int, float)) and n == 1:
        wn1 = 1.0  # |w|^0 = 1, also at w = 0
        wn = aw
    else:
        wn1 = aw ** (n - 1)
        wn = aw ** n
    if form == "wen":
        beta_term = beta * abs_fn(dl) * wn1 * w
    else:
        beta_term = beta * abs_fn(dl) * wn1
    return A * dl - beta_term - gamma * dl * wn


class BoucWen(DiscreteModel):
    """Bouc-Wen hysteresis ``dw = A dl - beta |dl| |w|^(n-1) w - gamma dl |w|^n`` (Eq. 4.21).

    As a discrete model (Eq. 4.24) the state is ``x(k) = [w(k), l(k)]`` and the input the next
    displacement ``l(k+1)``; the continuous form is :meth:`derivative`.

    Parameters
    ----------
    A : float
        Amplitude parameter [-].
    beta, gamma : float
        Shape parameters [1 / (output unit)^n].
    n : float
        Smoothness exponent, ``n >= 1``.
    form : {"wen", "printed"}
        Standard Wen form (default) or the thesis's printed Eq. 4.24 (no factor w in the beta term).
    allow_class_v : bool
        Class V parameter sets (Table 4.1) raise ``ValueError`` unless this is True.
    Ts : float, optional
        Sampling period [s] if the hysteresis belongs to a discrete model (checked against it).

    Raises
    ------
    ValueError
        Non-finite parameters, ``n < 1``, unknown ``form``, class V without ``allow_class_v``.

    Warns
    -----
    HysteresisClassWarning
        Classes II-IV (not thermodynamically admissible).
    """

    def __init__(self, A: float = 1.0, beta: float = 0.0, gamma: float = 0.0, n: float = 1.0,
                 form: str = "wen", *, allow_class_v: bool = False, Ts: float | None = None,
                 name: str = "boucwen") -> None:
        self.A_bw = finite_float("A", A, "-")
        self.beta = finite_float("beta", beta, "1/mm^n")
        self.gamma = finite_float("gamma", gamma, "1/mm^n")
        self.n = finite_float("n", n, "-", lo=1.0)
        one_of("form", form, FORMS)
        self.form = form
        self.Ts = finite_float("Ts", Ts, "s", lo=0.0, lo_open=True) if Ts is not None else None
        self.name = name
        self.nx = 2
        self.nu = 1
        cls = self.bibo_class
        if cls == "V" and not allow_class_v:
            raise ModelError(
                f"Bouc-Wen parameters A={self.A_bw:g}, beta={self.beta:g}, gamma={self.gamma:g} "
                "are class V (Table 4.1): no class I-IV condition holds "
                f"({'; '.join(f'{k}: {v}' for k, v in CLASS_CONDITIONS.items() if k != 'V')}); "
                "pass allow_class_v=True to use them anyway")
        if cls in ("II", "III", "IV"):
            warnings.warn(f"Bouc-Wen parameters are class {cls} (Table 4.1: "
                          f"{CLASS_CONDITIONS[cls]}): not thermodynamically admissible",
                          HysteresisClassWarning, stacklevel=2)

    @property
    def bibo_class(self) -> str:
        """Table 4.1 class, ``"I"`` .. ``"V"``."""
        return bibo_class(self.A_bw, self.beta, self.gamma)

    # The Bouc-Wen amplitude is called A in the thesis; ``A`` is the state matrix elsewhere in
    # the toolkit, so the parameter lives in ``A_bw`` and ``A`` is an alias for the user.
    @property
    def A(self) -> float:
        """Bouc-Wen amplitude parameter A [-]."""
        return self.A_bw

    @property
    def w_bound(self) -> float:
        """Upper bound of |w| for class I with n = 1 and w(0) = 0: ``A / (beta + gamma)``.

        :meth:`bibo_bound` gives the bound of every class and exponent.
        """
        s = self.beta + self.gamma
        return self.A_bw / s if s > 0 else math.inf

    def bibo_bound(self, w0: float = 0.0) -> float:
        """Bound of ``|w|`` along every displacement history from ``w(0) = w0``, by class [mm].

        The Table 4.1 classes are those of Ikhouane, Manosa and Rodellar's BIBO analysis of the
        Wen form (``dw/dl`` of Eq. 4.21 has its equilibria where ``A = (beta +- gamma) |w|^n``):

        * class I (``A > 0, beta + gamma > 0, beta - gamma >= 0``) and class II (``A > 0,
          beta - gamma < 0, beta >= 0``): ``max(|w0|, z0)``, ``z0 = (A / (beta + gamma))^(1/n)``
          (class II only from ``|w0| <= (A / (gamma - beta))^(1/n)``, else ``inf``);
        * class III (``A < 0, beta - gamma > 0, beta + gamma >= 0``): ``max(|w0|, z1)``,
          ``z1 = (-A / (beta - gamma))^(1/n)``;
        * class IV (``A = 0``): ``|w0|``;
        * class V, and the printed form (no such result): ``inf``.

        For the thesis' Table 4.2 (``A = 1, beta = 0.004, gamma = -0.0002, n = 1``) it is
        ``1 / 0.0038 = 263.2`` mm. The bound holds for the continuous model (Eq. 4.21); the
        forward difference of Eq. 4.24 can leave it for a large ``|dl|`` (more than about
        ``2 / (beta - gamma)`` in one sample), which is why the predictive On/Off controller
        keeps its estimate of w within it and reports a measured history that would not.
        """
        a = abs(finite_float("w0", w0, "mm"))
        A, b, g, n = self.A_bw, self.beta, self.gamma, self.n
        cls = self.bibo_class
        if self.form != "wen" or cls == "V":
            return math.inf
        if cls == "II" and a > (A / (g - b)) ** (1.0 / n):
            return math.inf
        if cls == "IV":
            return a
        # float ** float is typed Any (a negative base gives a complex); here the base is > 0
        root: float = (A / (b + g) if cls in ("I", "II") else -A / (b - g)) ** (1.0 / n)
        return max(a, root)

    def increment(self, w: float, dl: float) -> float:
        """``w(k+1) - w(k)`` for ``dl = l(k+1) - l(k)`` (Eq. 4.24)."""
        return cast("float", increment(w, dl, self.A_bw, self.beta, self.gamma, self.n, self.form))

    def derivative(self, w: ArrayLike, l_dot: ArrayLike) -> NDArray[np.float64]:
        """Continuous form ``dw/dt`` for the rate ``dl/dt`` (Eq. 4.21), vectorised."""
        w_ = np.asarray(w, dtype=float)
        ld = np.asarray(l_dot, dtype=float)
        return np.asarray(increment(w_, ld, self.A_bw, self.beta, self.gamma, self.n,
                                    self.form, np.abs))

    # -- DiscreteModel: x = [w, l], u = l(k+1) --------------------------------------------------
    @property
    def params(self) -> NDArray[np.float64]:
        """Parameter vector ``[A, beta, gamma, n]`` [-, 1/mm^n, 1/mm^n, -], shape ``(4,)``."""
        return np.array([self.A_bw, self.beta, self.gamma, self.n])

    def step_expression(self, x: ca.SX, u: ca.SX, p: ca.SX) -> ca.SX:
        """Return the symbolic step (Eq. 4.24) ``[w(k+1), l(k+1)]``, shape ``(2, 1)``.

        ``x = [w(k), l(k)]`` ``(2, 1)``, ``u = l(k+1)`` [mm] ``(1, 1)``, ``p`` ``(4, 1)`` as
        :attr:`params` (``n`` is taken from ``p`` only when it is not 1).
        """
        dl = u[0] - x[1]
        n = self.n if self.n == 1.0 else p[3]
        dw = increment(x[0], dl, p[0], p[1], p[2], n, self.form, ca.fabs)
        return ca.vertcat(x[0] + dw, u[0])

    def step_numpy(self, x: NDArray[np.float64], u: Any) -> NDArray[np.float64]:
        """Return ``[w(k+1), l(k+1)]`` (Eq. 4.24) for ``x = [w(k), l(k)]`` and ``u = l(k+1)`` [mm].

        ``x`` shape ``(2,)``; the result has shape ``(2,)``.
        """
        l_next = float(u)
        w = float(x[0])
        return np.array([w + self.increment(w, l_next - float(x[1])), l_next])

    def output_numpy(self, x: NDArray[np.float64]) -> float:
        """Return the output ``w(k) = x[0]`` for ``x = [w(k), l(k)]``, shape ``(2,)``."""
        return float(x[0])

    def response(self, l: ArrayLike, w0: float = 0.0) -> NDArray[np.float64]:
        """Hysteretic variable ``w(k)`` driven by displacements ``l(k)``, shape ``(N,)``."""
        L = finite_array("l", l)
        w = np.empty(L.size)
        if L.size == 0:
            return w
        wk = finite_float("w0", w0)
        w[0] = wk
        A, b, g, n, form = self.A_bw, self.beta, self.gamma, self.n, self.form
        for k in range(1, L.size):
            wk += increment(wk, L[k] - L[k - 1], A, b, g, n, form)
            w[k] = wk
        return w

    def __repr__(self) -> str:
        return (f"BoucWen(A={self.A_bw:g}, beta={self.beta:g}, gamma={self.gamma:g}, "
                f"n={self.n:g}, form={self.form!r}) [class {self.bibo_class}]")
