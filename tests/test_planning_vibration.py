"""Vibration-aware planning: the residual-vibration measure against a simulated oscillator, and
the planner's redistribution of the intervals at the same duration."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from flexlink.errors import ConfigurationError, PlanningError
from flexlink.experiments import load_experiment, with_overrides
from flexlink.planning import PlannerSettings, plan
from flexlink.planning.residual_vibration import ResidualVibration
from flexlink.planning.time_jerk import optimise_intervals

MODES = ResidualVibration((15.5, 18.0), 0.01)


@pytest.fixture(scope="module")
def plans():
    base = plan()
    aware = plan(settings=PlannerSettings(vibration=MODES, k_vibration=1e6))
    return base, aware


def _ringing(spline, duration: float, f_hz: float, zeta: float, joint: int) -> float:
    """Amplitude left in ``ẍ + 2ζωẋ + ω²x = −q̈_j`` after the motion, by scipy's simulation
    of the oscillator (its free response fitted after the motion: peak of the envelope)."""
    w = 2 * np.pi * f_hz
    t = np.linspace(0.0, duration + 0.5, 60_000)
    acc = np.where(t <= duration, spline(np.minimum(t, duration), 2)[:, joint], 0.0)
    _, x, state = signal.lsim(signal.lti([-1.0], [1.0, 2 * zeta * w, w**2]), acc, t)
    after = t > duration
    wd = w * np.sqrt(1 - zeta**2)
    xs, vs = x[after], np.gradient(x, t)[after]
    amplitude = np.sqrt(xs**2 + ((vs + zeta * w * xs) / wd) ** 2) * np.exp(
        zeta * w * (t[after] - duration)
    )
    return float(np.median(amplitude))


def test_the_measure_is_the_ringing_of_a_simulated_oscillator(plans) -> None:
    base, _ = plans
    spline, duration = base.law.spline, base.duration_s
    amplitudes = MODES.amplitudes(spline, duration)
    assert amplitudes.min() > 1e-5  # the time-jerk plan leaves both modes ringing
    for j in range(2):
        for m, f in enumerate(MODES.frequencies_Hz):
            assert amplitudes[j, m] == pytest.approx(_ringing(spline, duration, f, 0.01, j),
                                                     rel=0.02)  # fmt: skip


def test_the_planner_leaves_less_vibration_at_the_same_duration(plans) -> None:
    base, aware = plans
    assert aware.duration_s == pytest.approx(base.duration_s, rel=1e-9)
    before = MODES.measure(base.law.spline, base.duration_s)
    after = MODES.measure(aware.law.spline, aware.duration_s)
    assert after < before / 100
    assert aware.info.constraints_satisfied and "vibration" in aware.info.phase
    assert aware.info.jerk_term < 1.1 * base.info.jerk_term  # a little more jerk buys it
    np.testing.assert_allclose(aware.sample(aware.duration_s).q, base.sample(base.duration_s).q)
    np.testing.assert_allclose(aware.sample(0.0).qd, 0.0, atol=1e-12)


def test_bad_vibration_settings_are_refused() -> None:
    with pytest.raises(PlanningError, match="vibration_modes_Hz"):
        ResidualVibration(())
    with pytest.raises(PlanningError, match="vibration_damping_ratio"):
        ResidualVibration((15.0,), 1.0)
    with pytest.raises(PlanningError, match="k_vibration"):
        PlannerSettings(vibration=MODES, k_vibration=-1.0)
    with pytest.raises(PlanningError, match="k_vibration"):
        optimise_intervals(np.array([[0.0, 0.0], [1.0, 0.5]]), vibration=MODES, k_vibration=-1.0)
    paper = load_experiment("paper")
    with pytest.raises(ConfigurationError, match=r"trajectory.*needs vibration_modes_Hz"):
        with_overrides(paper, {"trajectory.k_vibration": 1e6})
    with pytest.raises(ConfigurationError, match=r"trajectory.*vibration_modes_Hz.*k_vibration"):
        with_overrides(paper, {"trajectory.vibration_modes_Hz": [15.5]})
