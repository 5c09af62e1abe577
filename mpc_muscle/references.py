"""Reference signals r(t) [mm] for closed-loop experiments (SPEC section 9).

Each reference is a frozen dataclass: call it with times [s] to get displacements [mm];
``config()`` gives the dictionary stored in run metadata. Thesis defaults: sine 0.2 Hz,
amplitude 25 mm, offset 95 mm (75 mm under 3.5 kg).
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import finite_array, finite_float, one_of, positive_float, positive_int

Array = NDArray[np.float64]


class Reference:
    """Base class: ``r(t)`` [mm] for an array of times [s]."""

    def __call__(self, t: ArrayLike) -> Array:  # pragma: no cover - abstract
        """Return r(t) [mm] for times ``t`` [s], in the shape of ``t``."""
        raise NotImplementedError

    def config(self) -> dict[str, Any]:
        """Return the type and parameters, for run metadata."""
        d = asdict(self) if hasattr(self, "__dataclass_fields__") else {}  # type: ignore
        d = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}
        return {"type": type(self).__name__, **d}


@dataclass(frozen=True)
class Sine(Reference):
    """``offset + amplitude sin(2 pi frequency t + phase)`` [mm]; frequency [Hz], phase [rad]."""

    offset: float = 95.0
    amplitude: float = 25.0
    frequency: float = 0.2
    phase: float = 0.0

    def __post_init__(self) -> None:
        finite_float("offset", self.offset, "mm")
        finite_float("amplitude", self.amplitude, "mm", lo=0.0)
        finite_float("frequency", self.frequency, "Hz", lo=0.0)
        finite_float("phase", self.phase, "rad")

    def __call__(self, t: ArrayLike) -> Array:
        """Return the sine r(t) [mm] at times ``t`` [s], in the shape of ``t``."""
        tt = np.asarray(t, dtype=float)
        y = self.offset + self.amplitude * np.sin(2 * math.pi * self.frequency * tt + self.phase)
        return cast("Array", y)


@dataclass(frozen=True)
class Rectangle(Reference):
    """Square wave between ``low`` and ``high`` [mm] with ``period`` [s] and ``duty`` (0-1)."""

    low: float = 70.0
    high: float = 120.0
    period: float = 10.0
    duty: float = 0.5

    def __post_init__(self) -> None:
        finite_float("low", self.low, "mm")
        finite_float("high", self.high, "mm")
        positive_float("period", self.period, "s")
        finite_float("duty", self.duty, "-", lo=0.0, hi=1.0)

    def __call__(self, t: ArrayLike) -> Array:
        """Return r(t) [mm]: ``high`` for the first ``duty`` of each period, else ``low``.

        Times ``t`` [s]; the result has the shape of ``t``.
        """
        ph = np.mod(np.asarray(t, dtype=float), self.period) / self.period
        return np.where(ph < self.duty, self.high, self.low).astype(float)


@dataclass(frozen=True)
class Step(Reference):
    """``initial`` before ``t_step`` [s], ``final`` from then on [mm]."""

    final: float = 100.0
    t_step: float = 0.0
    initial: float = 0.0

    def __post_init__(self) -> None:
        finite_float("final", self.final, "mm")
        finite_float("t_step", self.t_step, "s", lo=0.0)
        finite_float("initial", self.initial, "mm")

    def __call__(self, t: ArrayLike) -> Array:
        """Return r(t) [mm] at times ``t`` [s] (``final`` from ``t_step`` on), shape of ``t``."""
        tt = np.asarray(t, dtype=float)
        return np.where(tt >= self.t_step, self.final, self.initial).astype(float)


@dataclass(frozen=True)
class Staircase(Reference):
    """Each of ``levels`` [mm] held for ``hold`` [s], then the last one (Fig. 4.8)."""

    levels: tuple[float, ...] = (0.0, 30.0, 60.0, 90.0, 120.0, 90.0, 60.0, 30.0, 0.0)
    hold: float = 5.0

    def __post_init__(self) -> None:
        finite_array("levels", self.levels, "mm", min_len=1)
        positive_float("hold", self.hold, "s")

    def __call__(self, t: ArrayLike) -> Array:
        """Return the level [mm] held at each time of ``t`` [s], in the shape of ``t``."""
        lv = np.asarray(self.levels, dtype=float)
        idx = np.clip((np.asarray(t, dtype=float) // self.hold).astype(int), 0, lv.size - 1)
        return cast("Array", lv[idx])


@dataclass(frozen=True)
class PRBSReference(Reference):
    """Maximum-length PRBS between ``low`` and ``high`` [mm], bits of ``bit_time`` [s]."""

    low: float = 60.0
    high: float = 110.0
    bit_time: float = 2.0
    seed: int = 0
    n_bits: int = 1023

    def __post_init__(self) -> None:
        finite_float("low", self.low, "mm")
        finite_float("high", self.high, "mm")
        positive_float("bit_time", self.bit_time, "s")
        positive_int("n_bits", self.n_bits)

    def __call__(self, t: ArrayLike) -> Array:
        """Return the PRBS level [mm] at each time of ``t`` [s], in the shape of ``t``."""
        from .ident.prbs import prbs

        bits = prbs(self.n_bits, 1, (self.low, self.high), seed=self.seed)
        idx = np.clip((np.asarray(t, dtype=float) // self.bit_time).astype(int), 0,
                      self.n_bits - 1)
        return cast("Array", bits[idx])


@dataclass(frozen=True)
class Samples(Reference):
    """Tabulated reference ``r`` [mm] at times ``t`` [s], linearly interpolated (held after)."""

    t: tuple[float, ...] = field(default=(0.0,))
    r: tuple[float, ...] = field(default=(0.0,))
    source: str = ""

    def __post_init__(self) -> None:
        tt = finite_array("t", self.t, "s", min_len=1)
        rr = finite_array("r", self.r, "mm", min_len=1)
        if tt.shape != rr.shape:
            raise ValueError("t and r must have the same length")
        if tt.size > 1 and np.any(np.diff(tt) <= 0):
            raise ValueError("t must be strictly increasing [s]")

    def __call__(self, t: ArrayLike) -> Array:
        """Return r(t) [mm] interpolated at times ``t`` [s], in the shape of ``t``."""
        y = np.interp(np.asarray(t, dtype=float), np.asarray(self.t), np.asarray(self.r))
        return cast("Array", y)

    @classmethod
    def from_csv(cls, path: str | os.PathLike[str], *, time: str = "t", column: str = "r"
                 ) -> Samples:
        """Read columns ``time`` and ``column`` of a text log (headers may carry ``[unit]``).

        The file is read as every log is (:func:`mpc_muscle.ident.logs.read_table`: delimiter,
        comments and units of the header); the time is converted to seconds, ``column`` to
        millimetres (``t [ms]``, ``r [m]`` are accepted).
        """
        from .ident.logs import read_table

        table = read_table(path)
        names = {n: table.find(n) for n in (time, column)}
        for n, found in names.items():
            if found is None:
                raise ValueError(f"column {n!r} not in {path}: {list(table.headers)}")
        t = table.column(str(names[time]), "t")[0]
        r = table.column(str(names[column]), "reference")[0]
        return cls(tuple(float(x) for x in t), tuple(float(x) for x in r), source=str(path))

    def config(self) -> dict[str, Any]:
        """Return the type, the source file and the number of samples, for run metadata."""
        return {"type": "Samples", "source": self.source, "n": len(self.t)}


@dataclass(frozen=True)
class Constant(Reference):
    """A constant reference [mm]."""

    value: float = 100.0

    def __post_init__(self) -> None:
        finite_float("value", self.value, "mm")

    def __call__(self, t: ArrayLike) -> Array:
        """Return ``value`` [mm] in the shape of ``t`` [s]."""
        return np.full(np.shape(np.asarray(t, dtype=float)), float(self.value))


#: thesis sine (sections 5.2 and 5.6.4): offset [mm] without / with load, amplitude [mm],
#: frequency [Hz]
THESIS_OFFSET_NO_LOAD = 95.0
THESIS_OFFSET_LOADED = 75.0
THESIS_AMPLITUDE = 25.0
THESIS_FREQUENCY = 0.2

#: the reference kinds of configuration files, sweeps and the CLI, and their classes
REFERENCE_KINDS: dict[str, type[Reference]] = {
    "sine": Sine, "rectangle": Rectangle, "step": Step, "staircase": Staircase,
    "prbs": PRBSReference, "constant": Constant, "csv": Samples,
}


def thesis_offset(load_kg: float) -> float:
    """Return the thesis sine's offset [mm] for a load [kg]: 95 mm without load, 75 mm with."""
    return THESIS_OFFSET_NO_LOAD if float(load_kg) == 0.0 else THESIS_OFFSET_LOADED


def thesis_sine(load_kg: float = 0.0, frequency: float = THESIS_FREQUENCY,
                amplitude: float = THESIS_AMPLITUDE) -> Sine:
    """Return the thesis reference ``offset(load) + 25 sin(2 pi 0.2 t)`` [mm] (load [kg])."""
    return Sine(offset=thesis_offset(load_kg), amplitude=amplitude, frequency=frequency)


def random_levels(n: int, low: float = 0.0, high: float = 130.0, hold: int = 5,
                  seed: int = 0) -> Array:
    """Return ``n`` reference samples [mm]: levels uniform in ``[low, high]`` [mm], each held.

    Each level is held ``hold`` samples; the levels come from ``numpy.random.default_rng(seed)``,
    so a longer reference starts with the samples of a shorter one. The defaults are the
    random-level reference on which active sets of a long-horizon MPC rarely repeat (the
    bounded cache of the exact active-set MPC is tested and benchmarked on it). Shape ``(n,)``.
    """
    n = positive_int("n", n)
    hold = positive_int("hold", hold)
    lo = finite_float("low", low, "mm")
    hi = finite_float("high", high, "mm", lo=lo)
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(lo, hi, -(-n // hold)), hold)[:n]


def make_reference(kind: str, **params: Any) -> Reference:
    """Build a reference from its kind and keyword parameters.

    The one reference factory of the CLI, configuration files and sweeps.

    Parameters
    ----------
    kind : str
        One of :data:`REFERENCE_KINDS` (``"csv"``: :meth:`Samples.from_csv` with ``path``,
        optional ``time`` and ``column``).
    **params
        The class's keywords (e.g. ``offset`` [mm], ``amplitude`` [mm], ``frequency`` [Hz] for
        ``"sine"``; ``levels`` [mm] as any sequence for ``"staircase"``).

    Raises
    ------
    ValueError
        Unknown kind, a CSV reference without ``path``, or parameters the class refuses.
    """
    one_of("reference kind", kind, sorted(REFERENCE_KINDS))
    if kind == "csv":
        if "path" not in params:
            raise ValueError("reference kind 'csv' needs a 'path'")
        kw = dict(params)
        return Samples.from_csv(kw.pop("path"), **kw)
    if kind == "staircase" and "levels" in params:
        params = {**params, "levels": tuple(params["levels"])}
    try:
        return REFERENCE_KINDS[kind](**params)
    except TypeError as exc:   # an unknown keyword
        raise ValueError(f"reference {kind!r}: {exc}") from None


def shaped_reference(kind: str, offset: float, amplitude: float,
                     frequency: float) -> Reference:
    """Return a reference of ``kind`` about ``offset`` [mm] with ``amplitude`` [mm].

    The form of the CLI's ``simulate`` flags.
    ``frequency`` [Hz] is the sine's frequency and the rectangle's 1 / period (a 10 s period for
    ``frequency <= 0``); a step goes from ``offset`` to ``offset + amplitude`` at t = 1 s; a
    constant stays at ``offset``.
    """
    shapes: dict[str, dict[str, Any]] = {
        "sine": {"offset": offset, "amplitude": amplitude, "frequency": frequency},
        "step": {"final": offset + amplitude, "t_step": 1.0, "initial": offset},
        "rectangle": {"low": offset - amplitude, "high": offset + amplitude,
                      "period": 1.0 / frequency if frequency > 0 else 10.0},
        "constant": {"value": offset},
    }
    one_of("reference", kind, shapes)
    return make_reference(kind, **shapes[kind])


def as_reference(reference: Any, Ts: float | None = None) -> Reference:
    """Return a :class:`Reference` made from ``reference``.

    ``reference`` is a Reference, a number (constant) [mm], a callable ``r(t)`` [mm] or samples
    ``r(0), r(1), ..`` [mm] at ``Ts`` [s] (held at the last value after the end).
    """
    if isinstance(reference, Reference):
        return reference
    if isinstance(reference, (int, float)) and not isinstance(reference, bool):
        return Constant(float(reference))
    if callable(reference):
        return _Callable(reference)
    if isinstance(reference, (list, tuple, np.ndarray)) and Ts is not None:
        r = finite_array("reference", reference, "mm", min_len=1)
        return Samples(tuple(np.arange(r.size) * float(Ts)), tuple(r), source="array")
    raise ValueError(f"reference must be a Reference, a number [mm], a callable r(t) [mm] or "
                     f"an array of samples r(k) [mm], got {_shown(reference)}")


def _shown(value: Any) -> str:
    """``repr(value)``, cut to 60 characters (a message shows what it refused)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


@dataclass(frozen=True)
class _Callable(Reference):
    fn: Any = None

    #: a Python function is not data: a run following it cannot be rerun from its record
    recordable = False

    @property
    def unrecordable_reason(self) -> str:
        """Why a run with this reference cannot be reproduced from its record."""
        return (f"the reference is a Python function r(t) "
                f"({getattr(self.fn, '__name__', repr(self.fn))!r}), which the record cannot "
                "hold; use a Reference (Sine, Step, Staircase, Samples ...) to make the run "
                "reproducible")

    def __call__(self, t: ArrayLike) -> Array:
        tt = np.asarray(t, dtype=float)
        got = self.fn(tt)
        try:
            out = np.asarray(got, dtype=float)
            if np.asarray(got).dtype.kind not in "iuf":
                raise TypeError
            return cast("Array", np.broadcast_to(out, tt.shape).copy())
        except (TypeError, ValueError):
            raise ValueError(f"reference r(t) {getattr(self.fn, '__name__', '')} must return "
                             f"real numbers [mm] (one value, or one per time t [s]), got "
                             f"{_shown(got)}") from None

    def config(self) -> dict[str, Any]:
        return {"type": "callable", "name": getattr(self.fn, "__name__", repr(self.fn))}
