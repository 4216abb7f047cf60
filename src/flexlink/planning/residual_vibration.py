"""The residual vibration a joint motion leaves in lightly damped modes.

Each mode ``m`` of frequency ``f_m`` and damping ratio ``ζ`` is a base-excited oscillator driven by
each joint's acceleration, ``ẍ + 2ζωẋ + ω²x = −q̈_j(t)``, starting at rest. After the motion ends
(``t ≥ T``, ``q̈ = 0``) it rings freely with the amplitude
``A = √(x(T)² + ((ẋ(T) + ζω x(T)) / ω_d)²)``, ``ω_d = ω√(1−ζ²)``, where ``x(T)`` and ``ẋ(T)`` are
the Duhamel integrals of ``q̈`` against the oscillator's impulse response. The measure is
``V = Σ_j Σ_m A_jm²`` (rad²): a motion with ``V = 0`` leaves every listed mode at rest, whatever
the mode shapes, because each joint's own drive to it vanishes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline

from flexlink.errors import PlanningError

__all__ = ["ResidualVibration"]


@dataclass(frozen=True)
class ResidualVibration:
    """The modes whose residual vibration a plan should not leave (module docstring).

    Attributes
    ----------
    frequencies_Hz : tuple of float
        Natural frequencies of the modes (> 0), e.g. the first ones of ``flexlink modes``.
    damping_ratio : float
        Their damping ratio, in [0, 1).
    samples : int
        Quadrature points over the motion (trapezoidal rule).
    """

    frequencies_Hz: tuple[float, ...]
    damping_ratio: float = 0.01
    samples: int = 2000

    def __post_init__(self) -> None:
        f = np.asarray(self.frequencies_Hz, dtype=float).reshape(-1)
        if f.size == 0 or not np.all(np.isfinite(f)) or np.any(f <= 0):
            raise PlanningError(
                f"vibration_modes_Hz must be one or more frequencies > 0, got {f.tolist()}"
            )
        if not 0.0 <= self.damping_ratio < 1.0:
            raise PlanningError(
                f"vibration_damping_ratio must be in [0, 1), got {self.damping_ratio!r}"
            )
        if not isinstance(self.samples, int) or self.samples < 10:
            raise PlanningError(f"samples must be an integer >= 10, got {self.samples!r}")
        object.__setattr__(self, "frequencies_Hz", tuple(float(v) for v in f))

    def amplitudes(self, spline: BSpline, duration_s: float) -> np.ndarray:
        """Free-vibration amplitudes ``A_jm`` (rad) after the motion, shape (n_q, n_modes)."""
        t = np.linspace(0.0, duration_s, self.samples)
        acc = np.asarray(spline(t, 2), dtype=float).reshape(t.size, -1)
        w = 2.0 * np.pi * np.asarray(self.frequencies_Hz)
        z = self.damping_ratio
        wd = w * np.sqrt(1.0 - z**2)
        lag = (duration_s - t)[:, None]
        decay = np.exp(-z * w * lag)
        g = decay * np.sin(wd * lag) / wd  # impulse response
        dg = decay * (np.cos(wd * lag) - z * w / wd * np.sin(wd * lag))
        x = -np.trapezoid(acc[:, :, None] * g[:, None, :], t, axis=0)
        v = -np.trapezoid(acc[:, :, None] * dg[:, None, :], t, axis=0)
        return np.sqrt(x**2 + ((v + z * w * x) / wd) ** 2)

    def measure(self, spline: BSpline, duration_s: float) -> float:
        """``V = Σ A²`` (rad²) of a motion of ``duration_s``."""
        return float(np.sum(self.amplitudes(spline, duration_s) ** 2))
