"""How an MPC solves its QP each step: one strategy per solver path.

A strategy keeps the solver's own state (a cache of affine laws, the last active set, OSQP's
factorisation and warm start) for the current :class:`~mpc_muscle.qp.mpc_law.MPCLaw`:
:meth:`adopt` is told of every new law, :meth:`solve` returns the command [V] of parameter
``p`` (NaN for non-finite data: the controller then holds) and the step's
:class:`~mpc_muscle.controllers.base.StepInfo`.

* :class:`UnconstrainedSolve`: ``constrained=False``, the unconstrained law clipped;
* :class:`ExactBoxSolve`: ``solver="active-set"`` / ``"explicit"`` (input bounds only), the
  box QP in the absolute future inputs, over a cache of affine laws for a fixed model
  (:class:`~mpc_muscle.qp.box_active_set.BoxActiveSet`) and warm-started per step for the
  lean laws of the adaptive MPC (:class:`~mpc_muscle.qp.box_warm.WarmBoxQP`);
* :class:`ExactQPSolve`: ``solver="daqp"``, the QP in ``z = [dU; s]`` (any bounds) solved
  exactly by DAQP on one persistent workspace, after the fast-path test;
* :class:`IterativeSolve`: OSQP or a qpsolvers solver, polished and certified by the duality
  gap and completed by DAQP (:class:`~mpc_muscle.qp.certified.CertifiedSolver`), after the
  fast-path test of the unconstrained optimum.
"""

from __future__ import annotations

import math
import time
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ..qp.box_active_set import BoxActiveSet
from ..qp.box_warm import WarmBoxQP, input_space_qp
from ..qp.certified import CertifiedSolver
from ..qp.mpc_law import MPCLaw
from .base import StepInfo

__all__ = ["ExactBoxSolve", "ExactQPSolve", "IterativeSolve", "SolveStrategy",
           "UnconstrainedSolve"]

Array = NDArray[np.float64]

#: a multiplier above this (absolute) marks an active row in ``StepInfo.active``
ACTIVE_TOL = 1e-9


def _fast_path() -> StepInfo:
    return StepInfo(status="fast_path", fast_path=True)


def _active(y: Array) -> tuple[int, ...]:
    """Return the rows whose multiplier exceeds :data:`ACTIVE_TOL` in magnitude."""
    return tuple([i for i, v in enumerate(y.tolist()) if v > ACTIVE_TOL or v < -ACTIVE_TOL])


class SolveStrategy(Protocol):
    """The solver path of an MPC (see the module docs)."""

    def adopt(self, law: MPCLaw, p: Array) -> None:
        """Take a new law (``p``: the current parameter vector)."""

    def solve(self, law: MPCLaw, p: Array, u_prev: float) -> tuple[float, StepInfo]:
        """Command [V] of ``p`` under ``law`` (NaN for non-finite data) and the step's info."""

    def reset(self) -> None:
        """Forget the warm start (the controller was reset)."""


class UnconstrainedSolve:
    """``constrained=False``: ``u = sat(u(k-1) + K0 p)``."""

    def adopt(self, law: MPCLaw, p: Array) -> None:
        """Nothing to prepare."""

    def solve(self, law: MPCLaw, p: Array, u_prev: float) -> tuple[float, StepInfo]:
        """Return the unconstrained law, clipped."""
        return law.unconstrained(p, u_prev), StepInfo(status="unconstrained")

    def reset(self) -> None:
        """Nothing to forget."""


class _SharedWarmBoxQP(WarmBoxQP):
    """:class:`~mpc_muscle.qp.box_warm.WarmBoxQP` whose compiled solve a caller may run itself.

    The adaptive MPC solves the box QP in the same compiled call as its rebuild
    (:meth:`ExactBoxSolve.warm_arrays`, :meth:`ExactBoxSolve.record_solved`), on these arrays.
    """

    def arrays(self) -> tuple[NDArray[np.int64], Array, Array, Array] | None:
        """Return ``(key, v, lo, hi)`` of the compiled solve; None without compiled kernels."""
        if self._qp_kernel is None:
            return None
        return self._karr, self._v, self._lo, self._hi

    def active_of_key(self) -> tuple[int, ...]:
        """Return the active moves of the active set in :meth:`arrays` (``key != 0``)."""
        k = self._karr.tolist()
        return tuple([i for i in range(self.Hu) if k[i] != 0])

    def record_solved(self, active: tuple[int, ...]) -> None:
        """Record a solve run on :meth:`arrays` (solved; its ``active`` moves), as :meth:`solve`."""
        self._keyed = True
        self._active = active


class ExactBoxSolve:
    """The exact box QP of an input-bounded MPC (see the module docs).

    Parameters
    ----------
    explicit : bool
        ``solver="explicit"``: every affine law of a full law built when it is adopted.
    compiled : bool
        The warm-started box QP on the compiled kernels (the adaptive MPC's ``compiled``).
    """

    def __init__(self, explicit: bool, compiled: bool = True) -> None:
        self.explicit = explicit
        self.compiled = compiled
        self._box: BoxActiveSet | None = None
        self._warm: _SharedWarmBoxQP | None = None
        self._use_warm = False
        self._stale = False        # the adopted law is not in the solver yet (lean, gain first)
        self._actives: dict[int, tuple[int, ...]] = {}   # active moves of a bit mask

    @property
    def box(self) -> BoxActiveSet | None:
        """The cache of affine laws of the current full law (None on the warm path)."""
        return self._box

    @property
    def warm_active(self) -> bool:
        """True when the warm-started box QP had an active bound at its last solve."""
        return self._warm is not None and self._warm.had_active

    def adopt(self, law: MPCLaw, p: Array) -> None:
        """Take a full law into a new cache of affine laws, a lean one into the warm box QP."""
        if law.full:
            d = law.qp
            Pv, Fv = input_space_qp(d.P, d.Fq, law.layout.iu)
            self._box = BoxActiveSet(Pv, Fv, d.lo_u, d.hi_u, precompute=self.explicit)
            self._use_warm = self._stale = False
        elif law.gain is not None:
            self._stale = True     # the fast-path test first; the QP data when needed
        else:
            self._to_warm(law)

    def _to_warm(self, law: MPCLaw) -> None:
        wb = self._warm
        if wb is None:
            lay = law.layout
            wb = self._warm = _SharedWarmBoxQP(law.Hu, lay.iu, law.u_min - law.u_op,
                                               law.u_max - law.u_op, compiled=self.compiled)
        if law.input_space is not None:
            wb.set_input_space(*law.input_space)
        else:
            sr: Any = law.source
            wb.set_data(sr.H, sr.ThQE)
        self._box = None
        self._use_warm = True
        self._stale = False

    def warm_arrays(self) -> tuple[NDArray[np.int64], Array, Array, Array] | None:
        """Return ``(key, v, lo, hi)`` of the compiled warm box QP, for a caller's own solve.

        The active set (updated in place by
        :func:`~mpc_muscle.qp.box_qp_kernel.box_qp_kernel`), its solution and the bounds; None
        before the first lean law or without the compiled kernels. The adaptive MPC rebuilds
        and solves in one call, then hands the result to :meth:`record_solved`.
        """
        wb = self._warm
        return None if wb is None else wb.arrays()

    def record_solved(self, iterations: int, solve_time: float, v0: float, bits: int,
                      u_op: float, u_min: float, u_max: float) -> tuple[float, StepInfo]:
        """Return the result of a box QP the caller solved into :meth:`warm_arrays` (solved).

        For a lean law of the compiled rebuild, :meth:`adopt`-ed when it is first read (the
        MPC's :attr:`~mpc_muscle.controllers.mpc.MPC.law`): the active set is recorded as
        :meth:`solve` records it, and the command [V] (clipped to ``u_min .. u_max``, with
        the operating point ``u_op``) and info are what :meth:`solve` returns for it
        (``v0`` the first input of the solution, ``bits`` the bit mask of its active set or
        -1, ``solve_time`` the caller's).
        """
        wb = self._warm
        assert wb is not None
        active = self._actives.get(bits) if bits >= 0 else None
        if active is None:
            active = wb.active_of_key()
            if bits >= 0:
                if len(self._actives) >= 4096:
                    self._actives.clear()
                self._actives[bits] = active
        wb.record_solved(active)
        fast = not active
        info = StepInfo(status="fast_path" if fast else "solved", iterations=iterations,
                        solve_time=solve_time, fast_path=fast, active=active)
        return min(max(v0 + u_op, u_min), u_max), info

    def solve(self, law: MPCLaw, p: Array, u_prev: float) -> tuple[float, StepInfo]:
        """Solve by the fast path or the exact box QP; the command clipped."""
        if self._stale:
            if law.feasible(p):
                if self._use_warm and self._warm is not None:
                    self._warm.forget_active()  # warm start of the next box solve
                return law.unconstrained(p, u_prev), _fast_path()
            self._to_warm(law)
        t0 = time.perf_counter()
        if self._use_warm and self._warm is not None:
            got = self._warm.solve(p)
            if got is None:  # non-finite data
                return math.nan, StepInfo()
            v0, active, it = got
        else:
            assert self._box is not None
            try:
                v0, reg, it = self._box.solve_first(p)
            except ValueError:  # non-finite data
                return math.nan, StepInfo()
            active = reg.active
        dt = time.perf_counter() - t0
        fast = not active  # the unconstrained optimum was feasible
        info = StepInfo(status="fast_path" if fast else "solved", iterations=it, solve_time=dt,
                        fast_path=fast, active=active)
        return min(max(v0 + law.u_op, law.u_min), law.u_max), info

    def reset(self) -> None:
        """Start the cache of affine laws again from the unconstrained one."""
        if self._box is not None:
            self._box.last = self._box.unconstrained


#: a point on DAQP's active set is kept when no row is violated by more than this
ON_ACTIVE_SET_VIOLATION = 1e-9


class ExactQPSolve:
    """``solver="daqp"``: the QP solved exactly by DAQP, after the fast-path test.

    One ``daqp.Model`` per law's matrices (set up when a law is adopted, or for a lean law when
    a step first leaves the fast path); per step only ``q`` and the bounds go in, and DAQP
    starts from the previous active set. DAQP's answer is not certified again (the certified
    path's duality bound and second DAQP solve made this path 9x ``daqp.solve`` on the same QP,
    benchmarks/bench_mpc.py), but answered by the exact optimum on DAQP's active set: DAQP stops
    at a KKT point to its tolerances, and where it stops inside them depends on its version and
    warm start (daqp 0.8.1 left 1.4e-9 V between Python and the exported C's own exact solver
    over a 10,000-step run). The equality-constrained QP of the rows DAQP marks active is solved
    by :func:`~mpc_muscle.qp.polish_kernel.polish_kernel` (the polish of the certified OSQP
    path, with ``P^-1`` and ``L^-1`` computed once per law), and its point kept when it is
    feasible to :data:`ON_ACTIVE_SET_VIOLATION` with multipliers of the right signs (else DAQP's
    own answer). The fast-path test, ``q`` and the bounds come from one compiled call
    (:func:`~mpc_muscle.qp.qp_data_kernel.qp_data_kernel`) into arrays of the law's setup.
    """

    def __init__(self) -> None:
        self._model: Any = None
        self._law: MPCLaw | None = None   # the law whose matrices the model holds
        self._q = self._lo = self._hi = np.zeros(0)
        self._data: tuple[Any, ...] = ()
        self._polish_args: tuple[Any, ...] = ()
        self._polish_rest: tuple[Any, ...] = ()
        self._mask = np.zeros(1, dtype=np.int64)
        self._m = 0
        self._actives: dict[int, tuple[int, ...]] = {}   # active rows of a bit mask
        self._x: Array = np.zeros(0)
        self._kernel: Any = None
        self._polish: Any = None

    def adopt(self, law: MPCLaw, p: Array) -> None:
        """Set up DAQP on a full law's QP now, a lean law's when a step needs it."""
        self._model = None
        self._law = None
        if law.full:
            self._setup(law)

    def _setup(self, law: MPCLaw) -> None:
        import daqp

        from ..qp.exact_backend import SETTINGS
        from ..qp.mpc_qp import BIG
        from ..qp.polish_kernel import polish_workspace
        from ..qp.qp_data_kernel import compiled_daqp_finish, compiled_qp_data

        if self._kernel is None:
            self._kernel, self._polish = compiled_qp_data(), compiled_daqp_finish()
        d = law.qp
        P, A = np.array(d.Pqp, dtype=float), np.array(d.Aqp, dtype=float)
        nz, m = P.shape[0], A.shape[0]
        Cchk = law.Cchk
        # [q; lo; hi] in one array (the slack's weight stays in q), views for DAQP
        out = np.empty(nz + 2 * m)
        q, lo, hi = out[:nz], out[nz:nz + m], out[nz + m:]
        q[:] = d.q_soft
        lo[:], hi[:] = d.l0, d.u0
        model = daqp.Model()
        flag, _ = model.setup(P.copy(), q.copy(), A.copy(), hi.copy(), lo.copy(),
                              np.zeros(m, dtype=np.int32))
        if flag < 0:
            raise ValueError(f"DAQP setup failed (exit flag {flag}): the QP's Hessian must be "
                             f"positive definite")
        settings = model.settings
        settings.update(SETTINGS)
        model.settings = settings
        # P = L L^T (DAQP accepted P: positive definite), L^-1 and P^-1 for the polish
        Li = np.tril(np.linalg.inv(np.linalg.cholesky(P)))
        dims = np.array([Cchk.shape[0], law.Hu, m, nz], dtype=np.int64)
        W = np.ascontiguousarray(np.vstack([Cchk, d.Fq, d.Lb]), dtype=float)
        bnd = np.concatenate([law.base.clo, law.base.chi, d.l0, d.u0]).astype(float)
        self._data = (W, bnd, dims, out)
        self._q, self._lo, self._hi = q, lo, hi
        self._x = np.zeros(nz + m)
        S = np.ascontiguousarray(np.vstack([P, Li.T @ Li, Li, A]), dtype=float)
        self._polish_args = (S, out)
        self._mask = np.zeros(1, dtype=np.int64)
        self._polish_rest = (self._x, *polish_workspace(nz, m), dims, ON_ACTIVE_SET_VIOLATION,
                             BIG, ACTIVE_TOL, self._mask)
        self._m = m
        self._model, self._law = model, law

    def solve(self, law: MPCLaw, p: Array, u_prev: float) -> tuple[float, StepInfo]:
        """Solve by the fast path, else DAQP (a failure: the clipped law, flagged)."""
        if self._law is not law:
            if law.feasible(p):
                return law.unconstrained(p, u_prev), _fast_path()
            if not math.isfinite(p.sum()):
                return math.nan, StepInfo()
            self._setup(law)
        code = self._kernel(p, *self._data)
        if code == 1:
            return law.unconstrained(p, u_prev), _fast_path()
        if code < 0:
            return math.nan, StepInfo()
        t0 = time.perf_counter()
        model = self._model
        model.update(f=self._q, bupper=self._hi, blower=self._lo)
        x, _, flag, info = model.solve()
        it = info["iterations"]
        if flag == 1 and math.isfinite(x[0]):
            lam = info["lam"]
            err = self._polish(*self._polish_args, lam, *self._polish_rest)
            x0 = float(self._x[0]) if err < math.inf else float(x[0])
            dt = time.perf_counter() - t0
            if self._m <= 62:      # the active rows from the kernel's bit mask, cached
                bits = int(self._mask[0])
                active = self._actives.get(bits)
                if active is None:
                    if len(self._actives) >= 4096:
                        self._actives.clear()
                    active = self._actives[bits] = _active(lam)
            else:
                active = _active(lam)
            info_ = StepInfo(status="solved", iterations=it, solve_time=dt, active=active)
            return min(max(u_prev + x0 + law.u_op, law.u_min), law.u_max), info_
        dt = time.perf_counter() - t0
        self._law = None          # a fresh workspace next time
        return law.unconstrained(p, u_prev), StepInfo(
            status="fallback", iterations=it, solve_time=dt, fallback=True,
            extra={"solver_status": f"daqp exit flag {flag}"})

    def reset(self) -> None:
        """Start the next solve cold (a fresh workspace), as a new controller's would."""
        self._law = None


class IterativeSolve:
    """OSQP / qpsolvers, certified and completed by DAQP, after the fast-path test.

    Parameters
    ----------
    solver_class : type
        :class:`~mpc_muscle.qp.certified.CertifiedSolver` or a substitute (fault injection).
    solver : str
        Backend name (``"osqp"``, a qpsolvers name).
    settings : dict
        Backend settings.
    soft_weight : float or None
        The soft output bound's weight (OSQP then solves for ``s sqrt(w)``); None without one.
    """

    def __init__(self, solver_class: type[CertifiedSolver], solver: str,
                 settings: dict[str, Any], soft_weight: float | None) -> None:
        self._cls, self._name, self._settings = solver_class, solver, dict(settings)
        self._soft_weight = soft_weight
        self.qp: CertifiedSolver | None = None
        self._stale = False
        self._q: Array | None = None

    def adopt(self, law: MPCLaw, p: Array) -> None:
        """Put a full law into the solver now, a lean one when a step leaves the fast path."""
        if not law.full:
            self._stale = True
            return
        prob = law.problem(p)
        if self.qp is None:
            settings = dict(self._settings)
            nz = prob.P.shape[0]
            if self._name == "osqp":
                # the slack's weight is ~1e4 times the moves': solve for s sqrt(w)
                scale = np.ones(nz)
                if self._soft_weight is not None:
                    scale[law.Hu] = 1.0 / math.sqrt(self._soft_weight)
                settings["var_scale"] = scale
            self.qp = self._cls(prob, self._name, **settings)
            self._q = np.full(nz, law.qp.q_soft)
        else:
            self.qp.update(q=prob.q, l=prob.l, u=prob.u, P=prob.P, A=prob.A)
        self._stale = False

    def solve(self, law: MPCLaw, p: Array, u_prev: float) -> tuple[float, StepInfo]:
        """Solve by the fast path, else the certified QP (both failing: the clipped law)."""
        if law.feasible(p):
            return law.unconstrained(p, u_prev), _fast_path()
        qp, q = self.qp, self._q
        assert qp is not None
        assert q is not None
        d = law.qp
        if self._stale:
            qp.update(P=d.Pqp)
            self._stale = False
        if not math.isfinite(p.sum()):
            return math.nan, StepInfo()
        q[: law.Hu] = d.Fq @ p
        off = d.Lb @ p
        qp.update_vectors(q, d.l0 - off, d.u0 - off)
        res = qp.solve()
        sol = res.solution
        extra: dict[str, Any] = {}
        if res.error_bound is not None:
            extra["error_bound"] = res.error_bound
        if res.exact:
            extra["solver_status"] = res.primary.status.value
        if res.ok:
            if res.exact:
                extra["exact_solver"] = "daqp"
            info = StepInfo(status="solved", iterations=res.iterations,
                            solve_time=res.solve_time,
                            active=() if sol.y is None else _active(sol.y), extra=extra)
            return min(max(u_prev + float(sol.x[0]) + law.u_op, law.u_min), law.u_max), info
        # both solvers failed: the saturated unconstrained move, flagged
        return law.unconstrained(p, u_prev), StepInfo(
            status="fallback", iterations=res.iterations, solve_time=res.solve_time,
            fallback=True, extra=extra)

    def reset(self) -> None:
        """OSQP starts again from zero (primal and dual)."""
        if self.qp is not None:
            self.qp.warm_start(x=np.zeros(self.qp.n), y=np.zeros(self.qp.m))
