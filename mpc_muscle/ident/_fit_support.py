"""What the output-error NLP fits share: the checks of a data record and the IPOPT call."""

from __future__ import annotations

from typing import Any, Mapping

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..exceptions import IdentificationError

# Minimum number of samples per free parameter (the fit must be overdetermined).
SAMPLES_PER_PARAM = 10


def check_signal(name: str, value: Any, unit: str, min_len: int) -> NDArray[np.float64]:
    """``value`` as a finite 1-D float array of at least ``min_len`` samples [``unit``]."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise IdentificationError(f"{name} must be an array of real numbers [{unit}]") from None
    if a.ndim != 1:
        raise IdentificationError(f"{name} must be a 1-D array [{unit}], got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = int(np.count_nonzero(~np.isfinite(a)))
        first = int(np.flatnonzero(~np.isfinite(a))[0])
        raise IdentificationError(f"{name} contains {bad} non-finite value(s) (NaN or inf), "
                                  f"the first at index {first} [{unit}]")
    if a.size < min_len:
        raise IdentificationError(f"{name}: too few samples for the fit: got {a.size}, "
                                  f"need at least {min_len}")
    return a


def check_pair(u: Any, y: Any, u_unit: str, y_unit: str,
               min_len: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Input and output records of the same length, neither constant, shape ``(N,)`` each."""
    ua = check_signal("u", u, u_unit, min_len)
    ya = check_signal("y", y, y_unit, min_len)
    if ua.size != ya.size:
        raise IdentificationError(f"u and y must have the same length, got {ua.size} and "
                                  f"{ya.size}")
    scale = max(float(np.max(np.abs(ua))), 1e-300)
    if float(np.ptp(ua)) <= 1e-12 * scale:
        raise IdentificationError(f"u is constant ({ua[0]:g} {u_unit}): the input does not "
                                  "excite the system, nothing can be identified")
    yscale = max(float(np.max(np.abs(ya))), 1e-300)
    if float(np.ptp(ya)) <= 1e-12 * yscale:
        raise IdentificationError(f"y is constant ({ya[0]:g} {y_unit}): the output shows no "
                                  "response, nothing can be identified")
    return ua, ya


def solve_nlp(nlp: dict[str, Any], w0: NDArray[np.float64], lbw: Any, ubw: Any, lbg: Any,
              ubg: Any,
              opts: dict[str, Any]) -> tuple[NDArray[np.float64], float, dict[str, Any]]:
    """One IPOPT solve from ``w0``: ``(w_opt, cost, solver stats)``."""
    solver = ca.nlpsol("solver", "ipopt", nlp, opts)
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
    return np.asarray(sol["x"]).ravel(), float(sol["f"]), solver.stats()


def nlpsol_options(tol: float, max_iter: int, print_level: int,
                  extra: Mapping[str, Any] | None) -> dict[str, Any]:
    """``nlpsol`` options: IPOPT quiet, adaptive barrier, plus the caller's ``extra``."""
    ipopt: dict[str, Any] = {"tol": tol, "max_iter": max_iter, "print_level": print_level,
                             "sb": "yes", "mu_strategy": "adaptive"}
    if extra:
        ipopt.update(extra)
    return {"ipopt": ipopt, "print_time": False}
