"""Extended Kalman filter against a textbook Kalman filter, the Riccati steady state, a
nonlinear pendulum, and the chi-square consistency of its innovations."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from flexlink.errors import ConfigurationError, FlexlinkError, ParameterError, SimulationError
from flexlink.estimation import EKFSettings, Estimator, ExtendedKalmanFilter


def linear_system(seed: int = 0, n: int = 4, m: int = 2, p: int = 1):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= 0.97 / max(abs(np.linalg.eigvals(A)))
    B = rng.standard_normal((n, p))
    H = rng.standard_normal((m, n))
    L = rng.standard_normal((n, n)) * 0.1
    Qn = L @ L.T + 1e-3 * np.eye(n)  # full matrix
    Rn = np.diag(rng.uniform(0.05, 0.2, m))
    return rng, A, B, H, Qn, Rn


def make_linear_ekf(A, B, H, Qn, Rn, x0, P0):
    return ExtendedKalmanFilter(
        lambda x, w: (A @ x + B @ w, A),
        lambda x: (H @ x, H),
        EKFSettings(process_noise=Qn, measurement_noise=Rn, initial_covariance=P0),
        x0,
    )


def simulate(rng, A, B, H, Qn, Rn, steps, x0):
    """Truth and measurements; w(k) is the input over [k, k+1], y(k) measured at k."""
    n, m = A.shape[0], H.shape[0]
    Lq, Lr = np.linalg.cholesky(Qn), np.linalg.cholesky(Rn)
    xs, ys, ws = [], [], []
    x = x0.copy()
    for k in range(steps):
        w = np.array([np.sin(0.05 * k)])
        x = A @ x + B @ w + Lq @ rng.standard_normal(n)
        xs.append(x)
        ys.append(H @ x + Lr @ rng.standard_normal(m))
        ws.append(w)
    return np.array(xs), np.array(ys), np.array(ws)


def test_linear_ekf_equals_textbook_kalman_filter_and_riccati_steady_state():
    rng, A, B, H, Qn, Rn = linear_system()
    n = A.shape[0]
    x0_true = rng.standard_normal(n)
    _, ys, ws = simulate(rng, A, B, H, Qn, Rn, 400, x0_true)
    P0 = np.eye(n)
    ekf = make_linear_ekf(A, B, H, Qn, Rn, np.zeros(n), P0)
    # textbook KF (Kalman 1960 / Anderson & Moore), standard covariance form
    x, P = np.zeros(n), P0.copy()
    for w, y in zip(ws, ys, strict=True):
        x = A @ x + B @ w
        P = A @ P @ A.T + Qn
        S = H @ P @ H.T + Rn
        K = P @ H.T @ np.linalg.inv(S)
        innov = y - H @ x
        x = x + K @ innov
        P = (np.eye(n) - K @ H) @ P
        rec = ekf.step(w, y)
        np.testing.assert_allclose(rec.x, x, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(rec.innovation, innov, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(rec.innovation_covariance, S, rtol=1e-10)
        assert rec.nis == pytest.approx(innov @ np.linalg.solve(S, innov), rel=1e-9)
        assert rec.trace_P == pytest.approx(np.trace(P), rel=1e-9)
    # steady state: the prior covariance solves the filter Riccati equation
    P_prior = scipy.linalg.solve_discrete_are(A.T, H.T, Qn, Rn)
    K_ss = P_prior @ H.T @ np.linalg.inv(H @ P_prior @ H.T + Rn)
    P_post = (np.eye(n) - K_ss @ H) @ P_prior
    np.testing.assert_allclose(ekf.covariance, P_post, rtol=1e-8, atol=1e-12)
    Pc = ekf.covariance
    assert np.array_equal(Pc, Pc.T)
    assert isinstance(ekf, Estimator)


def test_nis_is_chi_square_with_measurement_dimension_on_consistent_problem():
    rng, A, B, H, Qn, Rn = linear_system(seed=11, n=5, m=3)
    n = A.shape[0]
    P0 = np.eye(n)
    x0_true = rng.multivariate_normal(np.zeros(n), P0)
    N = 4000
    xs, ys, ws = simulate(rng, A, B, H, Qn, Rn, N, x0_true)
    ekf = make_linear_ekf(A, B, H, Qn, Rn, np.zeros(n), P0)
    nis, nees = [], []
    for x_true, w, y in zip(xs, ws, ys, strict=True):
        rec = ekf.step(w, y)
        nis.append(rec.nis)
        e = x_true - rec.x
        nees.append(e @ np.linalg.solve(ekf.covariance, e))
    # mean of N chi2(m) samples: m ± sqrt(2m/N) (about 0.04 here; innovations are white)
    assert np.mean(nis) == pytest.approx(3.0, abs=5 * np.sqrt(2 * 3 / N))
    assert np.mean(nees) == pytest.approx(5.0, abs=0.3)


def pendulum(dt: float, g_l: float = 9.81, c: float = 0.3, length: float = 0.5):
    """Forward-Euler discretised damped pendulum, state (θ, θ̇), bob position measured."""

    def transition(x, w):
        th, om = x
        x_next = np.array([th + dt * om, om + dt * (-g_l * np.sin(th) - c * om + w[0])])
        F = np.array([[1.0, dt], [-dt * g_l * np.cos(th), 1.0 - dt * c]])
        return x_next, F

    def measure(x):
        th = x[0]
        y = length * np.array([np.sin(th), -np.cos(th)])
        H = length * np.array([[np.cos(th), 0.0], [np.sin(th), 0.0]])
        return y, H

    return transition, measure


def test_ekf_pendulum_converges_from_wrong_initial_state():
    dt = 0.01
    transition, measure = pendulum(dt)
    rng = np.random.default_rng(42)
    sigma_y = 0.01
    settings = EKFSettings(
        process_noise=[1e-8, 1e-6],
        measurement_noise=[sigma_y**2, sigma_y**2],
        initial_covariance=[1.0, 4.0],
    )
    x_true = np.array([1.2, 0.0])
    ekf = ExtendedKalmanFilter(transition, measure, settings, np.array([0.1, 1.5]))
    err0 = np.abs(ekf.x - x_true)
    errors = []
    for k in range(500):
        w = np.array([0.5 * np.sin(2.0 * k * dt)])
        y = measure(x_true)[0] + sigma_y * rng.standard_normal(2)
        # measurement at k, then move to k+1: update first, predict for the next sample
        rec = ekf.update(y)
        errors.append(np.abs(rec.x - x_true))
        ekf.predict(w)
        x_true = transition(x_true, w)[0]
    errors = np.array(errors)
    final = errors[-100:].max(axis=0)
    assert np.all(final < 0.02 * np.maximum(err0, 1.0))
    assert final[0] < 0.01 and final[1] < 0.05
    assert np.all(np.isfinite(errors))


def test_joseph_update_keeps_covariance_symmetric_psd_and_reset_restarts():
    rng, A, B, H, Qn, Rn = linear_system(seed=3)
    n = A.shape[0]
    ekf = make_linear_ekf(A, B, H, Qn, Rn, np.zeros(n), 1e6 * np.eye(n))
    for _ in range(50):
        ekf.step(np.zeros(1), rng.standard_normal(2))
        P = ekf.covariance
        assert np.array_equal(P, P.T)
        assert np.linalg.eigvalsh(P)[0] > 0
    ekf.reset(np.ones(n), P0=np.eye(n))
    np.testing.assert_array_equal(ekf.x, np.ones(n))
    np.testing.assert_array_equal(ekf.covariance, np.eye(n))
    ekf.reset(np.zeros(n))
    np.testing.assert_array_equal(ekf.covariance, 1e6 * np.eye(n))


def test_non_finite_measurement_skips_update_and_diverged_model_raises():
    _, A, B, H, Qn, Rn = linear_system(seed=5)
    n = A.shape[0]
    ekf = make_linear_ekf(A, B, H, Qn, Rn, np.zeros(n), np.eye(n))
    x_prior = ekf.predict(np.zeros(1))
    rec = ekf.update(np.array([np.nan, 0.0]))
    assert rec.skipped and np.isnan(rec.nis) and ekf.skipped_updates == 1
    np.testing.assert_array_equal(rec.x, x_prior)
    bad = ExtendedKalmanFilter(
        lambda x, w: (x * np.inf, np.eye(n)),
        lambda x: (H @ x, H),
        EKFSettings(Qn, Rn, np.eye(n)),
        np.ones(n),
    )
    with pytest.raises(SimulationError, match="diverged"):
        bad.predict(np.zeros(1))
    with pytest.raises(ParameterError, match="measurement must have 2"):
        ekf.update(np.zeros(3))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        (dict(process_noise=[[1.0, 0.5], [0.0, 1.0]]), "process_noise must be symmetric"),
        (dict(process_noise=[1.0, -1.0]), "process_noise must be positive semi-definite"),
        (dict(measurement_noise=[0.0]), "measurement_noise must be positive definite"),
        (dict(measurement_noise=[[1.0, 2.0], [2.0, 1.0]]), "measurement_noise must be positive"),
        (dict(initial_covariance=[1.0, 1.0, 1.0]), "initial_covariance must be 2 x 2"),
        (dict(initial_covariance=[np.nan, 1.0]), "initial_covariance must be finite"),
        (dict(process_noise=np.ones((2, 3))), "process_noise must be a vector"),
        (dict(process_noise="big"), "process_noise must be a vector"),
    ],
)
def test_bad_covariances_raise_configuration_error(kwargs, field):
    base = dict(process_noise=[1e-4, 1e-4], measurement_noise=[1e-2], initial_covariance=[1.0, 1.0])
    base.update(kwargs)
    with pytest.raises(ConfigurationError, match=field) as exc:
        EKFSettings(**base)
    assert isinstance(exc.value, FlexlinkError) and "\n" not in str(exc.value)


def test_settings_are_read_only_and_x0_is_checked():
    s = EKFSettings([1e-4, 1e-4], [1e-2], [1.0, 1.0])
    assert s.n_x == 2 and s.n_y == 1
    with pytest.raises(ValueError, match="read-only"):
        s.process_noise[0, 0] = 5.0
    with pytest.raises(ParameterError, match="x0 must be 2"):
        ExtendedKalmanFilter(lambda x, w: (x, np.eye(2)), lambda x: (x[:1], np.eye(1, 2)), s,
                             np.zeros(3))  # fmt: skip


def test_deferred_covariance_update_gives_the_same_filter() -> None:
    """Deferring the covariance update changes when it is computed, not what is computed."""
    rng = np.random.default_rng(11)
    n, m = 5, 2
    A = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    C = rng.standard_normal((m, n))
    settings = EKFSettings(process_noise=np.full(n, 1e-3), measurement_noise=np.full(m, 1e-2),
                           initial_covariance=np.full(n, 1.0))  # fmt: skip
    filters = [
        ExtendedKalmanFilter(lambda x, w: (A @ x, A), lambda x: (C @ x, C), settings, np.zeros(n))
        for _ in range(2)
    ]
    for k in range(10):
        y = rng.standard_normal(m)
        immediate = filters[0].update(y)
        deferred = filters[1].update(y, defer_covariance=True)
        np.testing.assert_allclose(deferred.x, immediate.x, rtol=1e-12, atol=1e-14)
        assert deferred.trace_P == pytest.approx(immediate.trace_P, rel=1e-10)
        if k % 2:  # otherwise the next predict applies the pending update
            np.testing.assert_allclose(filters[1].covariance, filters[0].covariance, rtol=1e-10)
        for f in filters:
            f.predict(np.zeros(1))


def test_compiled_update_equals_the_textbook_formulas() -> None:
    from flexlink.estimation._kernels import (
        UPDATE_NOT_DEFINITE,
        UPDATE_NOT_FINITE,
        UPDATE_OK,
        measurement_update,
    )

    rng = np.random.default_rng(5)
    n, m = 9, 3
    L = rng.standard_normal((n, n))
    P = L @ L.T + np.eye(n)
    H = rng.standard_normal((m, n))
    R = np.diag(rng.uniform(0.1, 1.0, m))
    x, y, y_hat = rng.standard_normal(n), rng.standard_normal(m), rng.standard_normal(m)
    out = np.empty(n), np.empty((n, m)), np.empty(m), np.empty((m, m))
    status, nis, trace_drop = measurement_update(x, P, y, y_hat, H, R, *out)
    x_post, K, nu, S = out
    S_ref = H @ P @ H.T + R
    K_ref = P @ H.T @ np.linalg.inv(S_ref)
    assert status == UPDATE_OK
    np.testing.assert_allclose(S, S_ref, rtol=1e-13)
    np.testing.assert_allclose(K, K_ref, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(nu, y - y_hat, rtol=0, atol=0)
    np.testing.assert_allclose(x_post, x + K_ref @ (y - y_hat), rtol=1e-12)
    assert nis == pytest.approx((y - y_hat) @ np.linalg.solve(S_ref, y - y_hat), rel=1e-12)
    assert trace_drop == pytest.approx(np.trace(K_ref @ S_ref @ K_ref.T), rel=1e-12)

    y_bad = y.copy()
    y_bad[1] = np.nan
    assert measurement_update(x, P, y_bad, y_hat, H, R, *out)[0] == UPDATE_NOT_FINITE
    status = measurement_update(x, P, y, y_hat, H, -R - H @ P @ H.T, *out)[0]
    assert status == UPDATE_NOT_DEFINITE


def test_compiled_covariance_steps_equal_the_textbook_formulas() -> None:
    """The Joseph form for any gain (not only the optimal one) and with a sparse ``H``, and the
    prediction ``F P Fᵀ + Q``."""
    from flexlink.estimation._kernels import covariance_prediction, joseph_update

    rng = np.random.default_rng(6)
    n, m = 11, 3
    L = rng.standard_normal((n, n))
    P = L @ L.T + np.eye(n)
    H = np.zeros((m, n))
    H[0, 2], H[1, 5], H[2, [7, 8, 9]] = 1.0, 1.0, rng.standard_normal(3)  # selections, a gauge
    K = rng.standard_normal((n, m))
    R = np.diag(rng.uniform(0.1, 1.0, m))
    IKH = np.eye(n) - K @ H
    expected = IKH @ P @ IKH.T + K @ R @ K.T
    got = P.copy()
    joseph_update(got, K, H, R)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(got, got.T)

    F = rng.standard_normal((n, n))
    Q = np.diag(rng.uniform(0.1, 1.0, n))
    got = P.copy()
    covariance_prediction(got, F, Q, np.empty((n, n)))
    np.testing.assert_allclose(got, F @ P @ F.T + Q, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(got, got.T)
