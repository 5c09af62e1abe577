"""The emitters, one module per controller family; importing this package registers them.

Each registers its function with :func:`~mpc_muscle.codegen.generated.emit`
(``@emit.register(ControllerClass)``) and renders its C from ``codegen/templates/``.
"""

from . import mpc, mpc_adaptive, mrac, onoff, onoff_predictive, pi  # noqa: F401
