"""Recursive least squares (thesis section 5.5, SPEC section 5).

The exactness tests compare the recursion, after every sample, with the regularised batch
least-squares solution computed independently here (cumulative or sliding-window sums and
``np.linalg.solve``), as SPEC section 5 asks:
``theta(k) = (P0^-1 + sum phi phi^T)^-1 (P0^-1 theta0 + sum phi y)``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.lib.stride_tricks import sliding_window_view

from mpc_muscle.estimation import RLS, RLSInfo

# G3 of Eq. 5.49, l(k) = 1.4406 l(k-1) - 0.4619 l(k-2) + 0.1766 u(k-1), thesis convention
# y(k) = theta^T phi(k) with phi(k) = [l(k-1), l(k-2), u(k-1)] (SPEC section 1).
THETA_G3 = np.array([1.4406, -0.4619, 0.1766])
# A "loaded" variant for the tracking test: poles 0.9 and 0.4, lower input gain.
THETA_LOADED = np.array([1.30, -0.36, 0.10])
ZETA = 1e3            # thesis P(0) = zeta I, Eq. 5.24 and section 5.5.3
EXACT_RTOL = 1e-9     # SPEC section 5: exact identities to ~1e-9 relative
EPS = np.finfo(float).eps


def arx_data(theta_seq, n_samples, *, bit_period=10, noise=0.1, seed=0):
    """Regressors and outputs of the ARX ``l(k) = theta^T [l(k-1), l(k-2), u(k-1)] + e(k)``.

    ``theta_seq`` is a ``(3,)`` vector or a callable ``k -> theta`` (time-varying plant); the input
    is a +-10 V PRBS-like sequence held for ``bit_period`` samples.
    """
    rng = np.random.default_rng(seed)
    th = theta_seq if callable(theta_seq) else (lambda k: theta_seq)
    u = np.repeat(rng.choice([-10.0, 10.0], n_samples // bit_period + 2), bit_period)
    u = u[: n_samples + 2]
    y = np.zeros(n_samples + 2)
    e = noise * rng.standard_normal(n_samples + 2)
    for k in range(2, n_samples + 2):
        y[k] = th(k - 2) @ (y[k - 1], y[k - 2], u[k - 1]) + e[k]
    phi = np.column_stack([y[1:-1], y[:-2], u[1:-1]])
    return phi, y[2:]


def run(rls, phi, y):
    """Estimates after every sample, shape ``(N, n)``."""
    return np.array([rls.update(p, yk) for p, yk in zip(phi, y, strict=True)])


def rel_err(a, b):
    return np.linalg.norm(a - b, axis=-1) / np.linalg.norm(b, axis=-1)


@pytest.fixture(scope="module")
def g3_data():
    """10^4 samples of G3 under a PRBS input [mm, V]."""
    return arx_data(THETA_G3, 10_000, bit_period=3, noise=0.2, seed=1)


@pytest.fixture(scope="module")
def theta0_prior():
    return np.array([1.0, 0.0, 0.5])


def batch_growing(phi, y, theta0, P0):
    """Regularised batch LS after every sample via cumulative sums."""
    P0inv = np.linalg.inv(P0)
    F = P0inv + np.cumsum(phi[:, :, None] * phi[:, None, :], axis=0)
    g = P0inv @ theta0 + np.cumsum(phi * y[:, None], axis=0)
    return np.linalg.solve(F, g[..., None])[..., 0], F


def batch_window(phi, y, theta0, P0, L):
    """Regularised batch LS over the last ``L`` samples, after every sample."""
    n = phi.shape[1]
    Wp = sliding_window_view(np.vstack([np.zeros((L - 1, n)), phi]), L, axis=0)  # (N, n, L)
    Wy = sliding_window_view(np.concatenate([np.zeros(L - 1), y]), L)             # (N, L)
    P0inv = np.linalg.inv(P0)
    F = P0inv + np.einsum("kil,kjl->kij", Wp, Wp)
    g = P0inv @ theta0 + np.einsum("kil,kl->ki", Wp, Wy)
    return np.linalg.solve(F, g[..., None])[..., 0], F


# -- exact identities -------------------------------------------------------------------------

def test_standard_rls_equals_batch_every_sample(g3_data, theta0_prior):
    phi, y = g3_data
    rls = RLS(theta0_prior, P0=ZETA)
    est = run(rls, phi, y)
    ref, F = batch_growing(phi, y, theta0_prior, ZETA * np.eye(3))
    assert rel_err(est, ref).max() < EXACT_RTOL
    np.testing.assert_allclose(rls.P, np.linalg.inv(F[-1]), rtol=1e-9, atol=0)
    assert rls.k == len(y)
    assert rls.last_update_ok


def test_standard_rls_matrix_P0_equals_batch(g3_data):
    phi, y = g3_data[0][:2000], g3_data[1][:2000]
    A = np.array([[2.0, 0.3, 0.0], [0.3, 1.0, 0.1], [0.0, 0.1, 0.5]])
    theta0 = np.array([0.5, 0.2, -0.1])
    est = run(RLS(theta0, P0=A), phi, y)
    ref, _ = batch_growing(phi, y, theta0, A)
    assert rel_err(est, ref).max() < EXACT_RTOL


@pytest.mark.parametrize("lam", [0.99, 0.95])
def test_forgetting_rls_equals_weighted_batch(g3_data, theta0_prior, lam):
    # F(k) = lam^k P0^-1 + sum_i lam^(k-i) phi phi^T; dividing by lam^k gives positive weights
    # lam^-i (no cancellation), so the cumulative sums stay accurate.
    n_samples = 3000 if lam == 0.99 else 600   # lam^-N must stay far from overflow
    phi, y = g3_data[0][:n_samples], g3_data[1][:n_samples]
    w = lam ** -np.arange(1.0, n_samples + 1)
    P0inv = np.eye(3) / ZETA
    F = P0inv + np.cumsum(w[:, None, None] * phi[:, :, None] * phi[:, None, :], axis=0)
    g = P0inv @ theta0_prior + np.cumsum(w[:, None] * phi * y[:, None], axis=0)
    ref = np.linalg.solve(F, g[..., None])[..., 0]
    rls = RLS(theta0_prior, P0=ZETA, forgetting=lam, max_trace=math.inf)
    est = run(rls, phi, y)
    assert rel_err(est, ref).max() < EXACT_RTOL
    P_ref = np.linalg.inv(F[-1] * lam**n_samples)
    np.testing.assert_allclose(rls.P, P_ref, rtol=1e-8, atol=0)


@pytest.mark.parametrize("L", [20, 50, 500])
def test_window_rls_equals_window_batch(g3_data, theta0_prior, L):
    phi, y = g3_data
    rls = RLS(theta0_prior, P0=ZETA, window=L)
    est = run(rls, phi, y)
    ref, F = batch_window(phi, y, theta0_prior, ZETA * np.eye(3), L)
    assert rel_err(est, ref).max() < EXACT_RTOL
    np.testing.assert_allclose(rls.P, np.linalg.inv(F[-1]), rtol=1e-8, atol=0)
    assert rls.info.refactorizations > 0


def exact_window_solution(phi, y, theta0, zeta, L, k):
    """The window batch solution at sample k in exact rational arithmetic (``Fraction``).

    The data are binary floating-point numbers, i.e. exact rationals, so
    ``(P0^-1 + sum phi phi^T) theta = P0^-1 theta0 + sum phi y`` over the last L samples is
    solved without any rounding (Gauss-Jordan on Fractions); only the final conversion to
    float rounds. An independent, exact reference for ill-conditioned windows, where a
    float64 batch solve is itself off by ``cond(F) eps``.
    """
    from fractions import Fraction

    n = phi.shape[1]
    inv = 1 / Fraction(zeta)
    M = [[inv if i == j else Fraction(0) for j in range(n)] + [inv * Fraction(theta0[i])]
         for i in range(n)]
    for t in range(max(0, k - L + 1), k + 1):
        p = [Fraction(v) for v in phi[t]] + [Fraction(y[t])]
        for i in range(n):
            for j in range(n + 1):
                M[i][j] += p[i] * p[j]
    for c in range(n):
        piv = next(r for r in range(c, n) if M[r][c] != 0)
        M[c], M[piv] = M[piv], M[c]
        for r in range(n):
            if r != c and M[r][c] != 0:
                f = M[r][c] / M[c][c]
                M[r] = [a - f * b for a, b in zip(M[r], M[c], strict=True)]
    return np.array([float(M[i][n] / M[i][i]) for i in range(n)])


@pytest.mark.parametrize(("bit_period", "noise"), [(30, 0.01), (50, 0.003)])
def test_window_rls_equals_exact_reference_when_ill_conditioned(bit_period, noise):
    # right-answers issue, item 4: the information-matrix solve was 4.2e-9 relative from a
    # 40-digit batch reference at cond(F) = 7e6 (1.2e-8 here at 1.7e8); the QR form holds
    # <= 1e-9 at cond(F) >= 1e7 (measured 5e-13 / 2e-12)
    L = 100
    phi, y = arx_data(THETA_G3, 2000, bit_period=bit_period, noise=noise, seed=1)
    th0 = np.array([1.0, 0.0, 0.5])
    est = run(RLS(th0, P0=ZETA, window=L), phi, y)
    _, F = batch_window(phi, y, th0, ZETA * np.eye(3), L)
    cond = np.linalg.cond(F)
    checks = [k for k in range(L, 2000, 13) if cond[k] >= 1e7]
    assert len(checks) >= 5                              # the ill-conditioned regime is hit
    for k in checks[:25]:
        ex = exact_window_solution(phi, y, th0, ZETA, L, k)
        assert rel_err(est[k], ex) <= 1e-10, (k, cond[k])


@pytest.mark.parametrize("L", [3, 4, 8])
def test_short_window_is_as_accurate_as_batch(theta0_prior, L):
    # With L close to n the window problem is ill-conditioned (only P0^-1 = 1e-3 I regularises
    # it), so compare relative to its condition number: a Sherman-Morrison downdate of P loses
    # many more digits here than the solve-based implementation.
    phi, y = arx_data(THETA_G3, 3000, bit_period=10, noise=0.1, seed=2)
    est = run(RLS(theta0_prior, P0=ZETA, window=L), phi, y)
    ref, F = batch_window(phi, y, theta0_prior, ZETA * np.eye(3), L)
    assert np.all(rel_err(est, ref) < 1e3 * EPS * np.maximum.accumulate(np.linalg.cond(F)))


def test_window_before_full_equals_standard(g3_data, theta0_prior):
    phi, y = g3_data[0][:40], g3_data[1][:40]
    a = run(RLS(theta0_prior, window=40), phi, y)
    b = run(RLS(theta0_prior), phi, y)
    assert rel_err(a, b).max() < EXACT_RTOL


def test_thesis_four_parameter_model():
    # Eq. 5.36-5.38: theta0 = [1.1209, 0.2517, 0.2564, 0.1995], phi = [l(k-1) l(k-2) u(k-1) u(k-2)]
    theta0 = np.array([1.1209, 0.2517, 0.2564, 0.1995])
    rng = np.random.default_rng(3)
    phi = rng.normal(size=(500, 4))
    y = phi @ (theta0 * 0.8) + 0.01 * rng.standard_normal(500)
    for window in (None, 100):
        est = run(RLS(theta0, P0=1e3, window=window), phi, y)
        Lw = 500 if window is None else window
        ref, _ = batch_window(phi, y, theta0, 1e3 * np.eye(4), Lw)
        assert rel_err(est, ref).max() < EXACT_RTOL


# -- tracking -----------------------------------------------------------------------------------

def test_forgetting_tracks_parameter_step():
    switch, n_samples = 3000, 6000
    phi, y = arx_data(lambda k: THETA_G3 if k < switch else THETA_LOADED, n_samples,
                      bit_period=5, noise=0.05, seed=4)
    forget = RLS(np.zeros(3), P0=ZETA, forgetting=0.98)
    plain = RLS(np.zeros(3), P0=ZETA)
    est_f = run(forget, phi, y)
    est_p = run(plain, phi, y)
    assert rel_err(est_f[switch - 1], THETA_G3) < 0.01          # converged before the step
    assert rel_err(est_f[-1], THETA_LOADED) < 0.01              # re-converged after it
    assert rel_err(est_f[switch + 300], THETA_LOADED) < 0.02    # within ~300 samples
    assert rel_err(est_p[-1], THETA_LOADED) > 0.05              # without forgetting it lags


def test_window_tracks_parameter_step():
    switch, L = 2000, 300
    phi, y = arx_data(lambda k: THETA_G3 if k < switch else THETA_LOADED, 4000,
                      bit_period=5, noise=0.05, seed=5)
    est = run(RLS(np.zeros(3), P0=ZETA, window=L), phi, y)
    assert rel_err(est[switch - 1], THETA_G3) < 0.01
    assert rel_err(est[switch + L + 10], THETA_LOADED) < 0.01   # old data have left the window


# -- safeguards ---------------------------------------------------------------------------------

BAD_SAMPLES = [
    (np.array([np.nan, 1.0, 1.0]), 1.0),
    (np.array([1.0, np.inf, 1.0]), 1.0),
    (np.array([1.0, 1.0, -np.inf]), 1.0),
    (np.array([1.0, 1.0, 1.0]), np.nan),
    (np.array([1.0, 1.0, 1.0]), np.inf),
    (np.array([1e200, 1.0, 1.0]), 1.0),     # finite but would overflow phi^T P phi
    (np.array([1e80, 1.0, 1.0]), 1.0),      # finite, |phi|^2 = 1e160 above the corrupt-data bound
]


@pytest.mark.parametrize("kwargs", [{}, {"forgetting": 0.97}, {"window": 20}],
                         ids=["standard", "forgetting", "window"])
def test_nonfinite_sample_rejected_without_state_change(g3_data, kwargs):
    phi, y = g3_data[0][:60], g3_data[1][:60]
    rls = RLS(np.zeros(3), P0=ZETA, **kwargs)
    clean = RLS(np.zeros(3), P0=ZETA, **kwargs)
    run(rls, phi[:30], y[:30])
    run(clean, phi[:30], y[:30])
    for i, (bad_phi, bad_y) in enumerate(BAD_SAMPLES, start=1):
        theta, P, k = rls.theta, rls.P, rls.k
        out = rls.update(bad_phi, bad_y)
        assert not rls.last_update_ok
        assert rls.rejected == i
        assert rls.info.status == "rejected_nonfinite"
        assert not rls.info.ok
        assert rls.k == k
        np.testing.assert_array_equal(out, theta)
        np.testing.assert_array_equal(rls.theta, theta)
        np.testing.assert_array_equal(rls.P, P)
    # later samples behave as if the bad ones had never arrived (also inside the window)
    np.testing.assert_allclose(run(rls, phi[30:], y[30:]), run(clean, phi[30:], y[30:]),
                               rtol=1e-12, atol=0)
    assert rls.last_update_ok
    assert rls.info.status == "ok"


@pytest.mark.parametrize("kwargs", [{}, {"forgetting": 0.97}, {"window": 10}],
                         ids=["standard", "forgetting", "window"])
def test_P_exactly_symmetric_and_positive_definite(g3_data, kwargs):
    phi, y = g3_data[0][:2000], g3_data[1][:2000]
    rls = RLS(np.zeros(3), P0=ZETA, **kwargs)
    for p, yk in zip(phi, y, strict=True):
        rls.update(p, yk)
        P = rls.P
        assert np.array_equal(P, P.T)
    assert np.all(np.linalg.eigvalsh(rls.P) > 0)


def test_projection_keeps_sign_and_min_magnitude():
    # plant with a negative input gain while the prior says positive: the raw LS estimate turns
    # negative but the returned theta[2] stays >= min_abs
    theta_true = np.array([1.4406, -0.4619, -0.1766])
    phi, y = arx_data(theta_true, 500, bit_period=5, noise=0.05, seed=6)
    rls = RLS(THETA_G3, P0=ZETA, sign_index=2, min_abs=1e-3)
    for p, yk in zip(phi, y, strict=True):
        theta = rls.update(p, yk)
        assert theta[2] >= 1e-3
        np.testing.assert_array_equal(theta, rls.theta)
    assert rls.theta_unprojected[2] < -0.1          # the estimator itself saw the sign change
    assert rls.theta[2] == 1e-3
    assert rls.info.projected
    np.testing.assert_array_equal(rls.theta[:2], rls.theta_unprojected[:2])
    assert rls.predict(phi[-1]) == pytest.approx(phi[-1] @ rls.theta)


def test_projection_negative_sign_and_callable():
    rls = RLS([0.5, -0.2], P0=10.0, sign_index=1, min_abs=0.05,
              projection=lambda th: np.clip(th, -1.0, 1.0))
    rls.update([1.0, 1.0], 100.0)                    # pushes both parameters far positive
    th = rls.theta
    assert th[1] == -0.05
    assert th[0] == 1.0
    assert rls.info.projected
    assert rls.theta_unprojected[0] > 1.0
    assert rls.theta_unprojected[1] > 0.0


def test_projection_inactive_reports_not_projected(g3_data):
    rls = RLS(THETA_G3, sign_index=2, min_abs=1e-3)
    run(rls, g3_data[0][:200], g3_data[1][:200])
    assert not rls.info.projected
    np.testing.assert_array_equal(rls.theta, rls.theta_unprojected)


def test_trace_bound_rescale_holds_without_excitation():
    # phi = e1 excites one direction only: with forgetting, P grows by 1/lam in the others
    rls = RLS(np.zeros(3), P0=1.0, forgetting=0.9)
    assert rls.max_trace == pytest.approx(10 * 3.0)           # documented default 10 trace(P0)
    for _ in range(200):
        rls.update([1.0, 0.0, 0.0], 1.0)
        assert np.trace(rls.P) <= rls.max_trace * (1 + 1e-12)
    assert rls.info.trace_events > 0
    assert np.trace(rls.P) == pytest.approx(rls.max_trace)
    # the excited direction keeps converging (like lambda = 1 once the bound is active)
    assert abs(rls.theta[0] - 1.0) < 1e-3


def test_trace_bound_reset_restores_P0():
    rls = RLS(np.zeros(2), P0=2.0, forgetting=0.5, max_trace=5.0, on_trace="reset")
    statuses = []
    for _ in range(10):
        rls.update([1.0, 0.0], 1.0)
        statuses.append(rls.info.status)
        assert np.trace(rls.P) <= 5.0
    assert "trace_reset" in statuses
    i = statuses.index("trace_reset")
    assert i > 0
    assert rls.info.trace_events >= 1
    # the reset restores P0 itself (and keeps theta)
    rls2 = RLS(np.zeros(2), P0=2.0, forgetting=0.5, max_trace=5.0, on_trace="reset")
    for _ in range(i + 1):
        theta = rls2.update([1.0, 0.0], 1.0)
    assert rls2.info.status == "trace_reset"
    np.testing.assert_array_equal(rls2.P, 2.0 * np.eye(2))
    assert theta[0] > 0.5                                   # the estimate was not reset


def test_trace_bound_can_be_disabled():
    rls = RLS(np.zeros(3), P0=1.0, forgetting=0.9, max_trace=math.inf)
    for _ in range(100):
        rls.update([1.0, 0.0, 0.0], 1.0)
    assert np.trace(rls.P) > 1e4
    assert rls.info.trace_events == 0


def test_covariance_blow_up_without_bound_is_detected_and_reset(recwarn):
    # right-answers issue, item 7: with max_trace = inf, P reached inf after ~4,100 samples
    # and every later sample was reported "rejected_nonfinite"
    rls = RLS(np.zeros(3), P0=1.0, forgetting=0.84, max_trace=math.inf)
    statuses = set()
    for k in range(10_000):
        theta = rls.update([1.0, 0.0, 0.0], 1.0)
        statuses.add(rls.info.status)
        assert np.all(np.isfinite(rls.P)), k
        assert rls.last_update_ok, k
    assert "covariance_reset" in statuses
    assert "rejected_nonfinite" not in statuses
    assert rls.info.trace_events >= 2
    assert rls.rejected == 0
    assert theta[0] == pytest.approx(1.0, abs=1e-9)       # the excited direction converged
    assert not [w for w in recwarn.list if issubclass(w.category, RuntimeWarning)]


# -- lifecycle ----------------------------------------------------------------------------------

def test_reset_and_copy(g3_data):
    phi, y = g3_data[0][:100], g3_data[1][:100]
    for kwargs in ({}, {"window": 30}):
        rls = RLS(THETA_G3, P0=ZETA, **kwargs)
        info0 = rls.info
        assert isinstance(info0, RLSInfo)
        assert info0.status == "initial"
        assert not info0.ok
        assert math.isnan(info0.error)
        run(rls, phi[:50], y[:50])
        twin = rls.copy()
        a = run(rls, phi[50:], y[50:])
        b = run(twin, phi[50:], y[50:])
        np.testing.assert_array_equal(a, b)
        rls.reset()
        np.testing.assert_array_equal(rls.theta, THETA_G3)
        np.testing.assert_array_equal(rls.P, ZETA * np.eye(3))
        assert rls.k == 0
        assert rls.rejected == 0
        np.testing.assert_array_equal(run(rls, phi, y), run(RLS(THETA_G3, **kwargs), phi, y))
        rls.reset(theta0=np.ones(3))
        np.testing.assert_array_equal(rls.theta, np.ones(3))


def test_returned_arrays_are_copies():
    rls = RLS(np.zeros(2))
    out = rls.update([1.0, 2.0], 1.0)
    out[:] = 99.0
    rls.theta[:] = 99.0
    rls.P[:] = 99.0
    assert not np.any(rls.theta == 99.0)
    assert not np.any(rls.P == 99.0)
    assert rls.n_params == 2
    assert rls.forgetting == 1.0
    assert rls.window is None
    assert rls.last_error == pytest.approx(1.0)


def test_accepts_lists_and_numpy_scalars():
    a, b = RLS(np.zeros(3)), RLS(np.zeros(3))
    a.update([1, 2, 3], np.float32(2.0))
    b.update(np.array([1.0, 2.0, 3.0]), 2.0)
    np.testing.assert_allclose(a.theta, b.theta, rtol=1e-7)


# -- properties ---------------------------------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 6),
    n_samples=st.integers(1, 40),
    window=st.one_of(st.none(), st.integers(0, 10)),
    log_zeta=st.floats(-2.0, 3.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_property_equals_batch(n, n_samples, window, log_zeta, seed):
    rng = np.random.default_rng(seed)
    phi = rng.normal(scale=3.0, size=(n_samples, n))
    y = rng.normal(scale=5.0, size=n_samples)
    theta0 = rng.normal(size=n)
    zeta = 10.0**log_zeta
    L = None if window is None else n + window
    est = run(RLS(theta0, P0=zeta, window=L), phi, y)
    ref, F = batch_window(phi, y, theta0, zeta * np.eye(n), n_samples if L is None else L)
    # Random data are not always well posed: round-off made while F was badly conditioned
    # persists, and an estimate passing near zero keeps the absolute error of the larger earlier
    # ones, so scale by the worst so far. (The 1e-9 claims are the tests above, on rig-like data;
    # an algebra error here would show as O(1).)
    tol = 1e3 * EPS * np.maximum.accumulate(np.linalg.cond(F))
    scale = np.maximum.accumulate(np.maximum(np.linalg.norm(ref, axis=1), np.linalg.norm(theta0)))
    assert np.all(np.linalg.norm(est - ref, axis=1) <= np.maximum(tol, 1e-10) * scale)


@settings(max_examples=60, deadline=None)
@given(
    data=st.lists(
        st.tuples(st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3), st.floats(-1e3, 1e3)),
        min_size=1, max_size=30),
    lam=st.floats(0.5, 1.0),
    min_abs=st.floats(0.0, 1.0),
)
def test_property_safeguards(data, lam, min_abs):
    rls = RLS([0.1, 0.2, -0.3], P0=100.0, forgetting=lam, sign_index=2, min_abs=min_abs)
    for p, yk in data:
        th = rls.update(p, yk)
        assert th[2] <= -min_abs
        P = rls.P
        assert np.array_equal(P, P.T)
        assert np.trace(P) <= rls.max_trace * (1 + 1e-12)
        assert np.all(np.isfinite(th))
        assert np.all(np.isfinite(P))


# -- error paths --------------------------------------------------------------------------------

SPD_BAD = np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
NONSYM = np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"theta0": [1.0, np.nan, 0.0]}, r"theta0 must contain only finite"),
        ({"theta0": [[1.0, 2.0]]}, r"theta0 must be a 1-D array"),
        ({"theta0": []}, r"theta0 must have at least 1"),
        ({"P0": 0.0}, r"P0 must be finite and in \(0, inf\]"),
        ({"P0": -1.0}, r"P0 must be finite and in \(0"),
        ({"P0": np.inf}, r"P0 must be finite"),
        ({"P0": "big"}, r"P0 must be a positive scalar"),
        ({"P0": [1.0, 0.0, 1.0]}, r"P0 as a vector .* in \(0, inf\)"),
        ({"P0": np.eye(2)}, r"P0 must be a finite \(3, 3\) matrix"),
        ({"P0": SPD_BAD}, r"P0 must be symmetric positive definite"),
        ({"P0": NONSYM}, r"P0 must be symmetric positive definite, got a non-symmetric"),
        ({"forgetting": 0.0}, r"forgetting must be finite and in \(0, 1\]"),
        ({"forgetting": 1.01}, r"forgetting must be finite and in \(0, 1\]"),
        ({"forgetting": np.nan}, r"forgetting must be finite"),
        ({"window": 2}, r"window must be an integer >= 3"),
        ({"window": 10.5}, r"window must be an integer >= 3"),
        ({"window": 10, "forgetting": 0.99}, r"forgetting must be 1.0 when window is set"),
        ({"max_trace": 1.0}, r"max_trace must be in \[trace\(P0\), inf\]"),
        ({"max_trace": np.nan}, r"max_trace must be in"),
        ({"on_trace": "clip"}, r"on_trace must be 'rescale' or 'reset'"),
        ({"sign_index": 3}, r"sign_index must be an integer in \[0, 2\]"),
        ({"sign_index": 1, "theta0": [1.0, 0.0, 1.0]}, r"theta0\[sign_index\] must be non-zero"),
        ({"sign_index": 0, "min_abs": -1.0}, r"min_abs must be finite and in \[0, inf\]"),
        ({"min_abs": 0.1}, r"min_abs needs sign_index"),
        ({"projection": 3.0}, r"projection must be a callable"),
        ({"window": 5, "refactor_every": 0}, r"refactor_every must be an integer >= 1"),
    ],
)
def test_constructor_errors(kwargs, match):
    args = {"theta0": [1.0, 0.5, 0.2]} | kwargs
    with pytest.raises(ValueError, match=match):
        RLS(**args)


@pytest.mark.parametrize(
    ("phi", "y", "match"),
    [
        ([1.0, 2.0], 1.0, r"phi must have shape \(3,\), got \(2,\)"),
        (np.ones((3, 1)), 1.0, r"phi must have shape \(3,\), got \(3, 1\)"),
        ([1.0, 2.0, 3.0], [1.0, 2.0], r"y must be a scalar"),
    ],
)
def test_update_errors(phi, y, match):
    rls = RLS(np.zeros(3))
    with pytest.raises(ValueError, match=match):
        rls.update(phi, y)
    assert rls.k == 0
    assert rls.rejected == 0


def test_reset_and_projection_errors():
    rls = RLS([1.0, 0.5, 0.2], sign_index=2, min_abs=1e-3)
    with pytest.raises(ValueError, match=r"theta0 must have shape \(3,\)"):
        rls.reset(theta0=[1.0, 2.0])
    with pytest.raises(ValueError, match=r"theta0\[2\] must keep the sign"):
        rls.reset(theta0=[1.0, 0.5, -0.2])
    with pytest.raises(ValueError, match=r"projection must return shape \(2,\)"):
        RLS([1.0, 0.5], projection=lambda th: th[:1])     # checked at once on theta0


@pytest.mark.parametrize("kw", [dict(), dict(forgetting=0.95),
                                dict(forgetting=0.9, max_trace=4000.0),
                                dict(forgetting=0.9, max_trace=4000.0, on_trace="reset"),
                                dict(forgetting=0.84, max_trace=math.inf),
                                dict(forgetting=0.97, sign_index=2, min_abs=0.05)])
def test_compiled_update_equals_the_numpy_reference(kw):
    # the compiled arithmetic (rls_standard loops) against numpy, sample by sample, including
    # trace rescaling / resets and the blow-up guard on unexciting data
    rng = np.random.default_rng(7)
    a = RLS([0.5, 0.1, 0.3], P0=1e3, **kw)
    b = RLS([0.5, 0.1, 0.3], P0=1e3, compiled=False, **kw)
    events = set()
    for k in range(3500):
        # excitation drops out (phi = 0: P grows isotropically, up to the guard with max_trace
        # inf; with phi merely tiny, P grows ill-conditioned to 1e19 and any two
        # implementations' roundings part once excitation returns)
        phi = rng.normal(size=3) if k % 1750 < 250 else np.zeros(3)
        y = float(phi @ [0.9, -0.2, 0.4] + 0.01 * rng.normal())
        ta, tb = a.update(phi, y), b.update(phi, y)
        np.testing.assert_allclose(ta, tb, rtol=1e-9, atol=1e-12)
        ia, ib = a.info, b.info
        assert ia.error == pytest.approx(ib.error, rel=1e-9, abs=1e-12)
        assert dataclasses.replace(ia, error=0.0) == dataclasses.replace(ib, error=0.0)
        events.add(ia.status)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-9, atol=1e-12)
    if kw.get("max_trace", 0) > 0:
        assert events & {"trace_rescaled", "trace_reset", "covariance_reset"}, events
