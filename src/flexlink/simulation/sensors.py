"""Sensors: quantised crank encoders and elastic-displacement gauges with seeded white noise.

:class:`SensorSettings` is the one declaration of the sensors' settings: the ``[sensors]``
table of an experiment file and what :class:`Sensors` measures with.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from pydantic import Field, field_validator

from flexlink.dynamics import ERLSModel
from flexlink.settings import RuntimeSettings

__all__ = ["DEFAULT_GAUGES", "SensorSettings", "Sensors"]

DEFAULT_GAUGES = ("L2_mid_transverse", "L3_mid_transverse")
"""The default pair, in the role of the paper's u1 and u18: the transverse deflections at the
mid-span of the two 0.6 m couplers, the most flexible links (in our numbering they combine u8, u9
and u17, u18 with the coupler angles)."""


class SensorSettings(RuntimeSettings):
    """Encoders and elastic-displacement gauges, with the errors of real ones: the
    ``[sensors]`` table of an experiment file, and what :class:`Sensors` measures with.

    Parameters
    ----------
    encoder_counts : int
        Counts per revolution of each crank encoder (14 bit: 16384), 2 to 2³².
    encoder_noise_rad : float
        Standard deviation of extra white noise on each encoder reading (rad), up to 0.1.
    gauges : tuple of str
        The elastic outputs measured (at least one), by the model's output names.
    gauge_noise_m : float
        Standard deviation of the gauges' white noise (m), up to 1 cm.
    gauge_bias_m, gauge_drift_m_s : float
        A constant offset (m) and an offset growing linearly with time (m/s) of every gauge
        reading, each within 1 cm (or 1 cm/s).
    dropout_probability : float
        Each reading is independently lost with this probability in a sample and the last
        value is held (a missed packet), in [0, 1).

    Bias, drift and dropouts are not known to the estimator. The noise's seed is the run's
    (:class:`Sensors`). A list of gauges is taken as a tuple.
    """

    table: ClassVar[str] = "sensors"

    # counts per revolution (14 bit: 16384); 32 bits is the finest encoder made
    encoder_counts: int = Field(2**16, ge=2, le=2**32)
    # standard deviation; 0.1 rad (6°) is no encoder's any more
    encoder_noise_rad: float = Field(0.0, ge=0.0, le=0.1)
    gauges: tuple[str, ...] = Field(DEFAULT_GAUGES, min_length=1)
    # the gauges' errors, each within 1 cm (or 1 cm/s): 10 × the links' largest bending in a
    # run, beyond which a gauge measures nothing (at 1e300 the filter's variances overflowed)
    gauge_noise_m: float = Field(1e-6, ge=0.0, le=0.01)  # standard deviation of white noise
    gauge_bias_m: float = Field(0.0, ge=-0.01, le=0.01)  # constant offset of every reading
    gauge_drift_m_s: float = Field(0.0, ge=-0.01, le=0.01)  # offset growing linearly with time
    dropout_probability: float = Field(0.0, ge=0.0, lt=1.0)  # a reading repeats the last one

    @field_validator("gauges", mode="before")
    @classmethod
    def _list_of_names(cls, value: Any) -> Any:
        """A list of names (as a file writes them) is taken as a tuple."""
        return tuple(value) if isinstance(value, list) else value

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
