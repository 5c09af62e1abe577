"""A compiled exported controller behind the Python controller interface (ctypes).

``CompiledController.step(y, r)`` copies the preview ``r`` into a buffer made once, turns an
unusable measurement that is not a float into NaN (a float goes to C as it is: the C code's
bad-measurement rule applies to NaN, +-inf and |y| > 1e6 mm), calls ``NAME_step`` through a
prototype made once and returns its command; ``info`` (a
:class:`~mpc_muscle.controllers.base.StepInfo`) is made from the C status code when it is
read. A reference the C refuses (NaN, +-inf, beyond +-1e6 mm: safe command, fallback status,
state untouched) is refused here as by the Python controllers, with a ValueError naming ``r``:
the C's fallback status is what triggers the Python check, so a valid step pays for none. So a
compiled controller runs in :func:`~mpc_muscle.sim.simulate` and the real-time loop in place
of the Python one. :meth:`CompiledController.step_many` replays a whole recorded loop in one
call (``NAME_step_many``: the same C step, bit for bit).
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
_IP = ctypes.POINTER(ctypes.c_int)
#: the valve mode of a returned code (a float -1.0 / 0.0 / 1.0 hashes as the int code)
_MODES = {c: ValveMode(v) for c, v in MODE_CODES.items()}
#: ``NAME_step`` as called per step: every pointer an address (an int), fixed once
_STEP = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_void_p, ctypes.c_double, ctypes.c_void_p,
                         ctypes.c_void_p)
_FALLBACK = next(c for c, s in STATUS_CODES.items() if s == "fallback")
#: status names by code, for the batch's status array
_NAMES = np.array([STATUS_CODES.get(c, f"code {c}") for c in range(max(STATUS_CODES) + 1)])
_F64 = np.dtype(np.float64)
_NDARRAY = np.ndarray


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
        self._step_fn = _STEP((f"{n}_step", self._lib))
        self._many_fn = getattr(self._lib, f"{n}_step_many")
        self._many_fn.restype = None
        self._many_fn.argtypes = [ctypes.c_void_p, _DP, _DP, ctypes.c_size_t, _DP, _IP]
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
        self._sa = ctypes.addressof(self._state)
        self.preview = int(exported.preview)
        self._r = np.zeros(exported.preview)
        self._shape = self._r.shape
        self._ra = int(self._r.ctypes.data)
        self._status = ctypes.c_int(0)
        self._stata = ctypes.addressof(self._status)
        self._mode = exported.output == "mode"
        self._info: StepInfo | None = StepInfo()
        self.Ts = float(exported.Ts)
        self.u_min = float(exported.u_min)
        self.u_max = float(exported.u_max)
        self._init_fn(self._sp)

    @property
    def info(self) -> StepInfo:
        """Diagnostics of the last step (its C status code), made on first reading."""
        info = self._info
        if info is None:
            code = self._status.value
            st = STATUS_CODES.get(code, f"code {code}")
            info = self._info = StepInfo(status=st,
                                         fallback=st in ("bad_measurement", "fallback"),
                                         fast_path=st == "fast_path")
        return info

    @info.setter
    def info(self, value: StepInfo) -> None:
        self._info = value

    def reset(self) -> None:
        """``NAME_reset``: forget all history (the next step is the first)."""
        self._reset_fn(self._sp)
        self._info = StepInfo()

    def step(self, y: Any, r: ArrayLike | float) -> Any:
        """``NAME_step`` for l(k) = ``y`` [mm] and the preview ``r`` [mm]; command [V] or mode.

        A reference that is not finite or beyond +-1e6 mm is a ValueError naming ``r`` (the
        state is left as it was); an unusable measurement is the C's bad measurement.
        """
        buf = self._r
        if type(r) is _NDARRAY and r.shape == self._shape and r.dtype is _F64:
            buf[:] = r        # the C checks the values (a refused one: the fallback status)
        elif type(r) is float:
            buf.fill(r)
        else:
            reference_into(buf, r)
        u: float = self._step_fn(self._sa, y if type(y) is float else measurement_value(y),
                                 self._ra, self._stata)
        self._info = None
        if self._status.value == _FALLBACK:   # raises for the reference the C refused
            reference_into(np.empty(self.preview), r)
        if self._mode:
            return _MODES[u]  # type: ignore[index]
        return u

    def step_many(self, ys: ArrayLike, rs: ArrayLike | float) -> tuple[NDArray[np.float64],
                                                                       NDArray[np.str_]]:
        """Run ``len(ys)`` steps in one C call (``NAME_step_many``); ``(commands, statuses)``.

        The same C step as :meth:`step`, so the commands equal ``len(ys)`` calls of it bit for
        bit (a replay of a recorded loop); the state carries on from the current one (call
        :meth:`reset` first for a fresh run) and :attr:`info` is the last step's.

        Parameters
        ----------
        ys : array_like, shape (n,)
            The measurements l(k) [mm], n >= 1; NaN, +-inf or |y| > 1e6 mm is a bad
            measurement (the C rule).
        rs : float or array_like, shape (n,) or (n, m)
            The preview of each step [mm]: row k is the ``r`` of step k (m < ``preview``
            extended with its last value, m > ``preview`` truncated, as :meth:`step` does); a
            1-d array is one reference per step, a float the same for all.

        Returns
        -------
        commands : ndarray, shape (n,)
            The commands [V] (for the On/Off controllers the valve mode's code -1, 0, 1).
        statuses : ndarray of str, shape (n,)
            The ``info.status`` of each step.

        Raises
        ------
        ValueError
            ``ys`` not a non-empty 1-d sequence of real numbers; ``rs`` of another shape, or
            with a value that is not finite or beyond +-1e6 mm (which :meth:`step` refuses).
        """
        y = self._real_array(ys, "ys")
        if y.ndim != 1 or y.size == 0:
            raise ValueError(f"ys must be a non-empty 1-d sequence of measurements [mm], got "
                             f"shape {y.shape}")
        n, H = y.size, self.preview
        r = self._real_array(rs, "rs")
        if r.ndim == 0:
            r = np.broadcast_to(r, (n, 1))
        elif r.ndim == 1 and r.shape[0] == n:
            r = r[:, None]
        if r.ndim != 2 or r.shape[0] != n or r.shape[1] == 0:
            raise ValueError(f"rs must be a float, one reference per step (shape ({n},)) or one "
                             f"preview per step (shape ({n}, m)) [mm], got shape {r.shape}")
        if r.shape[1] >= H:
            r = r[:, :H]
        else:
            r = np.concatenate([r, np.repeat(r[:, -1:], H - r.shape[1], axis=1)], axis=1)
        r = np.ascontiguousarray(r, dtype=float)
        bad = ~(np.abs(r) <= MAX_REFERENCE)
        if bad.any():
            k, i = map(int, np.argwhere(bad)[0])
            raise ValueError(f"rs must contain only finite reference values [mm] within "
                             f"+-{MAX_REFERENCE:g} mm, got {float(r[k, i])!r} at step {k}, "
                             f"preview slot {i}")
        y = np.ascontiguousarray(y, dtype=float)
        us = np.empty(n)
        codes = np.empty(n, dtype=np.intc)
        self._many_fn(self._sp, y.ctypes.data_as(_DP), r.ctypes.data_as(_DP), n,
                      us.ctypes.data_as(_DP), codes.ctypes.data_as(_IP))
        self._status.value = int(codes[-1])
        self._info = None
        known = (codes >= 0) & (codes < _NAMES.size)
        if known.all():
            return us, _NAMES[codes]
        return us, np.array([STATUS_CODES.get(int(c), f"code {int(c)}") for c in codes])

    @staticmethod
    def _real_array(a: ArrayLike | float, what: str) -> NDArray[np.float64]:
        """Return ``a`` as a float array; ValueError naming ``what`` unless real numbers."""
        try:
            raw = np.asarray(a)
            if raw.dtype.kind in "iuf":
                return raw.astype(float, copy=False)
        except (TypeError, ValueError):
            pass
        raise ValueError(f"{what} must be real numbers [mm], got {type(a).__name__}")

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
