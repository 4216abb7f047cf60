"""ERLS kinematics: round trips, derivatives against finite differences, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.errors import FlexlinkError, KinematicsError, ParameterError
from flexlink.mechanisms import (
    Linkage,
    five_bar,
    four_bar,
    inverse_kinematics,
    leg_singularity,
    single_link,
)
from flexlink.params import load_parameter_set

PAPER_CENTRE = np.array([0.150, 0.510])


@pytest.fixture(scope="module")
def linkage() -> Linkage:
    return Linkage(five_bar())


def test_default_working_mode_matches_the_paper_figure(linkage: Linkage) -> None:
    q = inverse_kinematics(linkage, PAPER_CENTRE)
    np.testing.assert_allclose(np.degrees(q), [161.35, 18.65], atol=0.01)
    joints = linkage.joint_positions(q)
    assert joints["B"][0] < 0.0 < 0.3 < joints["D"][0]  # elbows out
    assert joints["C"][1] > joints["B"][1]  # end-effector above the base


def test_link_lengths_hold_along_the_circle(linkage: Linkage, circle_configurations) -> None:
    mech = linkage.mechanism
    for q in circle_configurations:
        p = linkage.joint_positions(q)
        for link in mech.links:
            assert np.linalg.norm(p[link.end] - p[link.start]) == pytest.approx(link.length_m)


def test_inverse_and_forward_kinematics_round_trip(linkage: Linkage) -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        point = PAPER_CENTRE + rng.uniform(-0.12, 0.12, 2)
        q = inverse_kinematics(linkage, point)
        np.testing.assert_allclose(linkage.end_effector(q), point, atol=1e-12)


@pytest.mark.parametrize("mechanism", [five_bar, four_bar, single_link])
def test_angle_and_point_derivatives_match_finite_differences(mechanism) -> None:
    lk = Linkage(mechanism())
    q = {"five-bar": [2.8, 0.33], "four-bar": [1.0], "single-link": [0.4]}[lk.mechanism.name]
    q = np.array(q)
    ang = lk.angles(q, order=3)
    h = 1e-5
    for a in range(q.size):
        dq = np.zeros(q.size)
        dq[a] = h
        hi, lo = lk.angles(q + dq, order=3), lk.angles(q - dq, order=3)
        dphi = np.angle(np.exp(1j * (hi.phi - lo.phi))) / (2 * h)
        np.testing.assert_allclose(ang.J[:, a], dphi, atol=1e-8)
        np.testing.assert_allclose(ang.H[..., a], (hi.J - lo.J) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(ang.T[..., a], (hi.H - lo.H) / (2 * h), atol=1e-6)
        sc = lk.end_effector_sensitivity(q)
        fd = (lk.end_effector(q + dq) - lk.end_effector(q - dq)) / (2 * h)
        np.testing.assert_allclose(sc[:, a], fd, atol=1e-9)


def test_end_effector_acceleration_matches_finite_differences(linkage: Linkage) -> None:
    q0, qd, qdd, t, h = (
        np.array([2.8, 0.33]),
        np.array([1.2, -0.7]),
        np.array([3.0, 2.0]),
        0.0,
        1e-4,
    )

    def pos(t: float) -> np.ndarray:
        return linkage.end_effector(q0 + qd * t + 0.5 * qdd * t**2)

    _, vel, acc = linkage.end_effector_motion(q0, qd, qdd)
    np.testing.assert_allclose(vel, (pos(t + h) - pos(t - h)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(acc, (pos(h) - 2 * pos(0.0) + pos(-h)) / h**2, atol=1e-5)


def test_point_outside_the_workspace_is_rejected_with_the_distance(linkage: Linkage) -> None:
    with pytest.raises(KinematicsError, match=r"outside the workspace.*off by"):
        inverse_kinematics(linkage, [0.15, 2.0])


def test_singular_point_is_rejected_with_measure_and_threshold(linkage: Linkage) -> None:
    # leg 1 fully stretched: |C - A| = L1 + L2
    direction = np.array([np.cos(1.2), np.sin(1.2)])
    with pytest.raises(KinematicsError, match=r"singular.*must be >="):
        inverse_kinematics(linkage, 0.9 * direction * (1 - 1e-9))
    assert leg_singularity(linkage, inverse_kinematics(linkage, PAPER_CENTRE)).min() > 0.5


def test_configuration_where_the_loop_cannot_close() -> None:
    # a non-Grashof four-bar: at 180° the crank end is 0.6 m from D, coupler + rocker reach 0.4 m
    params = load_parameter_set("steel-four-bar").with_changes(link_lengths_m=(0.3, 0.1, 0.3))
    lk = Linkage(four_bar(params))
    lk.angles(np.radians([60.0]))
    with pytest.raises(KinematicsError, match=r"cannot close.*span 0\.6 m.*off by 0\.2"):
        lk.angles(np.radians([180.0]))


def test_ground_length_that_makes_the_chain_unassemblable() -> None:
    params = load_parameter_set("paper-5r").with_changes(ground_length_m=2.0)
    with pytest.raises(KinematicsError, match="cannot be assembled"):
        Linkage(five_bar(params))


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"link_lengths_m": (0.3, -0.6, 0.6, 0.3)}, "link_lengths_m"),
        ({"elements_per_link": 0}, "elements_per_link"),
        ({"rayleigh_alpha_per_s": float("nan")}, "rayleigh_alpha_per_s"),
    ],
)
def test_bad_parameters_name_the_field(change: dict, field: str) -> None:
    with pytest.raises(ParameterError, match=field):
        load_parameter_set("paper-5r").with_changes(**change)


def test_non_finite_configuration_is_rejected(linkage: Linkage) -> None:
    with pytest.raises(FlexlinkError, match="finite"):
        linkage.angles([np.nan, 0.3])
