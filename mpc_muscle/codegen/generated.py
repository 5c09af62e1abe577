"""What an emitter hands the exporter (:class:`Generated`), and the registry of emitters.

The registry is :func:`emit`, a :func:`functools.singledispatch` function: an emitter module
registers its function for a controller class (``@emit.register(PI)``), and the exporter
calls ``emit(controller)``, which dispatches on the class (the most derived registered class
wins, as for any singledispatch function). :mod:`.export` imports
:mod:`.emitters`, which registers them all.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from .templating import render

__all__ = ["Generated", "emit", "exportable_classes"]


@dataclass(frozen=True)
class Generated:
    """One controller as C99 (the interface of :mod:`~mpc_muscle.codegen.cwriter`).

    Attributes
    ----------
    template : str
        Stem of the controller's templates under ``codegen/templates/``: ``STEM.c.jinja`` is
        the source, ``STEM.h.jinja`` the body of ``struct NAME_state`` (one member per line,
        fixed-size arrays). Both are rendered with :attr:`context` and ``P``, the prefix. The
        source includes ``"{{ P }}.h"`` and defines ``static double step_core({{ P }}_state
        *s, double y, const double *r, int *status)``, which the exporter's ``NAME_step``
        calls once the reference passed the header's rule (``step.c.jinja``).
    context : mapping
        The templates' variables (numbers, arrays, flags; no C text).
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

    template: str
    context: Mapping[str, Any] = field(default_factory=dict)
    preview: int = 1
    table_bytes: int = 0
    output: str = "voltage"
    doc: str = ""
    solver: str = ""
    safe: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def render(self, prefix: str) -> tuple[str, str]:
        """``(source, state struct body)`` with ``prefix`` for the symbols' prefix."""
        ctx = {**self.context, "P": prefix}
        return (render(f"{self.template}.c.jinja", ctx),
                render(f"{self.template}.h.jinja", ctx))


@functools.singledispatch
def emit(controller: Any) -> Generated:
    """Return ``controller`` as C (:class:`Generated`); ValueError for a kind without emitter."""
    raise ValueError(f"controller: {type(controller).__name__} cannot be exported to C; "
                     f"exportable: {', '.join(exportable_classes())}")


def exportable_classes() -> list[str]:
    """Names of the controller classes with a registered emitter, sorted."""
    return sorted(c.__name__ for c in emit.registry if c is not object)
