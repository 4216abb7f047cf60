"""The low-pass filter between the MPC and the motors, and the model augmented with it."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.control.input_filter import InputFilter
from flexlink.errors import ConfigurationError
from flexlink.experiments import load_experiment, with_overrides
from flexlink.experiments.robustness import robustness_summary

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
    assert f.step(np.array([0.3, -0.2])) == pytest.approx([0.3, -0.2], abs=1e-12)
    f.reset(np.zeros(2))
    for _ in range(400):
        w = f.step(np.array([1.0, 2.0]))
    assert w == pytest.approx([1.0, 2.0], abs=1e-9)


def test_the_augmented_model_is_the_filter_then_the_model() -> None:
    rng = np.random.default_rng(0)
    A = 0.3 * rng.standard_normal((5, 5))
    B, C = rng.standard_normal((5, 2)), rng.standard_normal((3, 5))
    f = InputFilter(80.0, 2, TS, 2)
    A_a, B_a, C_a = f.augment(A, B, C)
    x, xa = np.zeros(5), np.zeros(5 + f.n_states)
    for v in rng.standard_normal((30, 2)):
        x = A @ x + B @ f.step(v)
        xa = A_a @ xa + B_a @ v
        np.testing.assert_allclose(C_a @ xa, C @ x, atol=1e-12)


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
    with pytest.raises(ConfigurationError, match="input_filter_Hz"):
        with_overrides(paper, {"controller.input_filter_Hz": -5.0})


def test_the_robustness_summary_closes_the_loop_through_the_filter() -> None:
    paper = load_experiment("paper")
    filtered = with_overrides(paper, {"controller.input_filter_Hz": 50.0})
    plain, through = robustness_summary(paper), robustness_summary(filtered)
    nominal = (2, 2)  # E × 1, mass × 1
    assert through["spectral_radius"][nominal[0]][nominal[1]] < 1.0
    assert through["margins"]["stable"]
    # the filter removes the loop gain at the higher modes: fewer plants of the grid are lost
    lost = [int((np.array(g["spectral_radius"]) >= 1.0).sum()) for g in (plain, through)]
    assert lost[1] < lost[0]
