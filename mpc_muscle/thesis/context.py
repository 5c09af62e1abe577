"""The evaluation context of the scorecard: the rig, the protocol's lengths, a per-run cache.

One :class:`Context` is one evaluation of (some of) the rows on one rig: it holds the
:class:`~mpc_muscle.rig.RigParameters` (None: the shipped default rig), whether the quick
protocol runs, the seed, and a cache so that several rows sharing a run (the PI at 0 and
3.5 kg feeds four rows) run it once. A calibration evaluating a candidate rig hundreds of times
makes one context per candidate (:func:`mpc_muscle.thesis.evaluate`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable, Hashable
from typing import Any, TypeVar

from .._validate import positive_float
from ..rig import RigParameters, VirtualRig
from .card import Measured

__all__ = ["DURATION", "QUICK_DURATION", "SEED", "SKIP", "Context", "params_digest",
           "study_context"]

#: closed-loop run length [s] of the full protocol (Table 5.2, 5.4 style runs)
DURATION = 30.0
#: closed-loop run length [s] of the quick protocol
QUICK_DURATION = 20.0
#: seconds at the start left out of every closed-loop metric (the start-up from rest)
SKIP = 5.0
#: the seed of every rig's sensor noise and of every PRBS
SEED = 1

T = TypeVar("T")


def params_digest(params: RigParameters | None) -> str:
    """SHA-256 (first 16 hex digits) of the rig parameters' values (None: the shipped rig)."""
    P = RigParameters.load() if params is None else params
    text = json.dumps({k: repr(v) for k, v in dataclasses.asdict(P).items()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class Context:
    """One evaluation of scorecard rows on one rig (module docstring).

    Parameters
    ----------
    params : RigParameters or None
        The rig (None: ``models/virtual-rig.toml``).
    quick : bool
        Quick protocol: closed-loop runs of :data:`QUICK_DURATION` instead of
        :data:`DURATION`, 3 hysteresis cycles instead of 5, the Bouc-Wen fits from one
        start instead of 3, no probes; the identification protocol is the same in both.
    seed : int
        Seed of the rig noise and of the PRBS inputs.
    duration : float, optional
        Override of the closed-loop run length [s] (the studies' ``--duration``; > 0).
    """

    def __init__(self, params: RigParameters | None = None, *, quick: bool = True,
                 seed: int = SEED, duration: float | None = None) -> None:
        if params is not None and not isinstance(params, RigParameters):
            raise ValueError(f"params must be RigParameters or None, got "
                             f"{type(params).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ValueError(f"seed must be an int, got {seed!r}")
        self.params = params
        self.quick = bool(quick)
        self.seed = seed
        d = (QUICK_DURATION if self.quick else DURATION) if duration is None else \
            positive_float("duration", duration, "s")
        self.duration = d
        self.duration_override = duration is not None
        self.skip = min(SKIP, d / 2.0)
        self.cache: dict[Hashable, Any] = {}
        self._measured: dict[str, Measured] = {}
        self._digest: str | None = None

    @property
    def default_rig(self) -> bool:
        """Whether the context runs the shipped rig (``params`` None or equal to it)."""
        return self.params is None or self.params == RigParameters.load()

    @property
    def digest(self) -> str:
        """:func:`params_digest` of the context's rig."""
        if self._digest is None:
            self._digest = params_digest(self.params)
        return self._digest

    def memo(self, key: Hashable, make: Callable[[], T]) -> T:
        """Return ``cache[key]``, computing it with ``make()`` the first time."""
        if key not in self.cache:
            self.cache[key] = make()
        return self.cache[key]  # type: ignore[no-any-return]

    def rig(self, **kwargs: Any) -> VirtualRig:
        """Return a :class:`VirtualRig` of this context's parameters (seed: the context's)."""
        kwargs.setdefault("seed", self.seed)
        return VirtualRig(params=self.params, **kwargs)

    def measured(self, row_id: str) -> Measured:
        """Return the measurement of row ``row_id`` in this context (measured once)."""
        if row_id not in self._measured:
            from .registry import row

            out = row(row_id).measure(self)
            m = out if isinstance(out, Measured) else Measured(float(out))
            self._measured[row_id] = Measured(float(m.value), dict(m.detail), m.cause)
        return self._measured[row_id]

    def store(self, row_id: str, m: Measured) -> None:
        """Record a measurement of ``row_id`` made elsewhere (a worker process)."""
        self._measured[row_id] = m

    def value(self, row_id: str) -> float:
        """Return the project value of row ``row_id`` in this context (NaN if it gave none)."""
        v = self.measured(row_id).value
        return v if math.isfinite(v) else math.nan

    def describe(self) -> str:
        """Return one line: the protocol, the run length, the seed."""
        return (f"{'quick' if self.quick else 'full'} protocol, runs {self.duration:g} s "
                f"(metrics after {self.skip:g} s), seed {self.seed}")


def study_context(duration: float | None = None) -> Context:
    """Return the context a study measures its rows in: the full protocol, the shipped rig.

    A ``duration`` [s] shorter than :data:`DURATION` (a smoke test) shortens the rows' runs
    too; a longer one is the study's own business (its extra experiments), the rows keep the
    scorecard's protocol, so a study and the scorecard give the same numbers.
    """
    if duration is None or float(duration) >= DURATION:
        return Context(quick=False)
    return Context(quick=False, duration=duration)
