"""The emitters, one module per controller family; importing this package registers them."""

from . import pi  # noqa: F401
