"""The one template engine of the C export: Jinja2 over ``codegen/templates/*.jinja``.

Every generated file is a template rendered here: ``header.h.jinja`` (the interface of
:mod:`~mpc_muscle.codegen.cwriter`), ``step.c.jinja`` (the public ``NAME_step`` and its
reference rule), ``bench.c.jinja`` (the timing harness) and one ``NAME.c.jinja`` per
controller family, which imports the shared pieces from ``common.h.jinja`` (bounds, ``clip``,
``isfinite_``, the measurement check, ``init`` / ``table_bytes``). The environment is strict:
an undefined variable is an error (``StrictUndefined``), so a renamed context key fails the
export, not the compiler.

Filters: ``d`` (:func:`~mpc_muscle.codegen.cwriter.c_double`, an exact hex literal), ``c_array``
(``values | c_array("NAME")`` -> a ``static const double`` table, ``ctype="int"`` for
integers), ``g`` (a number as ``%g`` for comments). The prefix of every public symbol is the
variable ``P``, given by the exporter when it renders (:meth:`Generated.render
<mpc_muscle.codegen.generated.Generated.render>`); an emitter never knows it.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from typing import Any

import jinja2

from ..controllers.base import MAX_MEASUREMENT, MAX_REFERENCE
from ..estimation.outliers import MAD_TO_STD
from .cwriter import MODE_CODES, STATUS_CODES, c_array, c_double

__all__ = ["environment", "render"]


def _c_array(values: Any, name: str, ctype: str = "double", per_line: int = 4) -> str:
    return c_array(ctype, name, values, per_line=per_line)


def _g(x: float) -> str:
    return f"{float(x):g}"


@lru_cache(maxsize=1)
def environment() -> jinja2.Environment:
    """Return the shared Jinja2 environment (package templates, strict, C-friendly blocks).

    ``trim_blocks`` / ``lstrip_blocks``: a line holding only a ``{% ... %}`` tag leaves no
    blank line in the C; ``keep_trailing_newline``: a file ends with its newline. No
    autoescaping (the output is C, not HTML).
    """
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("mpc_muscle.codegen", "templates"),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
    )
    env.filters.update(d=c_double, c_array=_c_array, g=_g)
    env.globals.update(MAX_MEASUREMENT=MAX_MEASUREMENT, MAX_REFERENCE=MAX_REFERENCE,
                       STATUS_CODES=STATUS_CODES, MODE_CODES=MODE_CODES, MAD_TO_STD=MAD_TO_STD)
    return env


def render(template: str, context: Mapping[str, Any]) -> str:
    """Render the package template ``template`` (e.g. ``"pi.c.jinja"``) with ``context``.

    A variable the template uses and ``context`` lacks raises
    :class:`jinja2.exceptions.UndefinedError` (an emitter bug, not a user error).
    """
    return environment().get_template(template).render(**context)
