"""Embedded code generation: a controller's step as self-contained C99, compiled and verified.

``mm.codegen.export(controller, directory, name=None) -> Export`` writes the sources;
``Export.compile()`` builds them with the system compiler and returns a controller with
``step(y, r)`` / ``reset()`` (:class:`~mpc_muscle.codegen.compiled.CompiledController`);
``mm.codegen.load(directory)`` loads such a build again (e.g. one written by ``mpc-muscle
export NAME --out DIR --compile``) without exporting (:mod:`~mpc_muscle.codegen.builds`). The C
interface is described in :mod:`~mpc_muscle.codegen.cwriter`; docs/codegen.md says how each
controller is computed and why.
"""

from .builds import load
from .export import CFLAGS, Export, export, find_compiler
from .generated import exportable_classes

__all__ = ["CFLAGS", "Export", "export", "exportable", "find_compiler", "load"]


def exportable() -> list[str]:
    """Class names of the controllers :func:`export` accepts."""
    return exportable_classes()
