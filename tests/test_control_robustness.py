"""Robustness analysis: the estimator-in-the-loop matrix against the real objects, disk margins
against classical margins, and the command."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401
from flexlink.cli import app
from flexlink.control import MPC, MPCSettings
from flexlink.control.robustness import (
    DiskMargin,
    disk_margins,
    estimator_loop_matrix,
    input_loop,
)
from flexlink.estimation.stationary import steady_state_kalman_gain


def _system(seed: int) -> tuple:
    rng = np.random.default_rng(seed)
    nx, nu, ny = 6, 2, 3
    A = np.eye(nx) + 0.05 * rng.standard_normal((nx, nx))
    B = rng.standard_normal((nx, nu))
    C_y = rng.standard_normal((ny, nx))
    return rng, A, B, C_y


def test_the_stationary_kalman_gain_is_the_limit_of_the_filter_recursion() -> None:
    _, A, _, C_y = _system(1)
    Q, R = 0.01 * np.eye(6), 0.1 * np.eye(3)
    P = np.eye(6)
    for _ in range(2000):  # prior covariance recursion of the Kalman filter
        K = P @ C_y.T @ np.linalg.inv(C_y @ P @ C_y.T + R)
        P = A @ (P - K @ C_y @ P) @ A.T + Q
    K = P @ C_y.T @ np.linalg.inv(C_y @ P @ C_y.T + R)
    np.testing.assert_allclose(steady_state_kalman_gain(A, C_y, np.diag(Q), np.diag(R)), K,
                               rtol=1e-8, atol=1e-10)  # fmt: skip


def test_the_loop_matrix_reproduces_mpc_and_kalman_filter_on_a_mismatched_plant() -> None:
    """Stepping the real MPC and a Kalman update on another plant follows ``ξ(k+1) = M ξ(k)``."""
    rng, A, B, C_y = _system(3)
    C_z = C_y[:2]
    settings = MPCSettings(Ts=0.01, Hp=6, Hc=3, output_weights=(3.0, 2.0), input_weights=0.5)
    mpc = MPC(settings, A, B, C_z)
    L = steady_state_kalman_gain(A, C_y, np.full(6, 0.01), np.full(3, 0.1))
    A_p = A + 0.02 * rng.standard_normal((6, 6))
    B_p, C_yp = 1.1 * B, C_y + 0.01 * rng.standard_normal((3, 6))
    M = estimator_loop_matrix(mpc, A, B, C_y, L, (A_p, B_p, C_yp))
    x_p, x_pred, x_prev, w = (rng.standard_normal(n) for n in (6, 6, 6, 2))
    mpc.reset(w, x_prev)
    xi = np.concatenate([x_p, x_pred, x_prev, w])
    for _ in range(25):
        x_hat = x_pred + L @ (C_yp @ x_p - C_y @ x_pred)
        w, _ = mpc.step(x_hat, np.zeros(2))
        x_p, x_pred = A_p @ x_p + B_p @ w, A @ x_hat + B @ w
        xi = M @ xi
        np.testing.assert_allclose(xi[:6], x_p, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(xi[6:12], x_pred, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(xi[18:], w, rtol=1e-9, atol=1e-9)


def _scalar_loop(a: float, b: float, k: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plant ``x⁺ = a x + b u`` under ``w = −k x``: ``L(z) = k b / (z − a)``."""
    return np.array([[a]]), np.array([[b]]), np.array([[-k]])


def test_disk_margins_are_guaranteed_and_within_the_classical_ones() -> None:
    a, b, k, Ts = 0.9, 0.5, 0.6, 1e-3
    A_o, B_o, C_o = _scalar_loop(a, b, k)
    margin = disk_margins(A_o, B_o, C_o, Ts)["multiloop"]
    low, high = margin.gain_margin
    # classical margins of the scalar loop: the pole a − g k b leaves the unit circle
    g_up, g_down = (1 + a) / (k * b), (a - 1) / (k * b)
    assert high <= g_up * (1 + 1e-9) and max(low, 0.0) >= g_down  # tight here, at Nyquist
    for g in (low * 1.0001, high * 0.9999):  # every gain inside the disk keeps it stable
        assert abs(a - g * k * b) < 1.0
    # the disk is tight: some complex factor on its boundary puts a pole on the unit circle
    z = np.exp(2j * np.pi * margin.frequency_Hz * Ts)
    loop = k * b / (z - a)
    factor = -1.0 / loop  # 1 + factor·L = 0 at that frequency
    alpha = margin.alpha
    delta = (factor - 1.0) / (factor + 1.0) * 2.0  # the disk variable: |δ| ≤ α
    assert abs(delta) == pytest.approx(alpha, rel=2e-3)
    assert DiskMargin(alpha, 1.0).phase_margin_deg == pytest.approx(
        np.degrees(2 * np.arctan(alpha / 2))
    )


def test_an_unstable_loop_has_no_margin() -> None:
    margins = disk_margins(*_scalar_loop(0.9, 0.5, 10.0), 1e-3)
    assert not margins["stable"] and margins["multiloop"].alpha == 0.0


def test_input_loop_response_matches_the_transfer_function_of_its_parts() -> None:
    """``u → w`` from the assembled state space against plant and controller composed apart."""
    rng, A, B, C_y = _system(7)
    settings = MPCSettings(Ts=0.01, Hp=6, Hc=3, output_weights=(3.0, 2.0), input_weights=0.5)
    mpc = MPC(settings, A, B, C_y[:2])
    L = steady_state_kalman_gain(A, C_y, np.full(6, 0.01), np.full(3, 0.1))
    A_o, B_o, C_o = input_loop(mpc, A, B, C_y, L)
    Kx, _ = mpc.first_move_gains
    K_d, K_z = Kx[:, :6], Kx[:, 6:]
    G = K_d + K_z @ mpc.output_matrix
    for f in (0.3, 4.0, 40.0):
        z = np.exp(2j * np.pi * f * 0.01)
        y_of_u = C_y @ np.linalg.solve(z * np.eye(6) - A, B)  # plant: u → y
        # controller: y, w → x̂ (filter) → w = (w z⁻¹ − G x̂ + K_d x̂ z⁻¹): solve for w
        F = np.eye(6) - L @ C_y
        # x̂⁻ z = A x̂ + B w and x̂ = F x̂⁻ + L y  =>  x̂ = (I − F A/z)⁻¹ (F B w / z + L y)
        inv = np.linalg.inv(np.eye(6) - F @ A / z)
        hat_w, hat_y = inv @ F @ B / z, inv @ L
        # w (1 − 1/z) = (−G + K_d / z) x̂
        gain = -G + K_d / z
        w_of_y = np.linalg.solve((1 - 1 / z) * np.eye(2) - gain @ hat_w, gain @ hat_y)
        expected = w_of_y @ y_of_u
        assembled = C_o @ np.linalg.solve(z * np.eye(A_o.shape[0]) - A_o, B_o)
        np.testing.assert_allclose(assembled, expected, rtol=1e-8, atol=1e-10)
    assert scipy.linalg.norm(C_o) > 0


def test_robustness_command_reports_a_grid_and_margins() -> None:
    result = CliRunner().invoke(app, ["robustness", "paper", "--stiffness", "1.0",
                                      "--mass", "1.0,1.1", "--json"])  # fmt: skip
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    nominal = payload["spectral_radius"][0][0]
    assert nominal < 1.0 and payload["spectral_radius_perfect_state"][0][0] < 1.0
    assert payload["margins"]["stable"] and payload["margins"]["multiloop"]["alpha"] > 0
    bad = CliRunner().invoke(app, ["robustness", "paper", "--mass", "0"])
    assert bad.exit_code == 2 and "--mass" in bad.stderr
