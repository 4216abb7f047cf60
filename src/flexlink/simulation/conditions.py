"""What the plant meets that the controller is not told: motor gain, disturbance, initial offset."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexlink.errors import ParameterError
from flexlink.validation import finite_array, non_negative, positive

__all__ = ["DISTURBANCES", "PlantConditions"]

DISTURBANCES = ("none", "constant", "step", "sine")
"""Kinds of disturbance torque."""


@dataclass(frozen=True)
class PlantConditions:
    """The plant side of a run beyond its model.

    Parameters
    ----------
    torque_constant_factor
        The motors apply this factor times the commanded torque (a torque-constant error).
    disturbance
        ``"none"``, ``"constant"`` (from ``disturbance_start_s`` on), ``"step"`` (the same: a
        step at ``disturbance_start_s``) or ``"sine"`` (``T sin(2π f (t − t0))`` from t0 on).
    disturbance_torque_Nm
        Amplitude per motor (N m); empty means zero.
    disturbance_start_s
        Onset t0 of the disturbance (s).
    disturbance_frequency_Hz
        Frequency of the sine (Hz).
    initial_q_offset_rad
        Offset of the plant's initial crank angles from the start of the plan (rad), per motor.
    """

    torque_constant_factor: float = 1.0
    disturbance: str = "none"
    disturbance_torque_Nm: tuple[float, ...] = ()
    disturbance_start_s: float = 0.0
    disturbance_frequency_Hz: float = 1.0
    initial_q_offset_rad: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        positive(self.torque_constant_factor, "plant.torque_constant_factor")
        if self.disturbance not in DISTURBANCES:
            raise ParameterError(
                f"disturbance.kind must be one of {', '.join(DISTURBANCES)}, "
                f"got {self.disturbance!r}"
            )
        finite_array(self.disturbance_torque_Nm, "disturbance.torque_Nm")
        non_negative(self.disturbance_start_s, "disturbance.start_s")
        positive(self.disturbance_frequency_Hz, "disturbance.frequency_Hz")
        finite_array(self.initial_q_offset_rad, "initial.q_offset_deg")

    def check_motors(self, n_q: int) -> None:
        """Raise unless every per-motor vector has ``n_q`` entries (or none)."""
        for name, values in (("disturbance.torque_Nm", self.disturbance_torque_Nm),
                             ("initial.q_offset_deg", self.initial_q_offset_rad)):  # fmt: skip
            if len(values) not in (0, n_q):
                raise ParameterError(
                    f"{name} needs {n_q} values (one per motor), got {len(values)}"
                )

    def initial_q(self, q0: np.ndarray) -> np.ndarray:
        """The plant's initial crank angles for a plan that starts at ``q0``."""
        return q0 + np.asarray(self.initial_q_offset_rad) if self.initial_q_offset_rad else q0

    def applied_torque(self, commanded: np.ndarray, t: float) -> np.ndarray:
        """The torque the plant receives over the interval starting at ``t`` (held)."""
        torque = self.torque_constant_factor * commanded
        if (
            self.disturbance == "none"
            or not self.disturbance_torque_Nm
            or t < self.disturbance_start_s
        ):
            return torque
        amplitude = np.asarray(self.disturbance_torque_Nm, dtype=float)
        if self.disturbance == "sine":
            phase = 2.0 * np.pi * self.disturbance_frequency_Hz * (t - self.disturbance_start_s)
            return torque + amplitude * np.sin(phase)
        return torque + amplitude
