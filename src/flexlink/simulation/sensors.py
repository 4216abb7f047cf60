"""Sensors: quantised crank encoders and elastic-displacement gauges with seeded white noise."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexlink.dynamics import ERLSModel
from flexlink.validation import non_negative, positive_int

__all__ = ["DEFAULT_GAUGES", "SensorSettings", "Sensors"]

DEFAULT_GAUGES = ("L2_mid_transverse", "L3_mid_transverse")
"""The default pair, in the role of the paper's u1 and u18: the transverse deflections at the
mid-span of the two 0.6 m couplers, the most flexible links (in our numbering they combine u8, u9
and u17, u18 with the coupler angles)."""


@dataclass(frozen=True)
class SensorSettings:
    """Encoders (counts per revolution, extra white noise in rad) and gauges (names, noise in m)."""

    encoder_counts: int = 2**16
    encoder_noise_rad: float = 0.0
    gauges: tuple[str, ...] = DEFAULT_GAUGES
    gauge_noise_m: float = 1e-6
    seed: int = 0

    def __post_init__(self) -> None:
        positive_int(self.encoder_counts, "sensors.encoder_counts")
        non_negative(self.encoder_noise_rad, "sensors.encoder_noise_rad")
        non_negative(self.gauge_noise_m, "sensors.gauge_noise_m")

    @property
    def resolution_rad(self) -> float:
        """Encoder quantisation step."""
        return 2.0 * np.pi / self.encoder_counts


class Sensors:
    """Measures ``y = [q (quantised + noise), gauges (+ noise)]`` from the true plant state."""

    def __init__(self, model: ERLSModel, settings: SensorSettings) -> None:
        for name in settings.gauges:
            model.check_output_name(name)
        self.model = model
        self.settings = settings
        self.names = tuple(f"q{j + 1}" for j in range(model.n_q)) + tuple(settings.gauges)
        self._rng = np.random.default_rng(settings.seed)

    def reset(self) -> None:
        """Restart the noise sequence from the seed."""
        self._rng = np.random.default_rng(self.settings.seed)

    def gauge_matrix(self, q: np.ndarray) -> np.ndarray:
        """Rows ``c(q)`` of the gauges over ``u`` at configuration ``q``."""
        return np.array([self.model.output_row(name, q) for name in self.settings.gauges])

    def measure(self, x: np.ndarray) -> np.ndarray:
        """One noisy, quantised measurement of the true state ``x``."""
        u, q, _, _ = self.model.split(x)
        s = self.settings
        res = s.resolution_rad
        enc = np.round(q / res) * res + s.encoder_noise_rad * self._rng.standard_normal(q.size)
        gauges = self.gauge_matrix(q) @ u
        gauges = gauges + s.gauge_noise_m * self._rng.standard_normal(gauges.size)
        return np.concatenate((enc, gauges))

    def noise_variances(self) -> np.ndarray:
        """Variances of the measurement errors: quantisation (Δ²/12) plus noise, per output."""
        s = self.settings
        enc = s.resolution_rad**2 / 12.0 + s.encoder_noise_rad**2
        return np.concatenate(
            (np.full(self.model.n_q, enc), np.full(len(s.gauges), s.gauge_noise_m**2))
        )
