"""The time-jerk planner: exact jerk integral, bounds, end conditions, trade-off, errors.

Oracles are independent of the planner's own code: dense sampling of the trajectory, adaptive
quadrature (scipy.integrate.quad), central finite differences, and the velocity-limited minimum
time ``∫ max_j |dq_j/ds| / v_j ds`` of the path.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.integrate import quad

from flexlink.errors import PlanningError
from flexlink.mechanisms import inverse_kinematics
from flexlink.planning import (
    KinematicBounds,
    PlannerSettings,
    default_linkage,
    interpolating_spline,
    jerk_integral,
    jerk_integral_gradient,
    optimise_intervals,
    paper_circle,
    peak_abs,
    plan,
)


@pytest.fixture(scope="module")
def default_plan():
    return plan()


@pytest.fixture(scope="module")
def bounded_plan():
    # k_T / k_J raised 1000-fold: the default bounds become active.
    return plan(settings=PlannerSettings(k_time=1e3))


def _random_spline(degree: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    h = rng.uniform(0.5, 1.5, 9)
    t = np.r_[0.0, np.cumsum(h)]
    q = np.cumsum(rng.normal(size=(10, 2)), axis=0)
    return interpolating_spline(t, q, degree), t, q


@pytest.mark.parametrize("degree", [3, 5])
def test_jerk_integral_equals_quadrature(degree: int) -> None:
    s, t, _ = _random_spline(degree)
    ref = sum(
        quad(lambda x, j=j: float(s(x, 3)[j]) ** 2, a, b, epsabs=0, epsrel=1e-12)[0]
        for a, b in itertools.pairwise(t)
        for j in range(2)
    )
    assert jerk_integral(s) == pytest.approx(ref, rel=1e-10)


def test_jerk_integral_of_plan_equals_quadrature(default_plan) -> None:
    tr = default_plan
    b = tr.via_times_s
    ref = sum(
        quad(lambda x: float(np.sum(tr.sample(x).qddd ** 2)), lo, hi, epsabs=0, epsrel=1e-11)[0]
        for lo, hi in itertools.pairwise(b)
    )
    assert tr.info.jerk_term == pytest.approx(tr.info.k_jerk * ref, rel=1e-9)
    assert tr.info.time_term == pytest.approx(tr.info.k_time * 2 * tr.duration_s, rel=1e-12)


def test_jerk_integral_gradient_matches_finite_differences() -> None:
    s, t, q = _random_spline(5)
    h = np.diff(t)
    g = jerk_integral_gradient(s)
    fd = np.empty_like(h)
    for i in range(h.size):
        e = np.zeros_like(h)
        e[i] = 1e-6
        jp = jerk_integral(interpolating_spline(np.r_[0, np.cumsum(h + e)], q))
        jm = jerk_integral(interpolating_spline(np.r_[0, np.cumsum(h - e)], q))
        fd[i] = (jp - jm) / 2e-6
    assert np.allclose(g, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())


@pytest.mark.parametrize("degree", [3, 5])
def test_exact_peaks_bound_dense_samples(degree: int) -> None:
    s, t, _ = _random_spline(degree)
    tt = np.linspace(t[0], t[-1], 200001)
    for order in (1, 2, 3):
        dense = np.abs(s(tt, order)).max(axis=0)
        exact = peak_abs(s, order)
        assert np.all(exact >= dense * (1 - 1e-12))
        assert np.allclose(exact, dense, rtol=1e-3)


def _dense_peaks(tr, n: int = 40001) -> np.ndarray:
    smp = tr.sample(np.linspace(0.0, tr.duration_s, n))
    return np.array([np.abs(x).max(axis=0) for x in (smp.qd, smp.qdd, smp.qddd)])


def test_default_circle_is_about_one_second_and_within_bounds(default_plan) -> None:
    tr = default_plan
    assert 0.8 < tr.duration_s < 1.2
    assert tr.info.constraints_satisfied and tr.info.phase == "unconstrained"
    dense = _dense_peaks(tr)
    assert np.all(dense <= tr.info.bounds)
    assert np.allclose(dense, tr.info.peaks, rtol=2e-3)


def test_active_bounds_are_met_checked_independently(bounded_plan) -> None:
    tr = bounded_plan
    assert tr.info.phase == "constrained" and tr.info.constraints_satisfied
    bounds = KinematicBounds().as_array(2)
    dense = _dense_peaks(tr)
    assert np.all(dense <= bounds * (1 + 1e-9))
    # At least one bound is active (within 0.5 %): the planner is not needlessly slow.
    assert np.max(dense / bounds) > 0.995


@pytest.mark.parametrize("which", ["default_plan", "bounded_plan"])
def test_end_conditions_and_via_points(which: str, request) -> None:
    tr = request.getfixturevalue(which)
    for t in (0.0, tr.duration_s):
        smp = tr.sample(t)
        assert np.allclose(smp.qd, 0.0, atol=1e-10)
        assert np.allclose(smp.qdd, 0.0, atol=1e-8)
    assert np.allclose(tr.sample(tr.via_times_s).q, tr.via.q_rad, atol=1e-12)


def test_trade_off_time_against_jerk() -> None:
    plans = [plan(settings=PlannerSettings(k_time=k)) for k in (0.3, 1.0, 3.0)]
    durations = [p.duration_s for p in plans]
    jerks = [p.info.peaks[2].max() for p in plans]
    assert durations[0] > durations[1] > durations[2]
    assert jerks[0] < jerks[1] < jerks[2]
    # Without active bounds the optimal shape does not depend on the weights, so the duration
    # scales exactly as (k_J / k_T)^(1/6).
    assert durations[2] / durations[1] == pytest.approx(3.0 ** (-1 / 6), rel=1e-3)


def test_duration_approaches_velocity_limited_minimum() -> None:
    v = 2.5
    link, path = default_linkage(), paper_circle()
    s = np.linspace(0.0, 1.0, 401)
    q = np.unwrap(np.array([inverse_kinematics(link, p) for p in path.point(s)]), axis=0)
    t_min = np.trapezoid(np.abs(np.gradient(q, s, axis=0)).max(axis=1) / v, s)
    bounds = KinematicBounds(v, 1e6, 1e9)  # only the velocity bound matters
    durations = [
        plan(settings=PlannerSettings(n_via=21, k_time=k, bounds=bounds)).duration_s
        for k in (1e2, 1e4)
    ]
    assert durations[0] > durations[1] >= t_min * (1 - 2e-3)
    assert durations[1] < 1.06 * t_min


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan")])
def test_non_positive_bounds_are_rejected(value: float) -> None:
    with pytest.raises(PlanningError, match=r"bounds\.velocity_rad_s"):
        KinematicBounds(velocity_rad_s=value)
    with pytest.raises(PlanningError, match=r"bounds\.jerk_rad_s3"):
        KinematicBounds(jerk_rad_s3=(1.0, value))


def test_bad_settings_are_rejected() -> None:
    with pytest.raises(PlanningError, match="n_via must be an integer >= 2"):
        PlannerSettings(n_via=1)
    with pytest.raises(PlanningError, match="k_time must be > 0"):
        PlannerSettings(k_time=0.0)
    with pytest.raises(PlanningError, match="primitive must be one of"):
        PlannerSettings(primitive="septic")
    with pytest.raises(PlanningError, match="working mode"):
        PlannerSettings(mode="up-down")
    with pytest.raises(PlanningError, match="at least two via-points"):
        optimise_intervals(np.zeros((1, 2)))
    with pytest.raises(PlanningError, match="1 or 2 values"):
        optimise_intervals(np.eye(2), bounds=KinematicBounds(velocity_rad_s=(1.0, 2.0, 3.0)))


def test_non_convergence_reports_the_optimiser_message() -> None:
    with pytest.raises(PlanningError) as info:
        plan(settings=PlannerSettings(max_iterations=2))
    msg = str(info.value)
    assert "did not converge" in msg and "Iteration limit" in msg
