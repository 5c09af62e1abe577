"""Two helpers of the thesis protocols and the twin identification, below both of them.

:func:`open_loop` applies a command sequence to a rig from rest; :func:`quiet_solver` silences
IPOPT's C-level lines during a Bouc-Wen fit. :mod:`~mpc_muscle.thesis.protocols` and
:mod:`~mpc_muscle.thesis.twin_models` import them from here (the protocols use the twin
models, so the twin models must not import the protocols).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = ["open_loop", "quiet_solver"]


def open_loop(rig: Any, u: Array) -> tuple[Array, Array]:
    """Apply ``u(0) .. u(N-1)`` from reset; return the readings ``l(k)`` [mm], ``p(k)`` [MPa].

    ``l(k)``, ``p(k)`` are read before ``u(k)`` is applied (``l(0)``: at rest).
    """
    m = rig.reset()
    y, p = np.empty(len(u)), np.empty(len(u))
    for k, v in enumerate(u):
        y[k], p[k] = m.displacement, m.pressure
        m = rig.step(float(v))
    return y, p


@contextlib.contextmanager
def quiet_solver() -> Iterator[None]:
    """Silence IPOPT / CasADi's own C-level stderr lines during a Bouc-Wen fit.

    A line search that meets a NaN prints ``NaN detected`` for every trial point (hundreds of
    lines) although IPOPT handles it; Python warnings and exceptions are not affected.
    """
    import os
    import sys

    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (captured): nothing to do
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            try:
                yield
            finally:
                os.dup2(saved, fd)
    finally:
        os.close(saved)
