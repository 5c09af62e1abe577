"""numba where the package compiles a kernel: imported on first use, one dispatcher per kernel.

Every compiled kernel (the rig physics, the On/Off branch and bound, the adaptive MPC's
condensing, box-QP data, rebuild and box solve, the RLS arithmetic) is the plain-Python
reference function compiled by :func:`numba_jit`: ``njit(cache=True)`` without fast-math, so
the same IEEE operations run in the same order. One dispatcher per function (and options) in a
process, so modules that use the same kernel share its compiled versions, and the warm-up
call compiles (or loads from numba's disk cache) at construction, never in a control period.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["numba_jit", "numba_module"]

_UNSET: Any = object()
_numba: Any = _UNSET
_dispatchers: dict[tuple[Any, tuple[tuple[str, Any], ...]], Any] = {}


def numba_module() -> Any:
    """Return the numba module, or None when it does not import (imported once, on first use)."""
    global _numba
    if _numba is _UNSET:
        try:
            import numba
        except Exception:  # any import failure: the callers' reference paths
            numba = None  # type: ignore[assignment, unused-ignore]  # typed numba only
        _numba = numba
    return _numba


def numba_jit(fn: Callable[..., Any], warmup: tuple[Any, ...] | None = None,
              **options: Any) -> Any:
    """Return ``fn`` compiled by numba (``njit(cache=True, fastmath=False, **options)``).

    None without numba. The first request in a process builds the dispatcher and, with
    ``warmup``, calls it on those arguments, so the compiled version exists (compiled once per
    machine, later loaded from the cache) before any control period. Give ``warmup`` the
    argument types of the real calls (writable C-contiguous arrays; a read-only array makes
    numba compile another version).
    """
    nb = numba_module()
    if nb is None:
        return None
    key = (fn, tuple(sorted(options.items())))
    d = _dispatchers.get(key)
    if d is None:
        d = nb.njit(cache=True, fastmath=False, **options)(fn)
        if warmup is not None:
            d(*warmup)
        _dispatchers[key] = d
    return d
