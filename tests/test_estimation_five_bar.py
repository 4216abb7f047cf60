"""The EKF on the flexible five-bar: its estimate converges from a wrong initial state."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.errors import SimulationError
from flexlink.estimation import EKFSettings, EstimatorSettings, ExtendedKalmanFilter
from flexlink.simulation import PlantSimulator
from flexlink.simulation.prediction import PredictionModel
from flexlink.simulation.sensors import DEFAULT_GAUGES, Sensors, SensorSettings


def test_ekf_estimate_converges_from_a_wrong_initial_state(five_bar_model) -> None:
    model, Ts = five_bar_model, 1e-3
    q0 = np.radians([161.35, 18.65])
    tau = np.array([0.05, -0.05])
    x_true = model.state(q0)
    pred = PredictionModel(model, Ts, DEFAULT_GAUGES, DEFAULT_GAUGES)
    sensors = Sensors(model, SensorSettings(), seed=1)
    est = EstimatorSettings(initial_std_q_rad=1e-2, initial_std_q_dot_rad_s=0.1)
    x0 = model.state(q0 + np.radians([0.3, -0.2]), qd=[0.05, -0.05])  # wrong angles and speeds
    pred.linearize(x0, tau)
    ekf = ExtendedKalmanFilter(
        pred.transition,
        pred.measure,
        EKFSettings(
            est.block_vector("process", model.n_u, model.n_q),
            np.maximum(sensors.noise_variances(), 1e-18),
            est.block_vector("initial", model.n_u, model.n_q),
        ),
        x0,
    )
    plant = PlantSimulator(model)
    n_u, n_q = model.n_u, model.n_q
    angle, speed = slice(n_u, n_u + n_q), slice(2 * n_u + n_q, model.n_x)
    errors = [np.abs(x0 - x_true)[speed].max()]
    angle_errors = [np.abs(x0 - x_true)[angle].max()]
    for k in range(200):
        upd = (
            ekf.update(sensors.measure(x_true))
            if k == 0
            else ekf.step(tau, sensors.measure(x_true))
        )
        errors.append(np.abs(upd.x - x_true)[speed].max())
        angle_errors.append(np.abs(upd.x - x_true)[angle].max())
        if k % 5 == 0:
            pred.linearize(upd.x, tau)
        x_true, _, _ = plant.advance(x_true, tau, Ts)
    # the encoders measure the angles: from the first update on, the estimate is within one
    # 16-bit encoder count of the truth (it starts 55 counts off)
    count = 2 * np.pi / 2**16
    assert angle_errors[1] < count and max(angle_errors[-50:]) < count
    # the crank speeds are not measured: the filter must infer them from the encoders
    # (to the level that encoder quantisation allows: ≈ 0.01 rad/s at 1 kHz)
    assert np.mean(errors[-50:]) < 0.2 * errors[0]
    assert max(errors[-50:]) < 0.35 * errors[0]


def test_a_non_finite_estimate_stops_the_prediction_with_a_simulation_error(
    five_bar_model,
) -> None:
    model = five_bar_model
    pred = PredictionModel(model, 1e-3, DEFAULT_GAUGES, DEFAULT_GAUGES)
    x = model.state(np.radians([161.35, 18.65]))
    pred.linearize(x, np.zeros(2))
    assert np.all(np.isfinite(pred.transition(x, np.zeros(2))[0]))
    x[0] = np.nan
    with pytest.raises(SimulationError, match="not finite"):
        pred.transition(x, np.zeros(2))
