"""Reference signals r(t) [mm] for closed-loop experiments (SPEC section 9).

Each reference is a frozen dataclass: call it with times [s] to get displacements [mm];
``config()`` gives the dictionary stored in run metadata. Thesis defaults: sine 0.2 Hz,
amplitude 25 mm, offset 95 mm (75 mm under 3.5 kg).
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import finite_array, finite_float, positive_float, positive_int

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
        return self.offset + self.amplitude * np.sin(2 * math.pi * self.frequency * tt
                                                     + self.phase)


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
        return lv[idx]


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
        return bits[idx]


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
        return np.interp(np.asarray(t, dtype=float), np.asarray(self.t), np.asarray(self.r))

    @classmethod
    def from_csv(cls, path: str | os.PathLike[str], *, time: str = "t", column: str = "r"
                 ) -> Samples:
        """Read columns ``time`` [s] and ``column`` [mm] (headers may carry ``[unit]``)."""
        import csv

        p = Path(path)
        with open(p, newline="") as fh:
            rows = list(csv.reader(fh))
        names = [h.split("[")[0].strip().lower() for h in rows[0]]
        for n in (time, column):
            if n.lower() not in names:
                raise ValueError(f"column {n!r} not in {path}: {names}")
        it, ir = names.index(time.lower()), names.index(column.lower())
        data = np.array([[float(x) for x in r] for r in rows[1:] if r])
        return cls(tuple(data[:, it]), tuple(data[:, ir]), source=str(p))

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
    raise ValueError("reference must be a Reference, a number [mm], a callable r(t) [mm] or "
                     "an array of samples r(k) [mm]")


@dataclass(frozen=True)
class _Callable(Reference):
    fn: Any = None

    def __call__(self, t: ArrayLike) -> Array:
        tt = np.asarray(t, dtype=float)
        out = np.asarray(self.fn(tt), dtype=float)
        return np.broadcast_to(out, tt.shape).copy()

    def config(self) -> dict[str, Any]:
        return {"type": "callable", "name": getattr(self.fn, "__name__", repr(self.fn))}
