"""The rig's inertia error, fitted from the motor torques, and the plan's flexible torque."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink import Experiment
from flexlink.control.inertia_adaptation import DEAD_ZONE, PRIOR_WEIGHT, InertiaAdaptation
from flexlink.errors import ParameterError
from flexlink.planning.bending_compensation import BendingCompensation
from flexlink.planning.planned_motion import PlannedMotion

TS = 1e-3


def _fraction(applied: np.ndarray, planned: np.ndarray) -> np.ndarray:
    """Least squares of ``applied − planned ≈ θ planned`` per motor, over the whole record."""
    return ((applied - planned) * planned).sum(axis=0) / (planned * planned).sum(axis=0)


def test_the_fit_is_the_weighted_least_squares_of_a_heavier_rig() -> None:
    """A rig needing 20 % more torque, with vibration in the torque: the estimate is the
    least-squares fit, forgetting in proportion to the excitation, with its prior, written out
    here."""
    t = np.arange(0.0, 1.5, TS)
    planned = np.column_stack((0.5 * np.sin(2 * np.pi * t), 0.3 * np.cos(2 * np.pi * 0.7 * t)))
    applied = 1.2 * planned + 0.02 * np.sin(2 * np.pi * 40.0 * t)[:, None]
    memory = 0.3
    fit = InertiaAdaptation(planned, TS, memory)
    for k in range(t.size):
        fit.update(k, applied[k])
    moving = np.any(planned != planned[-1], axis=1)  # the last row holds past the plan
    square = (planned[moving] ** 2).mean(axis=0)
    forget = np.exp(-(planned**2) / (square * memory / TS))  # in proportion to the excitation
    weights = np.ones_like(planned)
    weights[:-1] = np.cumprod(forget[::-1], axis=0)[::-1][1:]
    prior = PRIOR_WEIGHT * square * memory / TS
    expected = (weights * planned * (applied - planned)).sum(0) / (
        (weights * planned**2).sum(0) + prior
    )
    np.testing.assert_allclose(fit.theta, expected, rtol=1e-9)
    assert np.all((fit.theta > 0.16) & (fit.theta < 0.2))  # the prior shrinks it a little
    k = t.size // 2  # the plan's torque at the sub-intervals' midpoints
    halfway = (planned[k] + 0.5 * (planned[k + 1] - planned[k]))[None, :]
    np.testing.assert_allclose(fit.correction(k), (fit.theta - DEAD_ZONE) * halfway, rtol=1e-12)
    ten = fit.correction(k, 10)
    assert ten.shape == (10, 2)
    np.testing.assert_allclose(ten.mean(axis=0), fit.correction(k)[0], rtol=1e-12)


def test_at_rest_the_estimate_holds_and_a_small_one_adds_nothing() -> None:
    planned = np.zeros((200, 2))
    planned[:100, 0] = 0.4 * np.sin(np.linspace(0.0, np.pi, 100))
    fit = InertiaAdaptation(planned, TS, 0.3)
    for k in range(100):
        fit.update(k, 1.01 * planned[k])  # 1 %: within the dead zone
    theta = fit.theta.copy()
    assert 0.0 < theta[0] < DEAD_ZONE and theta[1] == 0.0
    assert np.all(fit.correction(50) == 0.0)
    for k in range(100, 200):  # the plan at rest: torque noise says nothing about inertia
        fit.update(k, np.array([0.01, -0.01]))
    np.testing.assert_array_equal(fit.theta, theta)


def test_the_memory_must_be_positive() -> None:
    with pytest.raises(ParameterError, match="memory_s"):
        InertiaAdaptation(np.ones((3, 2)), TS, 0.0)


@pytest.fixture(scope="module")
def robust() -> Experiment:
    return Experiment.load("robust")


def test_on_the_drawings_rig_the_loop_applies_the_flexible_torque(robust) -> None:
    """The closed loop on the model's own rig (the plant simulated, an independent oracle of
    what the motors must give): the rigid computed torque is 1.5 % short of it, correlated
    with the motion, the torque with the bending's inertia is not; with half the bending
    compensated, that torque without the reference's crank shift is off by 0.7 %, with it not."""
    loop = robust.loop
    plan = PlannedMotion(robust.prediction, robust.trajectory, TS)
    shift = BendingCompensation(
        robust.prediction, robust.trajectory, TS, loop.penalised_outputs,
        loop.elastic_output_unit_m, loop.bending_compensation, True, plan,
    ).shift_torque()  # fmt: skip
    tau = robust.run().record.tau
    inside = slice(20, int(robust.trajectory.duration_s / TS) - 20)
    flexible = (plan.flexible_torque() + shift)[inside]
    rigid = (plan.torque + shift)[inside]
    applied = tau[inside]
    assert np.all(np.abs(_fraction(applied, flexible)) < 0.004)
    assert np.all(_fraction(applied, rigid) > 0.01)
    assert np.all(np.std(applied - flexible, 0) < 0.8 * np.std(applied - rigid, 0))
    assert np.all(np.abs(_fraction(applied, plan.flexible_torque()[inside])) > 0.005)


def test_the_adaptation_finds_a_heavier_rig_and_tracks_it_better(robust) -> None:
    """Links 20 % heavier: the estimate approaches the fraction the heavy model's own flexible
    torque exceeds the nominal one by, and the joints lag the plan far less."""
    heavy = {"plant.mass_factor": 1.2}
    rig = Experiment.load("robust", heavy)
    needed = PlannedMotion(rig.plant, rig.trajectory, TS).flexible_torque()
    nominal = PlannedMotion(robust.prediction, robust.trajectory, TS).flexible_torque()
    truth = _fraction(needed, nominal)
    assert np.all((truth > 0.19) & (truth < 0.22))  # the links' 20 %, and their larger bending
    adapted = rig.run(duration=0.7)  # robust adapts: its memory is 0.3 s
    plain = Experiment.load("robust", {**heavy, "controller.inertia_adaptation_s": False}).run(
        duration=0.7
    )
    theta = adapted.record.inertia_error[-1]
    assert np.all((theta > 0.75 * truth) & (theta < 1.1 * truth)), (theta, truth)
    # against the reference the cranks are given (robust shifts the plan by half the bending)
    assert max(adapted.metrics["joint_tracking_error_max_deg"]) < 0.7 * max(
        plain.metrics["joint_tracking_error_max_deg"]
    )
    assert "inertia_error" in adapted.dataset
