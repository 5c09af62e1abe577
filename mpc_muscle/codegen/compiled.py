"""A compiled exported controller behind the Python controller interface (ctypes).

``CompiledController.step(y, r)`` validates ``r`` like the Python controllers (ValueError for a
reference that is not finite or beyond +-1e6 mm, naming ``r``), turns any unusable
measurement into NaN (the C code's bad-measurement rule then applies), calls ``NAME_step``
and returns its command; ``info.status`` comes from the C status code. So a compiled
controller runs in :func:`~mpc_muscle.sim.simulate` and the real-time loop in place of the
Python one.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..controllers.base import (
    MAX_REFERENCE,
    Controller,
    StepInfo,
    measurement_value,
    reference_into,
)
from ..valve_mode import ValveMode
from .cwriter import MODE_CODES, STATUS_CODES

__all__ = ["CompiledController"]

_DP = ctypes.POINTER(ctypes.c_double)
_MODES = {c: ValveMode(v) for c, v in MODE_CODES.items()}


class CompiledController(Controller):
    """The C controller of an :class:`~mpc_muscle.codegen.export.Export`, loaded from ``lib``.

    Attributes
    ----------
    Ts, u_min, u_max : float
        As the exported controller's [s], [V].
    preview : int
        Reference preview ``step`` reads [samples] (the exported controller's horizon);
        ``simulate`` and the real-time loop feed that many values.
    state_bytes, table_bytes : int
        Size of the C state struct and of the constant tables [bytes].
    library : Path
    """

    def __init__(self, exported: Any, lib: Path) -> None:
        super().__init__()
        self.export = exported
        self.library = Path(lib)
        self._lib = ctypes.CDLL(str(lib))
        n = exported.name
        self._step_fn = getattr(self._lib, f"{n}_step")
        self._step_fn.restype = ctypes.c_double
        self._step_fn.argtypes = [ctypes.c_void_p, ctypes.c_double, _DP,
                                  ctypes.POINTER(ctypes.c_int)]
        self._reset_fn = getattr(self._lib, f"{n}_reset")
        self._reset_fn.argtypes = [ctypes.c_void_p]
        self._init_fn = getattr(self._lib, f"{n}_init")
        self._init_fn.argtypes = [ctypes.c_void_p]
        sb = getattr(self._lib, f"{n}_state_bytes")
        sb.restype = ctypes.c_size_t
        self.state_bytes = int(sb())
        self.table_bytes = int(exported.table_bytes)
        self._bench_fn = getattr(self._lib, f"{n}_bench")
        self._bench_fn.restype = ctypes.c_int
        self._bench_fn.argtypes = [ctypes.c_void_p, _DP, _DP, ctypes.c_int, _DP, _DP]
        self._state = ctypes.create_string_buffer(max(self.state_bytes, 1))
        self._sp = ctypes.cast(self._state, ctypes.c_void_p)
        self.preview = int(exported.preview)
        self._r = np.zeros(exported.preview)
        self._rp = self._r.ctypes.data_as(_DP)
        self._status = ctypes.c_int(0)
        self._statusp = ctypes.byref(self._status)
        self._mode = exported.output == "mode"
        self.Ts = float(exported.Ts)
        self.u_min = float(exported.u_min)
        self.u_max = float(exported.u_max)
        self._init_fn(self._sp)
        self.info = StepInfo()

    def reset(self) -> None:
        """``NAME_reset``: forget all history (the next step is the first)."""
        self._reset_fn(self._sp)
        self.info = StepInfo()

    def step(self, y: Any, r: ArrayLike | float) -> Any:
        """``NAME_step`` for l(k) = ``y`` [mm] and the preview ``r`` [mm]; command [V] or mode."""
        reference_into(self._r, r)
        yv = measurement_value(y)
        u = self._step_fn(self._sp, yv, self._rp, self._statusp)
        st = STATUS_CODES.get(self._status.value, f"code {self._status.value}")
        self.info = StepInfo(status=st, fallback=st in ("bad_measurement", "fallback"),
                             fast_path=st == "fast_path")
        if self._mode:
            return _MODES[int(u)]
        return u

    def bench(self, ys: ArrayLike, rs: ArrayLike) -> tuple[NDArray[np.float64],
                                                          NDArray[np.float64]]:
        """Run ``len(ys)`` steps inside C; return ``(commands, ns per call)``.

        ``rs`` has shape ``(len(ys), preview)`` (or is broadcast to it) [mm]. The state
        carries on from the current one (call :meth:`reset` first for a fresh run).
        """
        y = np.ascontiguousarray(ys, dtype=float).ravel()
        r = np.ascontiguousarray(np.broadcast_to(np.asarray(rs, dtype=float),
                                                 (y.size, self._r.size)))
        if not (np.all(np.abs(r) <= MAX_REFERENCE) and y.size > 0):
            raise ValueError(f"rs must be finite references [mm] within +-{MAX_REFERENCE:g} mm "
                             f"and ys non-empty")
        us = np.empty(y.size)
        ns = np.empty(y.size)
        self._bench_fn(self._sp, y.ctypes.data_as(_DP), r.ctypes.data_as(_DP), y.size,
                       us.ctypes.data_as(_DP), ns.ctypes.data_as(_DP))
        return us, ns

    def __repr__(self) -> str:
        return (f"CompiledController({self.export.name!r}, state {self.state_bytes} B, "
                f"tables {self.table_bytes} B)")
