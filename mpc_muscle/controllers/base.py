"""The controller protocol shared by every controller, and its per-step diagnostics.

Step semantics (SPEC section 11): ``u = ctrl.step(y, r)`` at time k, ``y`` the measured
displacement l(k) [mm], ``r`` the reference preview ``r(k+1) .. r(k+H)`` [mm] (shorter previews
are extended with their last value; a scalar is a constant reference). Before the first step a
controller assumes the plant was at rest at the first measurement: past outputs equal y(0) and
past inputs are 0. The returned ``u`` is the command applied from k to k+1 (a voltage [V], or a
:class:`~mpc_muscle.controllers.onoff.ValveMode` for the On/Off controllers).
"""

from __future__ import annotations

import abc
import math
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass
class StepInfo:
    """Diagnostics of one controller step, for logging.

    Attributes
    ----------
    status : str
        ``"ok"``, ``"solved"``, ``"fast_path"``, ``"unconstrained"``, ``"fallback"`` (solver
        failure, saturated unconstrained move applied), ``"bad_measurement"`` ...
    iterations : int
        Solver iterations (0 when no solver was called).
    solve_time : float
        Wall time spent in the solver [s].
    fast_path : bool
        True when the unconstrained optimum was feasible and returned without a solver call.
    active : tuple of int
        Indices of active inequality constraints (e.g. saturated moves).
    fallback : bool
        True when the returned command is a safe fallback (solver failure, bad measurement).
    extra : dict
        Controller-specific values (parameter estimates, valve mode, cost ...).
    """

    status: str = "ok"
    iterations: int = 0
    solve_time: float = 0.0
    fast_path: bool = False
    active: tuple[int, ...] = ()
    fallback: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


class Controller(abc.ABC):
    """Common interface: ``step(y, r) -> u`` and ``reset()``; diagnostics in :attr:`info`.

    ``step`` is the only method that changes the controller state.
    """

    #: sampling period [s]
    Ts: float
    #: input bounds [V]
    u_min: float = -10.0
    u_max: float = 10.0

    def __init__(self) -> None:
        self.info = StepInfo()

    @abc.abstractmethod
    def step(self, y: float, r: ArrayLike | float) -> Any:
        """Return the command applied from k to k+1, given l(k) [mm] and r(k+1 ..) [mm]."""

    @abc.abstractmethod
    def reset(self) -> None:
        """Forget all history; the next ``step`` is treated as the first one."""


def model_matrices(model: Any) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                         NDArray[np.float64], int]:
    """Return ``(A, B, C, na)`` of an ARX-form model, validated.

    ``A (nx, nx)``, ``B (nx, 1)``, ``C (1, nx)``, all finite; ``ValueError`` naming ``model``
    otherwise.
    """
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


def preview_length(controller: Any) -> int:
    """Return the reference preview a controller reads [samples] (``preview``, ``Hp``, ...).

    A compiled controller (:mod:`mpc_muscle.codegen`) states its ``preview``; the Python
    controllers their horizon. The closed loop and the real-time loop feed that many values.
    """
    for name in ("preview", "Hp", "horizon"):
        v = getattr(controller, name, None)
        if isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1:
            return int(v)
    return 1


#: Largest reference magnitude accepted [mm] (a kilometre, as :data:`MAX_MEASUREMENT`): a
#: reference beyond it is refused like a non-finite one (the exported C the same way).
MAX_REFERENCE = 1e6


def _refuse_reference(a: NDArray[np.float64]) -> None:
    """Raise the ValueError for the first reference value outside +-MAX_REFERENCE (or NaN)."""
    i = int(np.flatnonzero(~(np.abs(a) <= MAX_REFERENCE))[0])
    raise ValueError(f"r must contain only finite reference values [mm] within "
                     f"+-{MAX_REFERENCE:g} mm, got {float(a[i])!r} at index {i}")


def _reference_array(r: Any) -> NDArray[np.float64]:
    """Return ``r`` as a flat float array; ``ValueError`` naming ``r`` unless real numbers.

    Text (``"x"``, also ``"95"``), bytes, booleans, complex numbers, ``None``, dicts and
    ragged lists are refused with what was given, not converted.
    """
    try:
        raw = np.asarray(r)
        kind = raw.dtype.kind
        ok = kind in "iuf" or (kind == "O" and all(
            isinstance(v, numbers.Real) and not isinstance(v, bool) for v in raw.ravel()))
        if ok:
            out: NDArray[np.float64] = np.atleast_1d(raw.astype(float)).ravel()
            return out
    except (TypeError, ValueError, OverflowError):
        pass
    shown = repr(r) if len(repr(r)) <= 60 else repr(r)[:57] + "..."
    raise ValueError(f"r must be a real number [mm] or a sequence of them (the preview "
                     f"r(k+1) .. r(k+H)), got {shown}")


def reference_preview(r: ArrayLike | float, H: int) -> NDArray[np.float64]:
    """Return the preview ``r(k+1) .. r(k+H)`` as an array of length ``H`` [mm].

    A scalar is a constant reference; a shorter preview is extended with its last value; a
    longer one is truncated. Entries that are not finite or beyond :data:`MAX_REFERENCE`
    (1e6 mm) raise ``ValueError`` naming ``r`` (a reference is the user's input, not a
    measurement).
    """
    a = _reference_array(r)
    if a.size == 0:
        raise ValueError("r must contain at least one reference value [mm]")
    if not np.all(np.abs(a) <= MAX_REFERENCE):
        _refuse_reference(a)
    if a.size >= H:
        return a[:H]
    out = np.empty(H)
    out[: a.size] = a
    out[a.size:] = a[-1]
    return out


def reference_first(r: ArrayLike | float) -> float:
    """Return ``r(k+1)``, the first value of the preview ``r`` [mm] (see :func:`reference_preview`).

    The per-step form for one-step controllers: a float or a 1-d float array is read directly.
    """
    tr = type(r)
    if tr is float:
        v = r
    elif (tr is np.ndarray and r.ndim == 1 and r.shape[0] > 0  # type: ignore[union-attr]
          and r.dtype.kind == "f"):  # type: ignore[union-attr]
        v = float(r[0])  # type: ignore[index, arg-type]
    else:
        return float(reference_preview(r, 1)[0])
    if not -MAX_REFERENCE <= v <= MAX_REFERENCE:  # type: ignore[operator]  # NaN fails too
        reference_preview(r, 1)  # raises, naming r
    return v  # type: ignore[return-value]


def reference_into(out: NDArray[np.float64], r: ArrayLike | float) -> None:
    """Write the preview of ``r`` (see :func:`reference_preview`) into ``out`` [mm].

    The per-step form: a scalar or a long-enough 1-d float array is copied without building an
    intermediate array.
    """
    H = out.shape[0]
    tr = type(r)
    if tr is float or tr is int:
        if not -MAX_REFERENCE <= r <= MAX_REFERENCE:  # type: ignore[operator]
            reference_preview(r, H)  # raises, naming r
        out[:] = r
    elif (tr is np.ndarray and r.ndim == 1 and r.shape[0] >= H  # type: ignore[union-attr]
          and r.dtype.kind == "f"):  # type: ignore[union-attr]
        out[:] = r[:H]  # type: ignore[index]
        v = out.tolist()      # Python floats: faster than numpy's reductions on a few values
        # the range of min and max; a NaN the sum catches (min / max may skip it)
        if not (-MAX_REFERENCE <= min(v) and max(v) <= MAX_REFERENCE and math.isfinite(sum(v))):
            reference_preview(r, H)
    else:
        out[:] = reference_preview(r, H)


#: Largest plausible measurement magnitude [mm]; beyond it a sample is a sensor fault.
MAX_MEASUREMENT = 1e6


def measurement_value(y: Any) -> float:
    """``y`` as a float, or NaN when it is not a usable real scalar (a bad measurement).

    Only real numbers count (``int``, ``float``, numpy real scalars and 0-d arrays); strings,
    complex numbers, ``None``, arrays of several values, integers beyond the float range
    (``float(10**400)`` raises ``OverflowError``) and magnitudes beyond
    :data:`MAX_MEASUREMENT` (1e6 mm, a kilometre: a sensor fault whatever the muscle, and
    far from where the predictions would overflow) are bad measurements, never exceptions.
    """
    if type(y) is float:
        return y if -MAX_MEASUREMENT <= y <= MAX_MEASUREMENT else math.nan
    if isinstance(y, bool) or not isinstance(y, (numbers.Real, np.ndarray)):
        return math.nan
    if isinstance(y, np.ndarray) and (y.ndim != 0 or y.dtype.kind not in "iuf"):
        return math.nan
    try:
        v = float(y)
    except (TypeError, ValueError, OverflowError):
        return math.nan
    return v if -MAX_MEASUREMENT <= v <= MAX_MEASUREMENT else math.nan


def is_finite_scalar(y: Any) -> bool:
    """Return True when ``y`` is a finite real scalar.

    That is, a usable measurement [mm], see :func:`measurement_value`.
    """
    return math.isfinite(measurement_value(y))
