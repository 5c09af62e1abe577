"""Model reference adaptive control, projection algorithm (Goodwin and Sin; thesis section 5.3).

Parameter update (Eq. 5.8) at time k, with ``phi(k-1) = [l(k-1) .. l(k-na), u(k-1) .. u(k-nb)]``::

    theta(k) = theta(k-1) + a(k) phi(k-1) / (1 + phi(k-1)^T phi(k-1)) (l(k) - phi(k-1)^T theta(k-1))

``a(k) = 1`` unless that would make the input-gain estimate (the coefficient of u(k-1), the third
component for the G2 structure of Eq. 5.3) zero, then ``a(k) = lambda`` with
``lambda in (eps, 2 - eps)``, ``lambda != 1``. Control law (Eq. 5.9): choose u(k) so that
``phi(k)^T theta(k) = l*(k+1)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._ordered import dot
from .._validate import finite_float, model_input_bounds
from ..dynamics.arx import ARX, ARXHistory
from ..estimation.outliers import InnovationGate
from ..exceptions import ModelError
from .base import Controller, StepInfo, measurement_value, reference_preview

__all__ = ["MRAC", "MRACLaw"]


@dataclass(frozen=True)
class MRACLaw:
    """The settings of an :class:`MRAC` law, frozen: what its step and its C export use.

    Attributes
    ----------
    lam : float
        The alternative gain of the a(k) rule (Eq. 5.8).
    min_gain : float
        ``|b_1|`` below it [mm/V] counts as zero (a(k) rule; never divided by).
    b1_min : float
        Projection: ``b1_sign * b_1 >= b1_min`` [mm/V].
    b1_sign : float
        Sign of the nominal ``b_1`` (+1.0 or -1.0).
    ib : int
        Index of ``b_1`` in theta (``na``).
    ref_pole : float
        Pole of the first-order reference model (0: the reference itself).
    u_min, u_max : float
        Command bounds [V].
    adapt : bool
        False freezes theta.
    """

    lam: float
    min_gain: float
    b1_min: float
    b1_sign: float
    ib: int
    ref_pole: float
    u_min: float
    u_max: float
    adapt: bool


class MRAC(Controller):
    """Projection-algorithm MRAC for an ARX structure with ``nk = 1`` (Eq. 5.6-5.9).

    Parameters
    ----------
    model : ARX
        Nominal model: structure (na, nb, nk = 1), ``Ts`` and the initial estimate theta(0)
        (e.g. G2, Eq. 5.5, or G3). Its operating point, if any, is used (deviation variables).
    lam : float
        The alternative gain ``lambda`` of the a(k) rule, in ``(eps, 2 - eps)``, ``!= 1``.
    eps : float
        ``0 < eps < 1``; also the smallest input-gain magnitude treated as non-zero
        (relative: ``|b_1| >= eps * 1e-3`` ... see ``min_gain``).
    min_gain : float
        Input-gain estimates with ``|b_1| < min_gain`` [mm/V] count as zero for the a(k) rule
        and are never divided by (the command then saturates in the right direction).
    ref_pole : float
        Optional first-order reference model ``l*(k+1) = ref_pole l*(k) + (1 - ref_pole) r(k+1)``,
        ``0 <= ref_pole < 1``; 0 (default) means the reference itself.
    u_min, u_max : float
        Command bounds [V].
    adapt : bool
        False freezes the parameters (a fixed-model one-step-ahead controller).
    b1_min : float, optional
        Projection of the input-gain estimate: ``b_1`` keeps the sign of the nominal ``b_1``
        and at least this magnitude [mm/V] (default a tenth of the nominal ``|b_1|``, at least
        ``min_gain``). Eq. 5.8
        alone only avoids ``b_1 = 0``: one in-range spike could flip its sign, after which
        Eq. 5.9 drives the valve the wrong way at full opening.
    innovation_gate : InnovationGate or None
        Outlier test on the prediction error ``l(k) - phi^T theta``: a sample it refuses is not
        adapted on (default ``InnovationGate(k=6, floor=1 mm)``; None adapts on everything,
        as Eq. 5.8).

    Notes
    -----
    The projection and the innovation test are additions to the thesis algorithm
    (docs/thesis-deviations.md).
    """

    def __init__(self, model: ARX, *, lam: float = 0.5, eps: float = 0.1,
                 min_gain: float = 1e-3, ref_pole: float = 0.0, u_min: float = -10.0,
                 u_max: float = 10.0, adapt: bool = True, b1_min: float | None = None,
                 innovation_gate: InnovationGate | str | None = "default") -> None:
        super().__init__()
        if not isinstance(model, ARX):
            raise ValueError(f"model must be an ARX model, got {type(model).__name__}")
        if model.nk != 1:
            raise ModelError(f"model: MRAC needs input delay nk = 1, got nk = {model.nk}")
        self.model = model
        self.Ts = model.Ts
        self.eps = finite_float("eps", eps, "-", lo=0.0, hi=1.0, lo_open=True, hi_open=True)
        lam = finite_float("lam", lam, "-", lo=self.eps, hi=2.0 - self.eps,
                           lo_open=True, hi_open=True)
        if lam == 1.0:
            raise ValueError("lam must differ from 1 (Eq. 5.8 a(k) rule), got 1.0")
        min_gain = finite_float("min_gain", min_gain, "mm/V", lo=0.0, lo_open=True)
        ref_pole = finite_float("ref_pole", ref_pole, "-", lo=0.0, hi=1.0, hi_open=True)
        self.u_min, self.u_max = model_input_bounds(model, u_min, u_max)
        if abs(model.theta[model.na]) < min_gain:
            raise ModelError(f"model: initial input gain b_1 = {model.theta[model.na]:g} mm/V "
                             f"is below min_gain = {min_gain:g}")
        ib = model.na  # index of the input gain b_1 in theta
        b10 = float(model.theta[ib])
        b1_min = (max(min_gain, 0.1 * abs(b10)) if b1_min is None
                  else finite_float("b1_min", b1_min, "mm/V", lo=0.0))
        if b1_min > abs(b10):
            raise ValueError(f"b1_min must be <= the nominal |b_1| = {abs(b10):g} mm/V, "
                             f"got {b1_min:g}")
        self.law = MRACLaw(lam=lam, min_gain=min_gain, b1_min=b1_min,
                           b1_sign=math.copysign(1.0, b10), ib=ib, ref_pole=ref_pole,
                           u_min=self.u_min, u_max=self.u_max, adapt=bool(adapt))
        if isinstance(innovation_gate, str):
            innovation_gate = InnovationGate(k=6.0, floor=1.0)
        if innovation_gate is not None and not isinstance(innovation_gate, InnovationGate):
            raise ValueError(f"innovation_gate must be an InnovationGate or None, got "
                             f"{innovation_gate!r}")
        self.innovation_gate = innovation_gate
        self.reset()

    @property
    def lam(self) -> float:
        """The alternative gain of the a(k) rule."""
        return self.law.lam

    @property
    def min_gain(self) -> float:
        """``|b_1|`` below it [mm/V] counts as zero."""
        return self.law.min_gain

    @property
    def b1_min(self) -> float:
        """Smallest magnitude of the projected ``b_1`` [mm/V]."""
        return self.law.b1_min

    @property
    def ref_pole(self) -> float:
        """Pole of the reference model."""
        return self.law.ref_pole

    @property
    def adapt(self) -> bool:
        """False: theta is frozen."""
        return self.law.adapt

    def reset(self) -> None:
        """Forget all history and return the parameters to the nominal model's.

        ``theta`` (shape ``(na + nb,)``) is the model's again, ``u(k-1) = 0`` V, the innovation
        gate is reset; the next ``step`` is treated as the first one.
        """
        self.theta = self.model.theta.copy()
        self._hist = ARXHistory(self.model)   # x(k-1), then x(k) within a step
        self._u1 = -self.model.u_op           # u(k-1) [deviation]: at rest, 0 V
        self._l_star: float | None = None
        if self.innovation_gate is not None:
            self.innovation_gate.reset()
        self._cmd = 0.0
        self.info = StepInfo()

    def step(self, y: float, r: ArrayLike | float) -> float:
        """Command u(k) [V] for l(k) = ``y`` [mm] and preview ``r`` (uses r(k+1)) [mm]."""
        ref = float(reference_preview(r, 1)[0])
        m = self.model
        yv = measurement_value(y)
        if not math.isfinite(yv):
            self.info = StepInfo(status="bad_measurement", fallback=True,
                                 extra={"theta": self.theta.copy()})
            return self._cmd
        yk = yv - m.y_op
        hist = self._hist
        if not hist.started:  # at rest at the first measurement
            hist.start(yk)
        a_k = 0.0
        phi = m.regressor(hist.x, self._u1)             # phi(k-1)
        # dot products in a stated order (not BLAS): the exported C repeats them to the bit
        phl = phi.tolist()
        e = yk - dot(phl, self.theta.tolist())
        gate = self.innovation_gate
        outlier = gate is not None and math.isfinite(e) and not gate.accept(e)
        law = self.law
        ib = law.ib
        if law.adapt and not outlier:
            gain = phi / (1.0 + dot(phl, phl))
            a_k = 1.0
            cand = self.theta + gain * e
            if abs(cand[ib]) < law.min_gain:            # a(k) rule of Eq. 5.8
                a_k = law.lam
                cand = self.theta + law.lam * gain * e
                if abs(cand[ib]) < law.min_gain:        # both zero: keep the estimate
                    a_k = 0.0
                    cand = self.theta
            s = law.b1_sign
            if s * cand[ib] < law.b1_min:               # projection: sign and size of b_1
                cand = cand.copy()
                cand[ib] = s * law.b1_min
            if np.all(np.isfinite(cand)):
                self.theta = cand
        # reference model
        if self._l_star is None:
            self._l_star = yk + m.y_op
        l_star = law.ref_pole * self._l_star + (1.0 - law.ref_pole) * ref
        self._l_star = l_star
        # shift the history to time k, then solve phi(k)^T theta = l*(k+1) for u(k) (Eq. 5.9)
        hist.push(yk, self._u1)
        x = hist.x
        th = self.theta
        na = m.na
        rest = sum(th[i] * x[i] for i in range(na))
        rest += sum(th[na + j] * x[na + j - 1] for j in range(1, m.nb))
        b1 = float(th[ib])
        target = l_star - m.y_op
        if abs(b1) >= law.min_gain:
            u_dev = (target - rest) / b1
        else:  # never divide by ~0: push in the direction that reduces the error
            u_dev = math.copysign(math.inf, (target - rest) * (b1 if b1 != 0 else 1.0))
        u = u_dev + m.u_op
        if not math.isfinite(u):
            u = self.u_max if u > 0 else self.u_min
        u_sat = min(max(u, self.u_min), self.u_max)
        self._u1 = u_sat - m.u_op
        self._cmd = float(u_sat)
        self.info = StepInfo(status="ok", active=(0,) if u_sat != u else (),
                             extra={"theta": th.copy(), "a": a_k, "l_star": l_star,
                                    "outlier": outlier})
        return self._cmd

    def __repr__(self) -> str:
        return f"MRAC(theta={np.array2string(self.theta, precision=4)}, lam={self.lam:g})"
