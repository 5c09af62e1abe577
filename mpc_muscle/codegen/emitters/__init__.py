"""The emitters, one module per controller family; importing this package registers them."""

from . import mpc, mpc_adaptive, mrac, onoff, pi  # noqa: F401
