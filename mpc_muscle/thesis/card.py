"""Scorecard rows: what the thesis states, the claim, the verdict rule (SPEC section 13).

A :class:`Row` is one numbered thesis experiment of chapters 3-6: where it is in the text
(``source``), what is measured (``quantity``, ``unit``), the thesis's value (a number, or for a
stated finding the claim as text), the claim the thesis makes about it (:class:`Claim`), the
protocol (the conditions and every assumption where the thesis is silent), the study script
that shows it, and ``measure(ctx)``, which runs it on the rig of ``ctx``
(:class:`~mpc_muscle.thesis.context.Context`).

The verdict rule (:func:`verdict`), written once:

* a numeric row (``kind="number"``): ``ratio = project / thesis``; ``"reproduced"`` when the
  claim holds and ``1/1.5 <= ratio <= 1.5``; ``"direction"`` when the claim holds but the
  ratio is outside; ``"not reproduced"`` otherwise. Without an explicit claim the claim is
  "same sign" (``ratio > 0``).
* a finding (``kind="finding"``, the thesis gives a claim, not a number): ``"reproduced"``
  when the claim holds, else ``"not reproduced"``; ratio None.
* ``kind="conflicting"``: the thesis contradicts itself; the row cites both passages
  (``citations``: text and the value each implies) and says which one the project is closer
  to (``side``); verdict ``"conflicting"``.

Poles are compared as time constants ``-Ts / ln(pole)`` [s]: a ratio of two poles near 1
means nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from .._validate import one_of

if TYPE_CHECKING:  # pragma: no cover
    from .context import Context

__all__ = ["KINDS", "RATIO_BAND", "VERDICTS", "Claim", "Measured", "Probe", "Row", "above",
           "above_row", "below", "between", "safe_ratio", "same_sign", "time_constant", "verdict"]

#: the verdict words (SPEC section 13)
VERDICTS = ("reproduced", "direction", "not reproduced", "conflicting")
#: row kinds
KINDS = ("number", "finding", "conflicting")
#: a numeric row is reproduced within this factor of the thesis's value
RATIO_BAND = 1.5


@dataclass(frozen=True)
class Claim:
    """A direction the thesis states, as a predicate on the project's value.

    Attributes
    ----------
    text : str
        The claim in words, e.g. ``"> 1"``.
    test : callable
        ``test(value, ctx) -> bool``; ``ctx`` lets a claim refer to another row's value.
    """

    text: str
    test: Callable[[float, Any], bool] = field(repr=False, compare=False)

    def holds(self, value: float, ctx: Any = None) -> bool:
        """Whether the claim holds for ``value`` (False for NaN)."""
        if not math.isfinite(value):
            return False
        return bool(self.test(value, ctx))


def above(x: float, text: str | None = None) -> Claim:
    """Claim ``value > x``."""
    return Claim(text or f"> {x:g}", lambda v, ctx: v > x)


def below(x: float, text: str | None = None) -> Claim:
    """Claim ``value < x``."""
    return Claim(text or f"< {x:g}", lambda v, ctx: v < x)


def between(lo: float, hi: float, text: str | None = None) -> Claim:
    """Claim ``lo <= value <= hi``."""
    return Claim(text or f"within {lo:g} .. {hi:g}", lambda v, ctx: lo <= v <= hi)


def same_sign(thesis: float) -> Claim:
    """Claim ``value`` has the sign of ``thesis`` (the default claim of a numeric row)."""
    return Claim("same sign as the thesis", lambda v, ctx: v * thesis > 0.0)


def above_row(row_id: str, text: str) -> Claim:
    """Claim ``value >`` the project's value of row ``row_id`` (measured in the same context)."""
    return Claim(text, lambda v, ctx: v > ctx.value(row_id))


def safe_ratio(a: float, b: float) -> float:
    """Return ``a / b``, NaN when ``b`` is 0 or either is not finite (a short run's rows)."""
    if b == 0.0 or not (math.isfinite(a) and math.isfinite(b)):
        return math.nan
    return a / b


def time_constant(pole: float, Ts: float) -> float:
    """Time constant ``-Ts / ln(pole)`` [s] of a discrete pole in (0, 1) (NaN otherwise)."""
    if not 0.0 < pole < 1.0:
        return math.nan
    return -Ts / math.log(pole)


@dataclass(frozen=True)
class Measured:
    """A row's measurement: the value, details (JSON-able), and the cause if it was measured."""

    value: float
    detail: Mapping[str, Any] = field(default_factory=dict)
    cause: str = ""


@dataclass(frozen=True)
class Probe:
    """One change at a time, to measure why a row is not reproduced.

    Either ``rig`` (a rig parameter changed: ``rig(params) -> params``; the row is measured
    again on that rig, in a context of its own) or ``measure`` (one protocol assumption
    changed: ``measure(ctx) -> value`` of the row's quantity, in the row's context).

    Attributes
    ----------
    text : str
        The change in words, e.g. ``"supply orifice x2"``.
    rig : callable, optional
    measure : callable, optional
    """

    text: str
    rig: Callable[[Any], Any] | None = field(default=None, compare=False)
    measure: Callable[[Any], float | Measured] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if (self.rig is None) == (self.measure is None):
            raise ValueError(f"probe {self.text!r}: give exactly one of rig= and measure=")


@dataclass(frozen=True)
class Row:
    """One thesis experiment of the scorecard (module docstring).

    Attributes
    ----------
    id : str
        Stable identifier, e.g. ``"table5.2-pi"``.
    source : str
        Place in the text, e.g. ``"Table 5.2"``, ``"Fig. 4.4, 4.4.1"``.
    quantity, unit : str
        What is measured and its unit (``"-"`` for a ratio).
    thesis : float or str
        The thesis's value (computed from its printed numbers where a row is a ratio), or for a
        finding the claim in words.
    measure : callable
        ``measure(ctx) -> float | Measured``.
    protocol : str
        Conditions and every assumption where the thesis is silent.
    study : str
        The study script that shows the row (``studies/NAME.py``).
    kind : {"number", "finding", "conflicting"}
    claim : Claim, optional
        The direction the thesis states (numeric rows default to "same sign").
    citations : tuple of (str, float)
        Conflicting rows: each passage and the value it implies (in ``unit``).
    group : str
        The shared runs the row needs (rows of one group run in one worker with ``jobs > 1``).
    """

    id: str
    source: str
    quantity: str
    unit: str
    thesis: float | str
    measure: Callable[[Context], float | Measured] = field(repr=False, compare=False)
    protocol: str = ""
    study: str = ""
    kind: str = "number"
    claim: Claim | None = None
    citations: tuple[tuple[str, float], ...] = ()
    group: str = "misc"
    probes: tuple[Probe, ...] = ()

    def __post_init__(self) -> None:
        one_of(f"{self.id}: kind", self.kind, KINDS)
        numeric = isinstance(self.thesis, (int, float)) and not isinstance(self.thesis, bool)
        if self.kind in ("number", "conflicting") and not numeric:
            raise ValueError(f"{self.id}: a {self.kind} row needs a numeric thesis value, "
                             f"got {self.thesis!r}")
        if self.kind == "finding" and self.claim is None:
            raise ValueError(f"{self.id}: a finding needs a claim")
        if self.kind == "conflicting" and len(self.citations) < 2:
            raise ValueError(f"{self.id}: a conflicting row cites both passages")
        if not self.protocol or not self.study or not self.source or not self.quantity:
            raise ValueError(f"{self.id}: source, quantity, protocol and study are required")

    @property
    def effective_claim(self) -> Claim | None:
        """The claim the verdict tests: the row's, or "same sign" for a numeric row."""
        if self.claim is not None or self.kind != "number":
            return self.claim
        return same_sign(float(self.thesis))

    def claim_text(self) -> str:
        """Return the claim in words ('' for a conflicting row without one)."""
        c = self.effective_claim
        return c.text if c is not None else ""

    def verdict_of(self, value: float, ctx: Any = None) -> tuple[float | None, str]:
        """Return ``(ratio, verdict)`` of a project value of this row (:func:`verdict`)."""
        c = self.effective_claim
        holds = c.holds(value, ctx) if c is not None else True
        return verdict(self.kind, self.thesis, value, holds)

    def judge(self, m: Measured, ctx: Any = None, cause: str = "") -> dict[str, Any]:
        """Return the scorecard entry (SPEC section 13 keys and extras) of measurement ``m``.

        ``cause``: the measured cause (probes) of a row not reproduced, else ``m.cause``.
        """
        ratio, word = self.verdict_of(m.value, ctx)
        out: dict[str, Any] = {
            "id": self.id, "source": self.source, "quantity": self.quantity,
            "unit": self.unit, "thesis": self.thesis, "project": _json_float(m.value),
            "ratio": _json_float(ratio), "verdict": word, "protocol": self.protocol,
            "study": self.study, "claim": self.claim_text(), "kind": self.kind,
            "detail": dict(m.detail)}
        if self.kind == "conflicting":
            out["citations"] = [{"passage": p, "value": v} for p, v in self.citations]
            out["side"] = nearest_citation(self.citations, m.value)
        if word != "reproduced" and word != "conflicting":
            out["cause"] = cause or m.cause or "not analysed yet"
        return out


def _json_float(x: float | None) -> float | None:
    """``x`` as a JSON-safe float: None for None and non-finite values."""
    if x is None or not math.isfinite(x):
        return None
    return float(x)


def nearest_citation(citations: tuple[tuple[str, float], ...], value: float) -> str:
    """Return the passage nearest ``value`` ('' if none is comparable, or ``value`` is NaN).

    In log ratio when ``value`` and every cited value are positive; otherwise (a signed
    quantity, a bound at 0) in plain distance.
    """
    if not math.isfinite(value):
        return ""
    positive = value > 0 and all(v > 0 for _, v in citations)
    best, dist = "", math.inf
    for passage, v in citations:
        if not math.isfinite(v):
            continue
        d = abs(math.log(value / v)) if positive else abs(value - v)
        if d < dist:
            best, dist = passage, d
    return best


def verdict(kind: str, thesis: float | str, project: float, claim_holds: bool
            ) -> tuple[float | None, str]:
    """Return ``(ratio, verdict)`` by the scorecard's rule (module docstring).

    Parameters
    ----------
    kind : {"number", "finding", "conflicting"}
    thesis : float or str
        Thesis value (a number for ``"number"`` and ``"conflicting"``).
    project : float
        Project value (NaN: a run that failed to give one, never a verdict in its favour).
    claim_holds : bool
        Whether the row's claim holds (numeric rows: "same sign" unless they have one).
    """
    one_of("kind", kind, KINDS)
    if kind == "finding":
        return None, "reproduced" if claim_holds and math.isfinite(project) else "not reproduced"
    th = float(thesis)
    ratio = project / th if th != 0.0 and math.isfinite(project) else math.nan
    if kind == "conflicting":
        return ratio, "conflicting"
    if not (claim_holds and math.isfinite(ratio)):
        return ratio, "not reproduced"
    if 1.0 / RATIO_BAND <= ratio <= RATIO_BAND:
        return ratio, "reproduced"
    return ratio, "direction"
