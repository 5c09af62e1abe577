"""What an emitter hands the exporter: the C text of one controller and its facts."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["EMITTERS", "Generated", "emitter_for", "register"]


@dataclass(frozen=True)
class Generated:
    """One controller as C99 (the interface of :mod:`~mpc_muscle.codegen.cwriter`).

    Attributes
    ----------
    source : str
        The ``.c`` text (``@P@`` stands for the name prefix); it includes ``"@P@.h"`` and
        defines ``static double step_core(@P@_state *s, double y, const double *r, int
        *status)``, which the exporter's ``@P@_step`` calls once the reference passed the
        header's rule (:func:`~mpc_muscle.codegen.cwriter.step_source`).
    state_fields : str
        The body of ``struct @P@_state`` (one member per line, fixed-size arrays).
    preview : int
        Reference preview length ``step`` reads [samples].
    table_bytes : int
        Bytes of the constant tables.
    output : str
        ``"voltage"`` or ``"mode"`` (On/Off controllers).
    doc : str
        One line for the header.
    solver : str
        How the step is computed (e.g. ``"exact box active set"``), for the docs and notes.
    safe : str
        C expression of the last command [V] in the state ``s`` (no side effects): the safe
        command of a refused reference (voltage output; On/Off controllers return Keep).
    """

    source: str
    state_fields: str
    preview: int
    table_bytes: int
    output: str = "voltage"
    doc: str = ""
    solver: str = ""
    safe: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


#: controller class name -> emitter(controller) -> Generated
EMITTERS: dict[str, Callable[[Any], Generated]] = {}


def register(*class_names: str) -> Callable[[Callable[[Any], Generated]],
                                            Callable[[Any], Generated]]:
    """Register the decorated function as the emitter of these controller classes."""
    def deco(fn: Callable[[Any], Generated]) -> Callable[[Any], Generated]:
        for n in class_names:
            EMITTERS[n] = fn
        return fn
    return deco


def emitter_for(controller: Any) -> Callable[[Any], Generated]:
    """Return the emitter of ``controller``'s class (most derived first), else ValueError."""
    from . import emitters  # noqa: F401  (registers every emitter)

    for cls in type(controller).__mro__:
        if cls.__name__ in EMITTERS and cls.__module__.startswith("mpc_muscle."):
            return EMITTERS[cls.__name__]
    raise ValueError(f"controller: {type(controller).__name__} cannot be exported to C; "
                     f"exportable: {', '.join(sorted(EMITTERS))}")
