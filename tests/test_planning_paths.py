"""Paths, via-points and inverse kinematics along the path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink.errors import FlexlinkError, KinematicsError, PlanningError
from flexlink.mechanisms import inverse_kinematics
from flexlink.planning import (
    Circle,
    Polyline,
    Segment,
    default_linkage,
    paper_circle,
    via_parameters,
    via_points,
)


def test_paper_circle_geometry() -> None:
    c = paper_circle()
    assert c.center_m == (0.150, 0.510) and c.radius_m == 0.10
    assert np.allclose(c.point(0.0), [0.25, 0.51], atol=1e-15)
    assert np.allclose(c.point(0.25), [0.15, 0.61], atol=1e-15)  # CCW from θ = 0
    assert np.allclose(c.point(1.0), c.point(0.0), atol=1e-15)
    assert c.length_m == pytest.approx(2 * math.pi * 0.1)
    s = np.linspace(0.0, 1.0, 50)
    assert np.max(c.distance(c.point(s))) < 1e-15
    assert c.distance(np.array([[0.15, 0.51]]))[0] == pytest.approx(0.1)


def test_arc_direction_and_distance() -> None:
    arc = Circle(center_m=(0.0, 0.0), radius_m=1.0, start_angle_rad=0.0, direction=-1,
                 sweep_rad=math.pi / 2)  # fmt: skip
    assert np.allclose(arc.point(1.0), [0.0, -1.0], atol=1e-15)
    # (0, 1) is not on the clockwise quarter: its distance is to the nearer end (1, 0).
    assert arc.distance(np.array([[0.0, 1.0]]))[0] == pytest.approx(math.sqrt(2.0))
    assert arc.distance(np.array([[0.0, -2.0]]))[0] == pytest.approx(1.0)


def test_segment_and_polyline() -> None:
    seg = Segment((0.1, 0.5), (0.2, 0.5))
    assert np.allclose(seg.point(0.5), [0.15, 0.5])
    assert seg.distance(np.array([[0.3, 0.5]]))[0] == pytest.approx(0.1)
    poly = Polyline(((0.1, 0.5), (0.2, 0.5), (0.2, 0.6)))
    assert poly.length_m == pytest.approx(0.2)
    assert np.allclose(poly.corners(), [0.0, 0.5, 1.0])
    assert np.allclose(poly.point(0.75), [0.2, 0.55])
    assert poly.distance(np.array([[0.25, 0.55]]))[0] == pytest.approx(0.05)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: Circle(radius_m=0.0), "radius_m must be > 0"),
        (lambda: Circle(direction=2), "direction"),
        (lambda: Circle(sweep_rad=7.0), "sweep_rad"),
        (lambda: Segment((0.1, 0.5), (0.1, 0.5)), "distinct"),
        (lambda: Polyline(((0.1, 0.5),)), "at least two"),
        (lambda: Polyline(((0.1, 0.5), (0.1, 0.5), (0.2, 0.5))), "repeats"),
    ],
)
def test_bad_paths_raise_planning_error(make, match: str) -> None:
    with pytest.raises(PlanningError, match=match):
        make()


def test_via_parameters_include_corners_and_cluster_at_ends() -> None:
    s = via_parameters(paper_circle(), 31)
    assert s.size == 31 and s[0] == 0.0 and s[-1] == 1.0
    assert np.all(np.diff(s) > 0)
    assert np.diff(s)[0] < np.diff(s)[15]  # denser near the ends
    uniform = via_parameters(paper_circle(), 11, end_clustering=0.0)
    assert np.allclose(uniform, np.linspace(0, 1, 11))
    poly = Polyline(((0.1, 0.5), (0.2, 0.5), (0.2, 0.7)))
    sp = via_parameters(poly, 7)
    assert np.any(np.isclose(sp, poly.corners()[1]))
    with pytest.raises(PlanningError, match="n_via must be an integer >= 2"):
        via_parameters(paper_circle(), 1)
    with pytest.raises(PlanningError, match="too few"):
        via_parameters(Polyline(((0.1, 0.5), (0.2, 0.5), (0.2, 0.6), (0.1, 0.6))), 3)


def test_ik_fk_round_trip_along_the_path() -> None:
    link = default_linkage()
    path = paper_circle()
    for p in path.point(np.linspace(0.0, 1.0, 97)):
        q = inverse_kinematics(link, p)
        assert np.linalg.norm(link.end_effector(q) - p) < 1e-12
    via = via_points(path, link, 31)
    fk = np.array([link.end_effector(q) for q in via.q_rad])
    assert np.max(np.linalg.norm(fk - via.points_m, axis=1)) < 1e-12
    # Paper's configuration at the circle's centre-height start: cranks outward.
    q_mid = inverse_kinematics(link, [0.15, 0.51])
    assert np.degrees(q_mid) == pytest.approx([161.35, 18.65], abs=0.01)
    # Continuous (unwrapped) along a closed path: the last via-point equals the first.
    assert np.allclose(via.q_rad[0], via.q_rad[-1], atol=1e-12)


def test_path_outside_workspace_names_point_and_distance() -> None:
    big = Circle(center_m=(0.15, 0.51), radius_m=0.5)
    with pytest.raises(KinematicsError) as info:
        via_points(big, default_linkage(), 11)
    msg = str(info.value)
    assert "via-point" in msg and "outside the workspace" in msg and "off by" in msg
    assert isinstance(info.value, FlexlinkError)


def test_workspace_exit_between_via_points_is_caught() -> None:
    # With two via-points only the ends are IK points; the segment's middle is out of reach
    # (it passes 0.18 m from the pivots, closer than |L2 - L1| = 0.3 m).
    seg = Segment((-0.35, 0.1), (0.65, 0.1))
    link = default_linkage()
    for p in seg.point(np.array([0.0, 1.0])):
        inverse_kinematics(link, p)  # both ends reachable
    with pytest.raises(KinematicsError, match="between via-points"):
        via_points(seg, link, 2)


def test_near_singular_path_reports_measure_and_threshold() -> None:
    # C almost 0.9 m from A: leg 1 (0.3 + 0.6 m) is nearly stretched out.
    d = 0.8999  # elbow |sin| ≈ 0.032 < 0.05
    p = np.array([d * math.cos(math.radians(80)), d * math.sin(math.radians(80))])
    seg = Segment((0.15, 0.6), (float(p[0]), float(p[1])))
    with pytest.raises(KinematicsError) as info:
        via_points(seg, default_linkage(), 5)
    msg = str(info.value)
    assert "singular" in msg and "must be >= 0.05" in msg
