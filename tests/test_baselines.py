"""The baseline controllers and the end-effector controller on the paper's task, and their parts.

Each shipped controller experiment runs the whole paper circle with noise on, on the same plant,
sensors, EKF and seed as ``robust``, and must stay within its own documented bounds (its file's
``[limits]``: healthy). The figures they were chosen with are in the README's comparison.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import flexlink
from flexlink.control.riccati import riccati_iteration
from flexlink.errors import ConfigurationError


def test_the_riccati_iteration_converges_to_the_riccati_equation() -> None:
    """Against SciPy's direct solver on a lightly damped oscillator chain with two inputs."""
    rng = np.random.default_rng(1)
    n, m = 6, 2
    A = scipy.linalg.expm(0.01 * (rng.normal(size=(n, n)) - 0.5 * np.eye(n)))
    B = 0.01 * rng.normal(size=(n, m))
    Q, R = np.diag(rng.uniform(0.1, 2.0, n)), np.diag([0.3, 0.7])
    exact = scipy.linalg.solve_discrete_are(A, B, Q, R)
    P = riccati_iteration(A, B, Q, R, Q, 200_000, tolerance=1e-14)
    np.testing.assert_allclose(P, exact, rtol=1e-8, atol=1e-10)
    assert not np.allclose(riccati_iteration(A, B, Q, R, Q, 3), exact, rtol=1e-3)


@pytest.fixture(scope="module")
def runs() -> dict[str, flexlink.RunResult]:
    names = ("robust", "cartesian", "pd-feedforward", "input-shaping", "lqg")
    runs = {name: flexlink.run(name) for name in names}
    runs["joint-space"] = flexlink.run("robust", controller__bending_compensation=0.0)
    return runs


@pytest.mark.parametrize("name", ["cartesian", "pd-feedforward", "input-shaping", "lqg"])
def test_each_controller_completes_the_paper_task_within_its_bounds(runs, name: str) -> None:
    result = runs[name]
    assert result.completed, result.record.message
    assert result.health == "healthy", result.metrics.get("health_reasons")
    assert result.experiment.config.controller.kind == ("mpc" if name == "cartesian" else name)


def test_the_end_effector_controller_beats_joint_space_mpc_on_the_end_effector(runs) -> None:
    """`cartesian` (the whole bending compensated) against the same MPC tracking the rigid plan,
    and `robust` (half of it) in between."""
    joint, cartesian = runs["joint-space"].metrics, runs["cartesian"].metrics
    half = runs["robust"].metrics
    assert cartesian["cartesian_error_max_mm"] < 0.2 * joint["cartesian_error_max_mm"]
    assert cartesian["cartesian_error_rms_mm"] < 0.2 * joint["cartesian_error_rms_mm"]
    # after the motion both leave the vibration the sensor noise excites (0.03–0.05 mm):
    # compensating the bending must not add to it materially (on the 0.6 s circle the whole
    # shift doubles it). Measured over seeds 0-4: 0.93-1.01 times joint-space tracking's, so
    # "no more than joint space" cannot hold on every seed; 10 % more would be material
    assert cartesian["residual_vibration_mm"] <= 1.1 * joint["residual_vibration_mm"]
    ends = [m["cartesian_error_max_mm"] for m in (cartesian, joint)]
    assert ends[0] < half["cartesian_error_max_mm"] < 0.6 * ends[1]
    # its reference leaves the rigid plan on purpose, to bend the end-effector onto the path,
    # by about 0.2°, and robust's by half that
    assert max(joint["reference_offset_max_deg"]) == 0.0
    offset = max(cartesian["reference_offset_max_deg"])
    assert offset > 0.1
    assert max(half["reference_offset_max_deg"]) == pytest.approx(offset / 2, rel=0.05)


def test_baselines_reject_the_keys_of_another_kind(tmp_path) -> None:
    path = tmp_path / "pd.toml"
    path.write_text('name = "x"\nbase = "pd-feedforward"\n[controller]\nHp = 30\n')
    with pytest.raises(ConfigurationError, match=r"controller\.Hp.*mpc"):
        flexlink.Experiment.load(path)
    path.write_text('name = "x"\nbase = "lqg"\n[controller]\nshaper = "zv"\n')
    with pytest.raises(ConfigurationError, match=r"controller\.shaper.*input-shaping"):
        flexlink.Experiment.load(path)


def test_the_end_effector_controller_meets_its_targets_on_a_finer_plant() -> None:
    """The plant meshed with 4 elements per link, the controller's model with 2: the bending its
    model predicts is still the plant's, to within the end-effector targets."""
    metrics = flexlink.run("cartesian", plant__elements_per_link=4).metrics
    assert metrics["cartesian_error_max_mm"] <= 0.3
    assert metrics["cartesian_error_rms_mm"] <= 0.1
    assert metrics["residual_vibration_mm"] <= 0.05
