"""The low-pass filter between the MPC and the motors, and the model augmented with it."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.control.input_filter import InputFilter
from flexlink.errors import ConfigurationError, ParameterError
from flexlink.experiments import build_experiment, load_experiment, with_overrides
from flexlink.experiments.robustness import mismatch_grid, robustness_summary
from flexlink.simulation.integrator import advance_interval

TS = 1e-3


def _response(f: InputFilter, frequency_Hz: float) -> complex:
    """Gain of motor 1's filter at ``frequency_Hz``, from its state space."""
    z = np.exp(2j * np.pi * frequency_Hz * TS)
    n = f.n_states // f.n_inputs
    a, b, c, d = f.A[:n, :n], f.B[:n, :1], f.C[:1, :n], f.D[:1, :1]
    return complex((c @ np.linalg.solve(z * np.eye(n) - a, b) + d)[0, 0])


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_a_butterworth_low_pass_passes_steady_torque_and_halves_power_at_the_cutoff(order):
    f = InputFilter(50.0, order, TS, 2)
    assert abs(_response(f, 0.0)) == pytest.approx(1.0, rel=1e-12)
    assert abs(_response(f, 50.0)) == pytest.approx(1 / np.sqrt(2), rel=1e-9)
    # Butterworth: |H|² = 1 / (1 + (f / fc)^(2 n)) in prewarped frequency
    warp = np.tan(np.pi * 150.0 * TS) / np.tan(np.pi * 50.0 * TS)
    assert abs(_response(f, 150.0)) == pytest.approx((1 + warp ** (2 * order)) ** -0.5, rel=1e-9)
    # held at a torque, it stays there; a step settles to it
    f.reset(np.array([0.3, -0.2]))
    assert f.step(np.array([0.3, -0.2]))[0] == pytest.approx([0.3, -0.2], abs=1e-12)
    f.reset(np.zeros(2))
    for _ in range(400):
        w = f.step(np.array([1.0, 2.0]))
    assert w.shape == (1, 2)
    assert w[0] == pytest.approx([1.0, 2.0], abs=1e-9)


def test_the_augmented_model_is_the_filter_then_the_model() -> None:
    rng = np.random.default_rng(0)
    A = 0.3 * rng.standard_normal((5, 5))
    B, C = rng.standard_normal((5, 2)), rng.standard_normal((3, 5))
    f = InputFilter(80.0, 2, TS, 2)
    A_a, B_a, C_a = f.augment(A, B, C)
    x, xa = np.zeros(5), np.zeros(5 + f.n_states)
    for v in rng.standard_normal((30, 2)):
        x = A @ x + B @ f.step(v)[0]
        xa = A_a @ xa + B_a @ v
        np.testing.assert_allclose(C_a @ xa, C @ x, atol=1e-12)


def test_the_drive_s_smoothing_composes_its_sub_steps() -> None:
    """With smoothing the torque changes ``substeps`` times per sample; the augmented model over
    a sample is the filter, then ``substeps`` steps of smoothing and plant composed."""
    rng = np.random.default_rng(1)
    n_sub = 10
    A = np.eye(5) + 0.03 * rng.standard_normal((5, 5))  # the plant over one sub-interval
    B, C = 0.1 * rng.standard_normal((5, 2)), rng.standard_normal((3, 5))
    f = InputFilter(40.0, 2, TS, 2, smoothing_Hz=300.0, substeps=n_sub)
    A_a, B_a, C_a = f.augment(A, B, C)
    x, xa = np.zeros(5), np.zeros(5 + f.n_states)
    for v in rng.standard_normal((20, 2)):
        torques = f.step(v)
        assert torques.shape == (n_sub, 2)
        for w in torques:
            x = A @ x + B @ w
        xa = A_a @ xa + B_a @ v
        np.testing.assert_allclose(C_a @ xa, C @ x, atol=1e-11)
    # the smoothing low-pass: unit gain at rest, half the power at its cut-off at its own rate
    a_s, b_s, c_s, d_s = f.smoothing  # motor 1's second-order block comes first
    a, b, c, d = a_s[:2, :2], b_s[:2, :1], c_s[:1, :2], d_s[:1, :1]
    z = np.exp(2j * np.pi * np.array([0.0, 300.0]) * TS / n_sub)
    gains = [abs((c @ np.linalg.solve(zz * np.eye(2) - a, b) + d)[0, 0]) for zz in z]
    assert gains == pytest.approx([1.0, 1 / np.sqrt(2)], rel=1e-9)
    # at rest it holds the torque
    f.reset(np.array([0.3, -0.2]))
    np.testing.assert_allclose(f.step(np.array([0.3, -0.2])), [[0.3, -0.2]] * n_sub, atol=1e-12)
    for field, kwargs in (("input_smoothing_substeps", {"smoothing_Hz": 300.0, "substeps": 1}),
                          ("input_smoothing_Hz", {"smoothing_Hz": 6000.0})):  # fmt: skip
        with pytest.raises(ConfigurationError, match=field):
            InputFilter(40.0, 2, TS, 2, **kwargs)


def test_the_ekf_prediction_follows_the_torque_within_the_sample() -> None:
    """``PredictionModel.transition`` with one torque per sub-interval: what the sub-intervals
    add to the mean torque's prediction is what integrating them one by one adds."""
    exp = build_experiment(
        with_overrides(load_experiment("robust"), {"controller.input_smoothing_Hz": 2000.0})
    )
    pred, model = exp.prediction_model(), exp.prediction
    x = model.state(exp.trajectory.sample(0.4).q)
    w0 = np.array([0.2, -0.1])
    x, _, _ = advance_interval(x, w0, 1e-5, 2000, model.data, False, False)  # moving, bent
    pred.linearize(x, w0)
    torques = w0 + np.outer(np.linspace(-1.0, 1.0, 10), [0.05, 0.03])  # a ramp within Ts

    def fine(rows: np.ndarray) -> np.ndarray:
        out = x.copy()
        for row in rows:
            out, _, _ = advance_interval(out, row, 1e-6, 100, model.data, False, False)
        return out

    mean = np.tile(torques.mean(axis=0), (10, 1))
    added = fine(torques) - fine(mean)
    predicted = pred.transition(x, torques)[0] - pred.transition(x, mean[0])[0]
    positions = slice(0, model.n_u + model.n_q)
    assert np.abs(added[positions]).max() > 1e-5  # the ramp matters
    np.testing.assert_allclose(predicted[positions], added[positions],
                               atol=0.01 * np.abs(added[positions]).max())  # fmt: skip
    with pytest.raises(ParameterError, match="sub-interval"):
        pred.transition(x, torques[:4])


def test_smoothing_in_the_drive_holds_the_undamped_rig() -> None:
    """Torque steps once a sample drive the undamped 3042 Hz crank mode, which the 1 kHz sampling
    aliases to 42 Hz, into the loop; smoothed in the drive they leave it alone."""
    undamped = {"plant.rayleigh_alpha_factor": [0.0], "plant.rayleigh_beta_factor": [0.0]}
    smoothed = load_experiment("robust")
    assert smoothed.controller.input_smoothing_Hz == 2000.0
    held = with_overrides(smoothed, {"controller.input_smoothing_Hz": False})
    built = [build_experiment(c) for c in (held, smoothed)]
    assert mismatch_grid(built[0], undamped)["spectral_radius"][0][0] > 1.002
    assert mismatch_grid(built[1], undamped)["spectral_radius"][0][0] < 1.0002


@pytest.mark.parametrize(
    ("args", "field"),
    [
        ((500.0, 2), "input_filter_Hz"),
        ((0.0, 2), "input_filter_Hz"),
        ((50.0, 0), "input_filter_order"),
        ((50.0, 5), "input_filter_order"),
    ],
)
def test_bad_filters_name_the_setting(args, field) -> None:
    with pytest.raises(ConfigurationError, match=field):
        InputFilter(args[0], args[1], TS, 2)


def test_an_order_without_a_filter_is_rejected() -> None:
    paper = load_experiment("paper")
    with pytest.raises(ConfigurationError, match="input_filter_order has no effect"):
        with_overrides(paper, {"controller.input_filter_order": 3})
    with pytest.raises(ConfigurationError, match="input_smoothing_Hz has no effect"):
        with_overrides(paper, {"controller.input_smoothing_Hz": 2000.0})
    with pytest.raises(ConfigurationError, match="input_filter_Hz"):
        with_overrides(paper, {"controller.input_filter_Hz": -5.0})


def test_the_robustness_summary_closes_the_loop_through_the_filter() -> None:
    paper = load_experiment("paper")
    filtered = with_overrides(paper, {"controller.input_filter_Hz": 50.0})
    plain, through = (robustness_summary(build_experiment(c)) for c in (paper, filtered))
    nominal = (2, 2)  # E × 1, mass × 1
    assert through["spectral_radius"][nominal[0]][nominal[1]] < 1.0
    assert through["margins"]["stable"]
    # the filter removes the loop gain at the higher modes: fewer plants of the grid are lost
    lost = [int((np.array(g["spectral_radius"]) >= 1.0).sum()) for g in (plain, through)]
    assert lost[1] < lost[0]
