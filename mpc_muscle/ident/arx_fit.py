"""ARX identification by least squares, k-step-ahead prediction and order selection.

Regression (SPEC section 1): ``y(k) = theta^T phi(k) + e(k)``,
``phi(k) = [y(k-1) .. y(k-na), u(k-nk) .. u(k-nk-nb+1)]``, solved with ``numpy.linalg.lstsq``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_array, positive_float, positive_int
from ..dynamics.arx import ARX
from ..exceptions import IdentificationError
from .metrics import fit_percent

Array = NDArray[np.float64]


def _data(u: ArrayLike, y: ArrayLike) -> tuple[Array, Array]:
    try:
        U = finite_array("u", u)
        Y = finite_array("y", y)
    except ValueError as exc:
        raise IdentificationError(str(exc)) from None
    if U.shape != Y.shape:
        raise IdentificationError(f"u and y must have the same length, got {U.size} and "
                                  f"{Y.size}")
    return U, Y


def regressors(u: ArrayLike, y: ArrayLike, na: int, nb: int, nk: int
               ) -> tuple[Array, Array, int]:
    """Regression matrix ``Phi`` (rows ``phi(k)^T``), targets ``y(k)`` and the first usable k.

    Returns ``Phi`` of shape ``(N - k0, na + nb)``, ``Y`` of shape ``(N - k0,)`` and
    ``k0 = max(na, nk + nb - 1)``.
    """
    U, Y = _data(u, y)
    k0 = max(na, nk + nb - 1)
    N = Y.size
    cols = [Y[k0 - i: N - i] for i in range(1, na + 1)]
    cols += [U[k0 - nk - j: N - nk - j] for j in range(nb)]
    return np.column_stack(cols), Y[k0:], k0


@dataclass(frozen=True)
class ARXFit:
    """Result of :func:`fit_arx`.

    Attributes
    ----------
    model : ARX
        Identified model (with the operating point ``(y_op, u_op)`` = data means when the
        means were removed).
    theta : ndarray, shape ``(na + nb,)``
    covariance : ndarray, shape ``(na + nb, na + nb)``
        ``sigma^2 (Phi^T Phi)^-1``, sigma^2 the residual variance with ``N - d`` degrees of
        freedom.
    std_errors : ndarray, shape ``(na + nb,)``
    residuals : ndarray
        One-step prediction errors on the estimation data [output unit].
    fit_percent : float
        One-step-ahead fit on the estimation data [%] (MATLAB's ``FitPercent`` for ARX).
    loss : float
        Mean squared residual V.
    aic, fpe : float
        ``N log V + 2 d`` and ``V (1 + d/N) / (1 - d/N)``.
    n_samples : int
        Number of regression rows N.
    """

    model: ARX
    theta: Array
    covariance: Array
    std_errors: Array
    residuals: Array
    fit_percent: float
    loss: float
    aic: float
    fpe: float
    n_samples: int
    info: dict[str, Any] = field(default_factory=dict)

    def compare(self, u: ArrayLike, y: ArrayLike, horizon: int | None = 1) -> float:
        """Fit % of the model on data ``(u, y)``; see :func:`compare`."""
        return compare(self.model, u, y, horizon)


def fit_arx(u: ArrayLike, y: ArrayLike, na: int, nb: int, nk: int = 1, Ts: float = 0.1, *,
            remove_mean: bool = False, input_unit: str = "V", output_unit: str = "mm",
            name: str = "identified") -> ARXFit:
    """Least-squares ARX fit (the thesis used MATLAB's ``arx``; Eq. 4.17, 5.1, 5.49).

    Parameters
    ----------
    u, y : array_like, shape ``(N,)``
        Input [input unit] and output [output unit], sampled with ``Ts``.
    na, nb, nk : int
        Orders and input delay (``nk >= 1``).
    Ts : float
        Sampling period [s].
    remove_mean : bool
        Subtract the data means first; the model then carries them as its operating point.

    Raises
    ------
    IdentificationError
        Non-finite data, too few samples for the orders, or an input that does not excite
        the model (constant, or a rank-deficient regression).
    """
    na = positive_int("na", na)
    nb = positive_int("nb", nb)
    nk = positive_int("nk", nk)
    Ts = positive_float("Ts", Ts, "s")
    U, Y = _data(u, y)
    d = na + nb
    k0 = max(na, nk + nb - 1)
    if Y.size - k0 < 2 * d:
        raise IdentificationError(
            f"too few samples for na={na}, nb={nb}, nk={nk}: need at least {k0 + 2 * d}, got "
            f"{Y.size}")
    if np.ptp(U) == 0.0:
        raise IdentificationError("u is constant: the input does not excite the system "
                                  "(use a PRBS or steps)")
    u_op = float(U.mean()) if remove_mean else 0.0
    y_op = float(Y.mean()) if remove_mean else 0.0
    Phi, T, _ = regressors(U - u_op, Y - y_op, na, nb, nk)
    theta, _, rank, sv = np.linalg.lstsq(Phi, T, rcond=None)
    if rank < d:
        raise IdentificationError(
            f"the regression is rank deficient (rank {rank} < {d} parameters): the input is "
            "not persistently exciting for these orders, or the orders are too high")
    res = T - Phi @ theta
    N = T.size
    V = float(res @ res) / N
    sigma2 = float(res @ res) / max(N - d, 1)
    cov = sigma2 * np.linalg.inv(Phi.T @ Phi)
    try:
        model = ARX(theta, na, nb, nk, Ts, y_op=y_op, u_op=u_op, name=name,
                    input_unit=input_unit, output_unit=output_unit)
    except ValueError as exc:
        raise IdentificationError(f"the fitted parameters do not form a model: {exc}") from exc
    fit1 = fit_percent(T, Phi @ theta) if np.ptp(T) > 0 else math.nan
    aic = N * math.log(V) + 2 * d if V > 0 else -math.inf
    fpe = V * (1 + d / N) / (1 - d / N)
    return ARXFit(model=model, theta=cast(NDArray[np.float64], theta), covariance=cov,
                  std_errors=np.sqrt(np.diag(cov)),
                  residuals=res, fit_percent=fit1, loss=V, aic=aic, fpe=fpe, n_samples=N,
                  info={"rank": int(rank), "singular_values": sv})


def predict(model: ARX, u: ArrayLike, y: ArrayLike, horizon: int | None = 1) -> Array:
    """``horizon``-step-ahead predictions ``yhat(k | k - horizon)`` from measured data.

    ``horizon = 1`` is the one-step-ahead predictor, ``None`` (or ``inf``) the free-run
    simulation started from the first measured samples. The first
    ``k0 = max(na, nk + nb - 1)`` samples are returned as measured.

    Returns
    -------
    yhat : ndarray, shape ``(N,)`` [output unit]
    """
    U, Y = _data(u, y)
    na, nb, nk = model.na, model.nb, model.nk
    k0 = max(na, nk + nb - 1)
    N = Y.size
    Ud = U - model.u_op
    Yd = Y - model.y_op
    a, b = model.theta[:na], model.theta[na:]
    if horizon is None or (isinstance(horizon, float) and math.isinf(horizon)):
        if N <= k0:
            return cast("Array", Y.copy())
        # ARX.simulate's y(0) is given: start it at k0 - 1 with the measured history
        # y(k0-1) .. y(k0-na) and u(k0-2) .. u(k0-1-m) (the oldest may not exist and is not
        # used for any predicted sample: padded with the operating point)
        m = nk + nb - 1
        y0 = Y[k0 - na: k0][::-1]
        u_hist = [U[k0 - 1 - i] if k0 - 1 - i >= 0 else model.u_op for i in range(1, m + 1)]
        sim = model.simulate(U[k0 - 1:], y0=y0 if na > 1 else float(y0[0]),
                             u0=np.asarray(u_hist) if m > 1 else float(u_hist[0]))
        out = Y.copy()
        out[k0:] = sim[1:]
        return cast("Array", out)
    h = positive_int("horizon", horizon)
    # forced part: sum_j b_j u(k-nk-j+1), identical for every horizon
    forced = np.zeros(N)
    for j in range(nb):
        lag = nk + j
        forced[lag:] += b[j] * Ud[: N - lag]
    preds = [Yd]  # preds[s][k] = yhat(k | k - s), preds[0] = measurement
    for s in range(1, h + 1):
        p = forced.copy()
        for i in range(1, na + 1):
            src = preds[max(s - i, 0)]
            p[i:] += a[i - 1] * src[: N - i]
        preds.append(p)
    out = preds[h] + model.y_op
    start = k0 + h - 1
    out[:start] = Y[:start]
    return out


def compare(model: ARX, u: ArrayLike, y: ArrayLike, horizon: int | None = 1) -> float:
    """Return the fit % of ``horizon``-step predictions (``None``: free run) against ``y``.

    Scored on the samples that have a full prediction (MATLAB ``compare``).
    """
    U, Y = _data(u, y)
    with np.errstate(over="ignore", invalid="ignore"):
        yhat = predict(model, U, Y, horizon)
    if not np.all(np.isfinite(yhat)):
        return -math.inf  # an unstable model's free run diverged
    k0 = max(model.na, model.nk + model.nb - 1)
    start = k0 + (0 if horizon is None or (isinstance(horizon, float) and math.isinf(horizon))
                  else int(horizon) - 1)
    return fit_percent(Y[start:], yhat[start:])


@dataclass(frozen=True)
class OrderSelection:
    """Result of :func:`select_order`: one row per (na, nb, nk) and the best per criterion."""

    rows: list[dict[str, Any]]
    best_aic: tuple[int, int, int]
    best_fpe: tuple[int, int, int]
    best_validation: tuple[int, int, int] | None


def select_order(u: ArrayLike, y: ArrayLike, Ts: float, *, na: Iterable[int] = (1, 2, 3, 4),
                 nb: Iterable[int] = (1, 2, 3), nk: Iterable[int] = (1, 2),
                 validation: tuple[ArrayLike, ArrayLike] | None = None,
                 validation_horizon: int | None = None) -> OrderSelection:
    """Fit every ARX order of the grid; rank by AIC, FPE and (given data) validation fit.

    Parameters
    ----------
    u, y : array_like
        Estimation data.
    na, nb, nk : iterables of int
        The grid.
    validation : (u_val, y_val), optional
        Validation data (never used for estimation); scored by :func:`compare` with
        ``validation_horizon`` (default free run).
    """
    rows: list[dict[str, Any]] = []
    for a_, b_, k_ in itertools.product(na, nb, nk):
        try:
            f = fit_arx(u, y, int(a_), int(b_), int(k_), Ts)
        except IdentificationError as exc:
            rows.append({"na": a_, "nb": b_, "nk": k_, "error": str(exc)})
            continue
        row = {"na": int(a_), "nb": int(b_), "nk": int(k_), "aic": f.aic, "fpe": f.fpe,
               "loss": f.loss, "fit_one_step": f.fit_percent}
        if validation is not None:
            try:
                row["fit_validation"] = compare(f.model, validation[0], validation[1],
                                                validation_horizon)
            except ValueError:
                row["fit_validation"] = -math.inf
        rows.append(row)
    ok = [r for r in rows if "error" not in r]
    if not ok:
        raise IdentificationError("no order of the grid could be fitted")

    def key(r: dict[str, Any]) -> tuple[int, int, int]:
        return (r["na"], r["nb"], r["nk"])

    # ties (e.g. noise-free data) go to the smallest model
    best_aic = key(min(ok, key=lambda r: (r["aic"], r["na"] + r["nb"], r["nk"])))
    best_fpe = key(min(ok, key=lambda r: (r["fpe"], r["na"] + r["nb"], r["nk"])))
    best_val = None
    if validation is not None:
        best_val = key(max(ok, key=lambda r: (r["fit_validation"], -(r["na"] + r["nb"]))))
    return OrderSelection(rows, best_aic, best_fpe, best_val)
