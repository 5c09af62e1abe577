"""The adaptive MPC's compiled step: the MPC it steps with, and its laws made from one array.

:class:`StepMPC` is :class:`~mpc_muscle.controllers.mpc.MPC` with the entry points of
:meth:`AdaptiveMPC.step <mpc_muscle.controllers.adaptive.AdaptiveMPC.step>`'s common case
(the MPC's bookkeeping, the rebuild of the new estimate and its box QP in one compiled call,
:func:`~mpc_muscle.qp.flat_rebuild_kernel.compiled_rebuild_solve`), whose law is made from
the rebuild's array only when read (:class:`FlatLawMaker`). Profiled on the thesis G3
(benchmarks/bench_ampc.py), the per-step law objects, the separate compiled calls and the
MPC's two-part step were ~25 us of a 53 us step; the commands are the same, bit for bit
(tests/test_ampc_fast_path.py).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from ..dynamics.arx import ARX
from ..qp.box_qp_kernel import SOLVED
from ..qp.certified import CertifiedSolver
from ..qp.flat_rebuild_kernel import (
    MODEL_REFUSED,
    PRELUDE_REFUSED,
    FlatLayout,
    FlatStepResponse,
)
from ..qp.mpc_law import MPCLaw
from .base import MAX_MEASUREMENT, MAX_REFERENCE
from .mpc import MPC
from .mpc_solve import ExactBoxSolve

__all__ = ["FlatLawMaker", "StepMPC", "mpc_class", "regressor_index"]

Array = NDArray[np.float64]

#: the fields a lean law shares with the law it derives from (MPCLaw.lean)
_LAW_FIELDS = tuple(f.name for f in dataclasses.fields(MPCLaw)
                    if f.name not in ("A0", "B0", "source", "gain", "input_space"))


class StepMPC(MPC):
    """The :class:`MPC` an adaptive MPC steps with: its step in parts, its law made when read.

    The same controller (every setting, law and step of :class:`MPC`), with the entry points of
    the adaptive MPC's compiled step: :meth:`prepared_step` (the common case of
    :meth:`MPC.step` on its own), :meth:`solve_rebuilt` (the MPC's bookkeeping, the rebuild of a
    new estimate and its box QP in one compiled call) and a law handed over as data, made (and
    adopted) when :attr:`law` is next read.
    """

    _pending: tuple[Callable[[Array, float], MPCLaw], Array, float] | None = None
    _law_now: MPCLaw

    @property
    def law(self) -> MPCLaw:
        """As :attr:`MPC.law`: a law left as data by :meth:`solve_rebuilt` is made now."""
        pending = self._pending
        if pending is not None:
            make, buf, b0 = pending
            self.use_law(make(buf, b0))      # clears it (the setter)
        return self._law_now

    @law.setter
    def law(self, value: MPCLaw) -> None:
        self._pending = None
        self._law_now = value

    @property
    def adopted_law(self) -> MPCLaw:
        """The last law adopted by :meth:`use_law` (a pending one not made)."""
        return self._law_now

    @property
    def pending_law(self) -> bool:
        """True when the current law is still data (made when :attr:`law` is read)."""
        return self._pending is not None

    @property
    def can_prepare(self) -> bool:
        """True when :meth:`prepared_step` can run (numba; no disturbance model)."""
        return self._prelude is not None and not self.disturbance

    def prepared_step(self, y: float, r: Array) -> float | None:
        """:meth:`MPC.step` for a float ``y`` [mm] and a 1-d float64 C-contiguous writable ``r``.

        The common case of :meth:`MPC.step` (a started history, the checks passed: one compiled
        call, then the solve). None, nothing written or solved, when it does not apply (the
        caller takes :meth:`set_preview` and :meth:`step_preview`).
        """
        pre = self._prelude
        if pre is None or self.disturbance or not self._hist.started:
            return None
        u_prev = self._u_last - self.u_op
        if pre(self._p, r, y, u_prev, self.y_op, self.Hp, self.na, self._npu, MAX_REFERENCE,
               MAX_MEASUREMENT) != 0:
            return None
        return self._solve(u_prev, False)

    def solve_rebuilt(self, rebuild_solve: Callable[..., Any], head: tuple[Any, ...],
                      theta: Array, y: float, r: Array,
                      make: Callable[[Array, float], MPCLaw]) -> tuple[int, float]:
        """Step under the law of ``theta`` by one compiled call; ``(status, value)``.

        ``rebuild_solve(theta, *head, p, r, lo, hi, key, v, y, u_prev)`` is
        :func:`~mpc_muscle.qp.flat_rebuild_kernel.compiled_rebuild_solve`: it writes ``p`` as
        :meth:`prepared_step` does, rebuilds the box QP of ``theta`` into one array ``buf``
        and solves it from the warm box QP's active set; the law is ``make(buf, b0)``. The
        status is the kernel's:

        * solved: ``value`` is the command [V], the law left as data (made when read);
        * :data:`~mpc_muscle.qp.flat_rebuild_kernel.PRELUDE_REFUSED` (or no warm box QP yet, no
          started history): nothing written, ``value`` NaN;
        * :data:`~mpc_muscle.qp.flat_rebuild_kernel.MODEL_REFUSED`: ``p`` written, the law
          unchanged, nothing solved; ``value`` is ``u(k-1)`` for :meth:`solve_prepared`;
        * cycling, not positive definite, non-finite: the law adopted and solved by the
          strategy (:meth:`MPC.use_law`, the MPC's solve), ``value`` the command.
        """
        strategy = self._strategy
        ws = strategy.warm_arrays() if isinstance(strategy, ExactBoxSolve) else None
        if ws is None or not self._hist.started:
            return PRELUDE_REFUSED, math.nan
        key, v, lo, hi = ws
        u_prev = self._u_last - self.u_op
        t0 = time.perf_counter()
        buf, b0, st, it, v0, bits = rebuild_solve(theta, *head, self._p, r, lo, hi, key, v, y,
                                                  u_prev)
        dt = time.perf_counter() - t0
        if st == SOLVED:
            assert isinstance(strategy, ExactBoxSolve)
            u, self.info = strategy.record_solved(it, dt, v0, bits, self.u_op, self.u_min,
                                                  self.u_max)
            self._pending = (make, buf, b0)
            if u != u:  # NaN: hold, as _solve
                return st, self._hold("fallback")
            self._u_last = u
            return st, u
        if st == PRELUDE_REFUSED:
            return st, math.nan
        if st == MODEL_REFUSED:
            return st, u_prev
        self.use_law(make(buf, b0))   # the strategy solves it again, hands it on as before
        return st, self._solve(u_prev, False)

    def solve_prepared(self, u_prev: float) -> float:
        """Solve the QP of the ``p`` written by :meth:`solve_rebuilt` (``u(k-1)`` deviation)."""
        return self._solve(u_prev, False)


#: the MPC class of each substituted certified solver (fault injection), made once
_MPC_CLASSES: dict[type[CertifiedSolver], type[StepMPC]] = {CertifiedSolver: StepMPC}


def mpc_class(solver_class: type[CertifiedSolver]) -> type[StepMPC]:
    """Return the MPC class the adaptive MPC steps with, its iterative path on ``solver_class``."""
    cls = _MPC_CLASSES.get(solver_class)
    if cls is None:
        cls = _MPC_CLASSES[solver_class] = cast("type[StepMPC]", type(
            f"MPC_{solver_class.__name__}", (StepMPC,), {"certified_solver": solver_class}))
    return cls


def regressor_index(model: ARX) -> NDArray[np.int64]:
    """Return the indices of ``phi(k-1)`` (:meth:`ARX.regressor`) in ``[x(k-1); u(k-1)]``.

    ``phi = [x[:na], us[nk-1 : nk-1+nb]]`` with ``us = [u(k-1), x[na:]]``.
    """
    na, nb, nk, nx = model.na, model.nb, model.nk, model.nx
    us = [nx, *range(na, nx)]
    return np.array(list(range(na)) + us[nk - 1: nk - 1 + nb], dtype=np.int64)


class FlatLawMaker:
    """``(buf, B0) -> MPCLaw``: the lean law of a flat rebuild's array, for ``mpc``'s design.

    The law :meth:`MPCLaw.lean <mpc_muscle.qp.mpc_law.MPCLaw.lean>` returns for
    ``(FlatStepResponse(buf), A0, B0, input_space=(P_v, F_v))`` (the matrices views of
    ``buf``), made without the dataclass ``__init__`` (17 frozen assignments, ~3 us): the same
    fields (tests/test_ampc_fast_path.py).
    """

    __slots__ = ("_cuts", "_fields", "_layout", "_mpc")

    def __init__(self, mpc: StepMPC, layout: FlatLayout) -> None:
        self._mpc = mpc
        self._layout = layout
        (pa, pb), (fa, fb), (aa, ab) = (layout.offsets["Pv"], layout.offsets["Fv"],
                                        layout.offsets["A0"])
        self._cuts = (pa, pb, layout.shapes["Pv"], fa, fb, layout.shapes["Fv"], aa, ab)
        self._fields: tuple[MPCLaw, dict[str, Any]] | None = None

    def __call__(self, buf: Array, B0: float) -> MPCLaw:
        """Return the law of ``buf`` (the rebuild's array) and ``B0`` (the model's ``b_0``)."""
        pa, pb, ps, fa, fb, fs, aa, ab = self._cuts
        law = self._mpc.adopted_law   # of this design; never a pending one
        fields = self._fields
        if fields is None or fields[0] is not law:
            fields = self._fields = (law, {f: law.__dict__[f] for f in _LAW_FIELDS})
        new = object.__new__(MPCLaw)
        d = new.__dict__
        d.update(fields[1])
        d["A0"], d["B0"], d["source"] = buf[aa:ab], B0, FlatStepResponse(buf, self._layout)
        d["gain"], d["input_space"] = None, (buf[pa:pb].reshape(ps), buf[fa:fb].reshape(fs))
        return new
