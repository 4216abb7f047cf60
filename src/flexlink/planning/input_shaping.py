"""Input shaping of the joint reference: ZV and ZVD shapers on the lightly damped modes.

A shaper is a train of impulses ``Σ A_j δ(t − t_j)`` (``Σ A_j = 1``) convolved with the reference,
so that the vibration each impulse starts in a mode of frequency ``f`` and damping ratio ``ζ``
cancels the others' (Singer and Seering's zero-vibration conditions). With ``K = exp(−ζπ/√(1−ζ²))``
and the damped half period ``T/2 = 1 / (2 f √(1−ζ²))``:

* ZV: amplitudes ``[1, K] / (1 + K)`` at ``[0, T/2]``;
* ZVD: amplitudes ``[1, 2K, K²] / (1 + K)²`` at ``[0, T/2, T]`` (zero derivative of the residual
  vibration with respect to ``f`` too: robust to about ±20 % frequency error).

Several modes are shaped by convolving their shapers. Shaping lags the motion by the shaper's
centroid ``Σ A_j t_j``, which on a tracking task dominates the path error; a planned motion is
known in advance, so :meth:`Shaper.apply` can advance the shaped plan by that centroid. A time
shift leaves the shaper's zero at each mode, so the vibration is still cancelled, and at the start
of a plan at rest with zero acceleration the shaped motion starts off its first point by only
``≈ q⃛ t_c³ / 6``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from flexlink.errors import ParameterError
from flexlink.planning.trajectory import Trajectory

__all__ = ["SHAPER_KINDS", "Shaper"]

SHAPER_KINDS = ("zv", "zvd")
"""The shapers :meth:`Shaper.design` builds."""


@dataclass(frozen=True)
class Shaper:
    """An impulse train: ``amplitudes`` (summing to 1) at ``times_s`` (from 0, increasing)."""

    times_s: np.ndarray
    amplitudes: np.ndarray

    @classmethod
    def design(
        cls,
        kind: Literal["zv", "zvd"],
        frequencies_Hz: list[float] | np.ndarray,
        damping_ratios: list[float] | np.ndarray,
    ) -> Shaper:
        """The ``kind`` shaper cancelling every mode of ``frequencies_Hz`` / ``damping_ratios``."""
        if kind not in SHAPER_KINDS:
            raise ParameterError(f"shaper must be one of {', '.join(SHAPER_KINDS)}, got {kind!r}")
        f = np.asarray(frequencies_Hz, dtype=float).reshape(-1)
        z = np.asarray(damping_ratios, dtype=float).reshape(-1)
        if f.size == 0 or f.shape != z.shape:
            raise ParameterError("a shaper needs one damping ratio per frequency, at least one")
        if not (np.all(np.isfinite(f)) and np.all(f > 0)):
            raise ParameterError(f"shaper frequencies must be finite and > 0 Hz, got {f.tolist()}")
        if not np.all((z >= 0) & (z < 1)):
            raise ParameterError(f"shaper damping ratios must be in [0, 1), got {z.tolist()}")
        times, amps = np.zeros(1), np.ones(1)
        for fi, zi in zip(f, z, strict=True):
            root = np.sqrt(1.0 - zi**2)
            k = np.exp(-zi * np.pi / root)
            half = 1.0 / (2.0 * fi * root)
            if kind == "zv":
                t_j, a_j = np.array([0.0, half]), np.array([1.0, k]) / (1.0 + k)
            else:
                t_j = np.array([0.0, half, 2.0 * half])
                a_j = np.array([1.0, 2.0 * k, k**2]) / (1.0 + k) ** 2
            times = (times[:, None] + t_j[None, :]).reshape(-1)
            amps = (amps[:, None] * a_j[None, :]).reshape(-1)
        order = np.argsort(times, kind="stable")
        return cls(times_s=times[order], amplitudes=amps[order])

    @property
    def duration_s(self) -> float:
        """The time of the last impulse: how much longer the shaped motion lasts, s."""
        return float(self.times_s[-1])

    @property
    def centroid_s(self) -> float:
        """``Σ A_j t_j``: the lag the shaper adds to the motion, s."""
        return float(self.amplitudes @ self.times_s)

    def apply(
        self, trajectory: Trajectory, t: np.ndarray, advance: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shaped crank angles, rates and accelerations at the times ``t``, each (len(t), n_q).

        The plan holds its first point before its start and its last after its end. With
        ``advance`` the shaped plan is advanced by :attr:`centroid_s` (module docstring).
        """
        t = np.asarray(t, dtype=float).reshape(-1) + (self.centroid_s if advance else 0.0)
        q = qd = qdd = 0.0
        for tj, aj in zip(self.times_s, self.amplitudes, strict=True):
            s = trajectory.sample(t - tj)
            q, qd, qdd = q + aj * s.q, qd + aj * s.qd, qdd + aj * s.qdd
        return q, qd, qdd
