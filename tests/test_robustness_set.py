"""The shipped robustness set R: every group of the rig's mismatches, and reachable tasks."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.errors import KinematicsError
from flexlink.experiments import build_experiment, with_overrides
from flexlink.mechanisms import inverse_kinematics
from flexlink.planning import Circle, Segment
from flexlink.studies import load_sweep


@pytest.fixture(scope="module")
def robustness_set():
    return load_sweep("robustness-set")


def _cases(spec) -> dict[str, dict]:
    cases = {}
    for run in spec.runs:
        cases[run.case] = {k: v for k, v in run.overrides.items() if k != "seed"}
    return cases


def test_it_holds_every_group_one_at_a_time_and_the_corners(robustness_set) -> None:
    spec = robustness_set
    cases = _cases(spec)
    assert cases["nominal"] == {}
    assert spec.settings.replicates == 3
    assert len(spec.runs) == 3 * len(cases)
    corners = {(c.get("plant.stiffness_factor", 1.0), c.get("plant.mass_factor", 1.0))
               for c in cases.values()
               if set(c) <= {"plant.stiffness_factor", "plant.mass_factor"}}  # fmt: skip
    factors = (0.8, 0.9, 1.0, 1.1, 1.2)
    assert corners == {(e, m) for e in factors for m in factors}

    def values(key: str) -> set:
        return {c[key] for c in cases.values() if set(c) == {key}}

    assert values("plant.payload_kg") == {0.02, 0.05}
    assert values("sensors.gauge_noise_m") == {0.5e-6, 3e-6, 5e-6}
    assert values("sensors.encoder_counts") == {2**14}
    damping = {c["plant.rayleigh_beta_factor"] for c in cases.values()
               if set(c) == {"plant.rayleigh_alpha_factor", "plant.rayleigh_beta_factor"}
               and c["plant.rayleigh_alpha_factor"] == c["plant.rayleigh_beta_factor"]}  # fmt: skip
    assert damping == {0.0, 0.5, 2.0}
    base = spec.base  # the nominal values the groups vary around
    assert base.sensors.gauge_noise_m == 1e-6 and base.sensors.encoder_counts == 2**16
    assert base.plant.payload_kg == 0.0 and base.plant.rayleigh_beta_factor == 1.0


def test_the_fast_circle_takes_0_6_s(robustness_set) -> None:
    overrides = _cases(robustness_set)["circle-0.6s"]
    plan = build_experiment(with_overrides(robustness_set.base, overrides)).trajectory
    assert plan.duration_s == pytest.approx(0.6, abs=0.03)


def _clear_of_the_boundary(linkage, point: np.ndarray, margin_m: float) -> bool:
    """Every point within ``margin_m`` of ``point`` is reachable in the working mode and not
    near a singularity (the inverse kinematics' own checks)."""
    for radius in np.linspace(0.0, margin_m, 5):
        for angle in np.linspace(0.0, 2 * np.pi, 16, endpoint=False):
            try:
                inverse_kinematics(linkage, point + radius * np.array([np.cos(angle),
                                                                       np.sin(angle)]))  # fmt: skip
            except KinematicsError:
                return False
    return True


def test_every_task_stays_10_mm_inside_the_workspace(robustness_set) -> None:
    linkage = build_experiment(robustness_set.base).plant.linkage
    tasks = {name: c for name, c in _cases(robustness_set).items()
             if any(k.startswith("trajectory.") for k in c)}  # fmt: skip
    assert len(tasks) >= 8  # the fast circle, four circles and three lines
    for name, c in tasks.items():
        t = with_overrides(robustness_set.base, c).trajectory
        path = (Circle(tuple(t.center_m), t.radius_m) if t.path == "circle"
                else Segment(tuple(t.points_m[0]), tuple(t.points_m[1])))  # fmt: skip
        points = path.point(np.linspace(0.0, 1.0, 41))
        assert all(_clear_of_the_boundary(linkage, p, 0.010) for p in points), name
    # the check can fail: above the base the workspace ends at y = 0.887 m (|AC| = 0.9 m)
    assert _clear_of_the_boundary(linkage, np.array([0.15, 0.86]), 0.010)
    assert not _clear_of_the_boundary(linkage, np.array([0.15, 0.88]), 0.010)


# Cases of R that the shipped robust tuning holds within the bounds of the robustness goal, one
# seed each, whole runs: the paper's tuning diverges on the undamped rig and with 3 µm gauge
# noise, the low-pass without the Riccati terminal cost oscillated at 6° on the stiff, light
# corner, without the inertia adaptation the soft, heavy corner's end-effector left 1.5 mm, and
# with a tenth of the bending compensation instead of half the 0.6 s circle's left it (2.3 mm).
HELD_BY_ROBUST = ("E1.2-mass0.8", "E0.8-mass1.2", "damping-x0", "gauge-noise-3um", "circle-0.6s")


@pytest.mark.parametrize("case", HELD_BY_ROBUST)
def test_the_robust_tuning_holds_a_subset_of_r(robustness_set, case: str) -> None:
    from flexlink import Experiment

    overrides = next(r.overrides for r in robustness_set.runs if r.case == case)
    metrics = Experiment.load("robust", overrides).run().metrics
    assert metrics["status"] == "complete", metrics["message"]
    # robust's bound: the cranks against the reference they are given (the plan shifted by half
    # the predicted bending); against the plan itself the 0.6 s circle is 0.27° away on purpose
    assert max(metrics["joint_tracking_error_max_deg"]) <= 0.12
    assert metrics["health"] == "healthy", metrics["health_reasons"]
    assert metrics["cartesian_error_max_mm"] <= 1.5
    assert metrics["residual_vibration_mm"] <= 0.15
