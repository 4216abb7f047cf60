"""Sensors: quantised crank encoders and elastic-displacement gauges with seeded white noise."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexlink.dynamics import ERLSModel
from flexlink.errors import ParameterError
from flexlink.validation import finite, non_negative, positive_int

__all__ = ["DEFAULT_GAUGES", "SensorSettings", "Sensors"]

DEFAULT_GAUGES = ("L2_mid_transverse", "L3_mid_transverse")
"""The default pair, in the role of the paper's u1 and u18: the transverse deflections at the
mid-span of the two 0.6 m couplers, the most flexible links (in our numbering they combine u8, u9
and u17, u18 with the coupler angles)."""


@dataclass(frozen=True)
class SensorSettings:
    """Encoders and gauges, with the errors of real ones.

    Encoders: counts per revolution and extra white noise (rad). Gauges: names, white noise (m),
    a constant bias (m) and a drift (m/s) of every reading. ``dropout_probability``: each
    reading is independently lost with this probability in a sample and the last value is held
    (a missed packet). Bias, drift and dropouts are not known to the estimator. The noise's
    seed is the run's (:class:`Sensors`).
    """

    encoder_counts: int = 2**16
    encoder_noise_rad: float = 0.0
    gauges: tuple[str, ...] = DEFAULT_GAUGES
    gauge_noise_m: float = 1e-6
    gauge_bias_m: float = 0.0
    gauge_drift_m_s: float = 0.0
    dropout_probability: float = 0.0

    def __post_init__(self) -> None:
        positive_int(self.encoder_counts, "sensors.encoder_counts")
        non_negative(self.encoder_noise_rad, "sensors.encoder_noise_rad")
        non_negative(self.gauge_noise_m, "sensors.gauge_noise_m")
        finite(self.gauge_bias_m, "sensors.gauge_bias_m")
        finite(self.gauge_drift_m_s, "sensors.gauge_drift_m_s")
        p = non_negative(self.dropout_probability, "sensors.dropout_probability")
        if p >= 1.0:
            raise ParameterError(f"sensors.dropout_probability must be < 1, got {p:g}")

    @property
    def resolution_rad(self) -> float:
        """Encoder quantisation step."""
        return 2.0 * np.pi / self.encoder_counts


class Sensors:
    """Measures ``y = [q (quantised + noise), gauges (+ noise)]`` from the true plant state,
    the noise and the dropouts drawn from ``seed``."""

    def __init__(self, model: ERLSModel, settings: SensorSettings, seed: int = 0) -> None:
        for name in settings.gauges:
            model.check_output_name(name)
        self.model = model
        self.settings = settings
        self.seed = seed
        self.names = tuple(f"q{j + 1}" for j in range(model.n_q)) + tuple(settings.gauges)
        self.reset()

    def reset(self) -> None:
        """Restart the noise and dropout sequences from the seed."""
        self._rng = np.random.default_rng(self.seed)
        self._dropouts = np.random.default_rng([self.seed, 1])  # its own stream
        self._last: np.ndarray | None = None

    def gauge_matrix(self, q: np.ndarray) -> np.ndarray:
        """Rows ``c(q)`` of the gauges over ``u`` at configuration ``q``."""
        return self.model.output_rows(self.settings.gauges, q)

    def measure(self, x: np.ndarray, t: float = 0.0) -> np.ndarray:
        """One noisy, quantised measurement of the true state ``x`` at time ``t`` (s)."""
        u, q, _, _ = self.model.split(x)
        s = self.settings
        res = s.resolution_rad
        enc = np.round(q / res) * res + s.encoder_noise_rad * self._rng.standard_normal(q.size)
        gauges = self.gauge_matrix(q) @ u + s.gauge_bias_m + s.gauge_drift_m_s * t
        gauges = gauges + s.gauge_noise_m * self._rng.standard_normal(gauges.size)
        y = np.concatenate((enc, gauges))
        if s.dropout_probability > 0.0:
            lost = self._dropouts.random(y.size) < s.dropout_probability
            if self._last is not None:
                y = np.where(lost, self._last, y)
            self._last = y
        return y

    def noise_variances(self) -> np.ndarray:
        """Variances of the measurement errors: quantisation (Δ²/12) plus noise, per output."""
        s = self.settings
        enc = s.resolution_rad**2 / 12.0 + s.encoder_noise_rad**2
        return np.concatenate(
            (np.full(self.model.n_q, enc), np.full(len(s.gauges), s.gauge_noise_m**2))
        )
