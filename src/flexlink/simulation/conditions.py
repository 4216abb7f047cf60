"""What the plant meets that the controller is not told: motor gain, disturbance, initial offset.

These are the one declaration of those settings: :class:`Disturbance` is an experiment file's
``[disturbance]`` table, :class:`InitialOffset` its ``[initial]`` table, and
:class:`MotorGain` the key of the ``[plant]`` table that acts on the motors;
:class:`PlantConditions` composes them for a run.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import Field, field_validator

from flexlink.errors import ParameterError
from flexlink.settings import Condition, RuntimeSettings, Settings

__all__ = ["DISTURBANCES", "Disturbance", "InitialOffset", "MotorGain", "PlantConditions"]

DISTURBANCES = ("none", "constant", "step", "sine")
"""Kinds of disturbance torque."""


def _tuple(value: Any) -> Any:
    """A list (as a file writes it) as a tuple."""
    return tuple(value) if isinstance(value, list) else value


class MotorGain(Settings):
    """How the plant's motors turn commands into torques: the ``[plant]`` table's own key.

    Parameters
    ----------
    torque_constant_factor : float
        The motors apply this factor times the commanded torque (a torque-constant error), from
        1e-3 to 1e3 (beyond, another machine).
    """

    torque_constant_factor: float = Field(1.0, ge=1e-3, le=1e3)


class Disturbance(RuntimeSettings):
    """A torque added to the motors' torques on the plant (the controller does not know it):
    the ``[disturbance]`` table.

    Parameters
    ----------
    kind : {"none", "constant", "step", "sine"}
        ``"constant"`` (from ``start_s`` on), ``"step"`` (the same: a step at ``start_s``) or
        ``"sine"`` (``T sin(2π f (t − t0))`` from t0 on).
    torque_Nm : tuple of float
        Amplitude per motor (N m), each within ±1e4 N m; empty means zero. A list is taken as a
        tuple.
    start_s : float
        Onset t0 (s), within an hour.
    frequency_Hz : float
        Frequency of the sine (Hz), held at the loop's sample time (below its Nyquist frequency:
        checked with it).
    """

    table: ClassVar[str] = "disturbance"

    kind: Literal["none", "constant", "step", "sine"] = "none"
    # amplitude per motor, within ±1e4 N m (2000 × the rig's motors: another machine beyond)
    torque_Nm: tuple[Annotated[float, Field(ge=-1e4, le=1e4)], ...] = (0.0, 0.0)
    start_s: float = Field(0.0, ge=0.0, le=3600.0)  # onset (the step's time), within an hour
    # of the sine, held at Ts: below the Nyquist frequency of controller.Ts_s (checked with it)
    frequency_Hz: float = Field(1.0, ge=1e-3, le=5e4)

    conditional_keys: ClassVar[Mapping[str, Condition]] = {
        **{
            key: ("kind", lambda v: v != "none", 'kind = "constant", "step" or "sine"')
            for key in ("torque_Nm", "start_s")
        },
        "frequency_Hz": ("kind", lambda v: v == "sine", 'kind = "sine"'),
    }

    _torque_list = field_validator("torque_Nm", mode="before")(_tuple)

    def torque(self, t: float) -> np.ndarray | None:
        """The disturbance torque over the interval starting at ``t`` (held), ``None`` if none."""
        if self.kind == "none" or not self.torque_Nm or t < self.start_s:
            return None
        amplitude = np.asarray(self.torque_Nm, dtype=float)
        if self.kind == "sine":
            return amplitude * np.sin(2.0 * np.pi * self.frequency_Hz * (t - self.start_s))
        return amplitude


class InitialOffset(RuntimeSettings):
    """The plant's initial state, relative to the start of the plan (the estimator is not
    told): the ``[initial]`` table.

    Parameters
    ----------
    q_offset_deg : tuple of float
        Offset per crank (degrees), within half a turn (a larger offset is the same angle);
        empty means none. A list is taken as a tuple.
    """

    table: ClassVar[str] = "initial"

    q_offset_deg: tuple[Annotated[float, Field(ge=-180.0, le=180.0)], ...] = (0.0, 0.0)

    _offset_list = field_validator("q_offset_deg", mode="before")(_tuple)


class PlantConditions(MotorGain, RuntimeSettings):
    """The plant side of a run beyond its model: the motors' gain, a disturbance and the
    initial offset, each as an experiment file declares it.

    Parameters
    ----------
    torque_constant_factor : float
        :class:`MotorGain` (the ``[plant]`` table's key).
    disturbance : Disturbance
        The ``[disturbance]`` table (default: none).
    initial : InitialOffset
        The ``[initial]`` table (default: no offset).
    """

    disturbance: Disturbance = Disturbance()
    initial: InitialOffset = InitialOffset()

    @classmethod
    def key_path(cls, loc: tuple) -> str:
        """As the experiment file names the key: ``plant.torque_constant_factor``,
        ``disturbance.kind``, …"""
        if loc and loc[0] in MotorGain.model_fields:
            loc = ("plant", *loc)
        return ".".join(str(part) for part in loc) or "(plant conditions)"

    def check_motors(self, n_q: int) -> None:
        """Raise unless every per-motor vector has ``n_q`` entries (or none)."""
        for name, values in (("disturbance.torque_Nm", self.disturbance.torque_Nm),
                             ("initial.q_offset_deg", self.initial.q_offset_deg)):  # fmt: skip
            if len(values) not in (0, n_q):
                raise ParameterError(
                    f"{name} needs {n_q} values (one per motor), got {len(values)}"
                )

    def initial_q(self, q0: np.ndarray) -> np.ndarray:
        """The plant's initial crank angles for a plan that starts at ``q0``."""
        offset = self.initial.q_offset_deg
        return q0 + np.radians(np.asarray(offset, dtype=float)) if offset else q0

    def applied_torque(self, commanded: np.ndarray, t: float) -> np.ndarray:
        """The torque the plant receives over the interval starting at ``t`` (held)."""
        torque = self.torque_constant_factor * commanded
        disturbance = self.disturbance.torque(t)
        return torque if disturbance is None else torque + disturbance
