"""ZV and ZVD shapers against the vibration of a damped oscillator, simulated independently."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from flexlink.errors import ParameterError
from flexlink.planning.input_shaping import Shaper


def _residual(shaper: Shaper, f_hz: float, zeta: float) -> float:
    """Vibration amplitude left after a shaped unit step into ``1 / (s² + 2ζωs + ω²)·ω²``,
    relative to the unshaped step's (scipy's linear simulation, not the shaper's formulas)."""
    w = 2 * np.pi * f_hz
    plant = signal.lti([w**2], [1.0, 2 * zeta * w, w**2])
    t = np.linspace(0.0, shaper.duration_s + 5.0 / f_hz, 20_000)
    after = t > shaper.duration_s + 1e-9

    def amplitude(times: np.ndarray, amps: np.ndarray) -> float:
        step = sum(a * (t >= tj) for tj, a in zip(times, amps, strict=True))
        y = signal.lsim(plant, step, t)[1]
        return float(np.abs(y[after] - 1.0).max())

    unshaped = amplitude(np.zeros(1), np.ones(1))
    return amplitude(shaper.times_s, shaper.amplitudes) / unshaped


@pytest.mark.parametrize("kind", ["zv", "zvd"])
def test_the_shaper_cancels_the_vibration_of_its_mode(kind: str) -> None:
    shaper = Shaper.design(kind, [15.5], [0.02])
    assert shaper.amplitudes.sum() == pytest.approx(1.0)
    assert _residual(shaper, 15.5, 0.02) < 2e-3


def test_zvd_is_robust_to_a_frequency_error_and_zv_less_so() -> None:
    zv, zvd = Shaper.design("zv", [15.5], [0.02]), Shaper.design("zvd", [15.5], [0.02])
    for f in (15.5 * 0.9, 15.5 * 1.1):  # ZVD keeps under 5 % for about ±14 %
        assert _residual(zvd, f, 0.02) < 0.05
        assert _residual(zv, f, 0.02) > 2 * _residual(zvd, f, 0.02)


def test_two_modes_are_cancelled_by_the_convolved_shaper() -> None:
    shaper = Shaper.design("zv", [15.5, 18.0], [0.02, 0.03])
    assert shaper.times_s.size == 4 and np.all(np.diff(shaper.times_s) >= 0)
    assert _residual(shaper, 15.5, 0.02) < 2e-3
    assert _residual(shaper, 18.0, 0.03) < 2e-3
    assert 0 < shaper.centroid_s < shaper.duration_s


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (("zvdd", [15.0], [0.0]), "shaper must be one of zv, zvd"),
        (("zv", [0.0], [0.0]), "frequencies"),
        (("zv", [15.0], [1.0]), "damping ratios"),
        (("zv", [15.0, 16.0], [0.0]), "one damping ratio per frequency"),
    ],
)
def test_bad_shapers_are_refused(args: tuple, field: str) -> None:
    with pytest.raises(ParameterError, match=field):
        Shaper.design(*args)
