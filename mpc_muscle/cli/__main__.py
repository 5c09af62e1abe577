"""``python -m mpc_muscle.cli``: the ``mpc-muscle`` command."""

from . import main

raise SystemExit(main())
