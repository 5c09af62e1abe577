"""``python -m mpc_muscle.sweep``: the same options as ``mpc-muscle sweep``."""

from .cli import main

raise SystemExit(main())
