"""ARX models to and from python-control systems (``control.TransferFunction`` / ``StateSpace``).

:func:`from_control` and :func:`to_control` are :meth:`ARX.from_control
<mpc_muscle.dynamics.arx.ARX.from_control>` and :meth:`ARX.to_control
<mpc_muscle.dynamics.arx.ARX.to_control>`. The ARX convention (SPEC section 1)
``y(k) = a_1 y(k-1) + .. + a_na y(k-na) + b_1 u(k-nk) + .. + b_nb u(k-nk-nb+1)`` is
``G(z^-1) = (b_1 z^-nk + .. + b_nb z^-(nk+nb-1)) / (1 - a_1 z^-1 - .. - a_na z^-na)``, so a
discrete SISO system ``num(z) / den(z)`` with ``deg num < deg den`` maps to theta directly:
after dividing by ``z^deg den``, the AR coefficients are minus the denominator's and the input
coefficients are the numerator's, the leading zeros of the numerator being the delay ``nk``.

What python-control systems cannot hold travels as attributes of the returned system:
``y_op``, ``u_op`` (the operating point: the system maps ``u - u_op`` to ``y - y_op``); the
signal names are the system's ``input_labels`` / ``output_labels`` and its ``name``.
python-control is an optional dependency (``pip install mpc-muscle[control]``), imported here
only.
"""

from __future__ import annotations

import math
import re
import sys
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from .arx import ARX

__all__ = ["CONVERSION_RTOL", "arx_from_dlti", "from_control", "import_control",
           "is_control_system", "to_control"]

#: a coefficient below this fraction of the largest of its polynomial counts as zero (the
#: round-off of a state-space -> transfer-function conversion, e.g. -2.2e-16)
CONVERSION_RTOL = 1e-12
#: python-control's generated names: systems ``sys[3]``, signals ``u[0]`` / ``y[0]``
_GENERIC_SYSTEM = re.compile(r"^sys\[\d+\]$")
_GENERIC_SIGNAL = re.compile(r"^[uy]\[\d+\]$")


def import_control() -> Any:
    """Return the ``control`` module; ImportError naming the extra to install if it is absent."""
    try:
        import control
    except ImportError as exc:
        raise ImportError("converting to / from python-control needs the package: pip install "
                          "mpc-muscle[control] (or pip install control)") from exc
    return control


def is_control_system(obj: Any) -> bool:
    """Return whether ``obj`` is a python-control system (without importing python-control)."""
    control = sys.modules.get("control")
    base = getattr(control, "InputOutputSystem", None)
    return base is not None and isinstance(obj, base)


def _clean(c: NDArray[np.float64]) -> NDArray[np.float64]:
    """Coefficients below :data:`CONVERSION_RTOL` of the largest set to exactly 0."""
    c = np.array(c, dtype=float)
    big = float(np.max(np.abs(c))) if c.size else 0.0
    c[np.abs(c) <= CONVERSION_RTOL * big] = 0.0
    return c


def _siso_tf(system: Any, Ts: float | None) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                     float]:
    """Return ``(num, den, dt)`` of a discrete SISO python-control system, validated."""
    control = import_control()
    if not isinstance(system, control.LTI):
        raise ValueError(f"system must be a python-control TransferFunction or StateSpace, got "
                         f"{type(system).__name__}")
    if system.ninputs != 1 or system.noutputs != 1:
        raise ValueError(f"system must be single-input single-output (SISO), got "
                         f"{system.ninputs} inputs and {system.noutputs} outputs")
    dt = system.dt
    if dt is None or isinstance(dt, bool) or not float(dt) > 0:
        kind = "continuous-time (dt = 0)" if dt == 0 and not isinstance(dt, bool) else \
            f"without a sampling period (dt = {dt!r})"
        raise ValueError(f"system must be discrete-time with a sampling period dt > 0 [s], got "
                         f"a system {kind}; discretise it first, e.g. "
                         f"control.sample_system(sys, Ts)")
    dt = float(dt)
    if Ts is not None and not math.isclose(dt, float(Ts), rel_tol=1e-9, abs_tol=0.0):
        raise ValueError(f"system dt = {dt:g} s differs from Ts = {float(Ts):g} s")
    tf = system if isinstance(system, control.TransferFunction) else control.tf(system)
    arrays = hasattr(tf, "num_array")  # python-control >= 0.10.1; before: lists of lists
    num = _clean(np.atleast_1d(np.asarray(tf.num_array[0, 0] if arrays else tf.num[0][0],
                                          dtype=float)))
    den = _clean(np.atleast_1d(np.asarray(tf.den_array[0, 0] if arrays else tf.den[0][0],
                                          dtype=float)))
    num, den = np.trim_zeros(num, "f"), np.trim_zeros(den, "f")
    if den.size == 0:
        raise ValueError("system: the denominator is zero")
    if num.size == 0:
        raise ValueError("system: the numerator is zero (the system has no input)")
    if num.size > den.size:
        raise ValueError(f"system is not proper (deg num = {num.size - 1} > deg den = "
                         f"{den.size - 1}): no causal ARX model")
    if num.size == den.size:
        raise ValueError("system has a direct feedthrough (deg num = deg den): an ARX model "
                         "needs a delay nk >= 1, i.e. a strictly proper system")
    return num, den, dt


def _order(name: str, given: int | None, needed: int, relation: str) -> int:
    if given is None:
        return needed
    if isinstance(given, bool) or not isinstance(given, (int, np.integer)) or given < 1:
        raise ValueError(f"{name} must be an int >= 1, got {given!r}")
    ok = given >= needed if relation == ">=" else given <= needed
    if not ok:
        raise ValueError(f"{name} = {given} cannot hold the system: it needs {name} "
                         f"{relation} {needed}")
    return int(given)


def _theta(num: NDArray[np.float64], den: NDArray[np.float64], na: int | None,
           nb: int | None, nk: int | None) -> tuple[NDArray[np.float64], int, int, int]:
    """Theta and orders of ``num / den`` (descending powers of z), smallest unless given."""
    n = den.size - 1
    d = den / den[0]
    p = np.concatenate([np.zeros(n + 1 - num.size), num / den[0]])   # N(z^-1): p_0 .. p_n
    nz_a = np.nonzero(d[1:])[0]
    nz_b = np.nonzero(p)[0]
    na_ = _order("na", na, int(nz_a[-1]) + 1 if nz_a.size else 1, ">=")
    nk_ = _order("nk", nk, int(nz_b[0]), "<=")
    nb_ = _order("nb", nb, int(nz_b[-1]) - nk_ + 1, ">=")
    a = np.zeros(na_)
    m = min(na_, n)
    a[:m] = -d[1: m + 1]
    b = np.zeros(nb_)
    seg = p[nk_: nk_ + nb_]
    b[: seg.size] = seg
    return np.concatenate([a, b]) + 0.0, na_, nb_, nk_          # + 0.0: no -0.0


def _signal(labels: Any, default: str) -> str:
    label = str(labels[0]) if labels else default
    return default if _GENERIC_SIGNAL.match(label) else label


def from_control(cls: type[ARX], system: Any, na: int | None = None, nb: int | None = None,
                 nk: int | None = None, y_op: float | None = None, u_op: float | None = None,
                 name: str | None = None, *, Ts: float | None = None, **kwargs: Any) -> ARX:
    """Build an ARX model of ``cls`` from a discrete SISO python-control system.

    Parameters
    ----------
    system : control.TransferFunction or control.StateSpace
        Discrete-time (``dt > 0`` [s]), single-input single-output, strictly proper.
    na, nb, nk : int, optional
        Orders (default: the smallest that hold the system); larger ``na`` / ``nb`` and a
        smaller ``nk`` pad theta with zeros, smaller ones are a ValueError.
    y_op, u_op : float, optional
        Operating point (default: the system's ``y_op`` / ``u_op`` attributes, set by
        :func:`to_control`, else 0).
    name : str, optional
        Model name (default: the system's name unless python-control generated it).
    Ts : float, optional
        Sampling period [s] the system must have (ValueError naming ``dt`` otherwise).
    **kwargs
        Passed to the model (``input_unit``, ``output_unit``).

    Raises
    ------
    ValueError
        Not a python-control LTI system, continuous-time or without ``dt``, ``dt != Ts``,
        MIMO, not strictly proper, orders too small.
    ImportError
        python-control is not installed.
    """
    num, den, dt = _siso_tf(system, Ts)
    theta, na_, nb_, nk_ = _theta(num, den, na, nb, nk)
    sys_name = str(getattr(system, "name", "") or "")
    sys_name = re.sub(r"(\$converted)+$", "", sys_name)
    if name is None:
        name = "arx" if not sys_name or _GENERIC_SYSTEM.match(sys_name) else sys_name
    y0 = float(getattr(system, "y_op", 0.0)) if y_op is None else y_op
    u0 = float(getattr(system, "u_op", 0.0)) if u_op is None else u_op
    model = cls(theta, na_, nb_, nk_, dt, y_op=y0, u_op=u0, name=name, **kwargs)
    model.input_name = _signal(getattr(system, "input_labels", None), "u")
    model.output_name = _signal(getattr(system, "output_labels", None), "y")
    return model


def to_control(model: ARX) -> Any:
    """Return ``model`` as a ``control.TransferFunction`` with ``dt = Ts``.

    The system maps ``u - u_op`` to ``y - y_op`` (the deviation model); ``y_op`` / ``u_op``
    are attributes of the returned system, its signals are named as the model's
    (``input_name``, ``output_name``; a catalogue model's entry names them) and the system as
    the model.
    """
    control = import_control()
    entry = getattr(model, "catalog_entry", None)
    u_name = model.input_name
    y_name = model.output_name
    if entry is not None and u_name == "u" and y_name == "y":
        u_name = str(entry.input.get("name", u_name))
        y_name = str(entry.output.get("name", y_name))
    tf = control.TransferFunction(np.trim_zeros(model.num, "f"), model.den, model.Ts,
                                  inputs=[u_name], outputs=[y_name], name=model.name)
    tf.y_op, tf.u_op = model.y_op, model.u_op
    return tf


def arx_from_dlti(cls: type[ARX], system: Any, **kwargs: Any) -> ARX:
    """Build from a SISO ``scipy.signal.dlti`` (any representation) or python-control system."""
    if is_control_system(system):
        return from_control(cls, system, **kwargs)
    import scipy.signal as sig

    if not isinstance(system, sig.dlti):
        raise ValueError("system must be a scipy.signal.dlti instance or a discrete "
                         "python-control system")
    tf = system.to_tf() if hasattr(system, "to_tf") else system
    num = np.atleast_1d(np.squeeze(tf.num))
    if num.ndim != 1:
        raise ValueError("system must be single-input single-output")
    return cls.from_tf(num, tf.den, float(system.dt), **kwargs)
