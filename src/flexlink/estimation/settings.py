"""The EKF's tuning per state block: the one declaration of its settings.

:class:`EKFTuning` declares every setting with its default and its bounds. It is both the
settings the closed-loop runner builds its EKF from (:class:`EstimatorSettings`, the same fields
with the project's errors) and the keys of an experiment file's ``[estimator]`` table with
``kind = "ekf"``, whose section derives from it.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from flexlink.errors import ParameterError

__all__ = ["MAX_STD_Q", "MAX_STD_RATE", "MAX_STD_U", "EKFTuning", "EstimatorSettings"]

MAX_STD_U = 1.0
"""Largest standard deviation of an elastic coordinate (m, or rad for a rotation): a link."""
MAX_STD_Q = float(np.pi)
"""Largest standard deviation of a crank angle (rad): half a turn."""
MAX_STD_RATE = 1e3
"""Largest standard deviation of a rate (m/s or rad/s), far beyond any motion of the rig."""

_BLOCKS = ("u_m", "q_rad", "u_dot_m_s", "q_dot_rad_s")
"""The state blocks ``[u, q, u̇, q̇]``, as they end the names of the standard deviations."""


class EKFTuning(BaseModel):
    """EKF tuning: process-noise standard deviations per sample for each state block, the
    initial standard deviations, and a factor on the sensors' own noise variances.

    Parameters
    ----------
    process_std_u_m, process_std_q_rad, process_std_u_dot_m_s, process_std_q_dot_rad_s : float
        Standard deviation per sample of the process noise on the elastic coordinates (m), the
        crank angles (rad) and their rates, ≥ 0 and at most :data:`MAX_STD_U`,
        :data:`MAX_STD_Q` and :data:`MAX_STD_RATE`.
    initial_std_u_m, initial_std_q_rad, initial_std_u_dot_m_s, initial_std_q_dot_rad_s : float
        Standard deviation of the initial estimate, per block, bounded as the process noise.
    measurement_noise_factor : float
        The filter assumes this × the sensors' own noise variances, from 1e-6 to 1e6.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    # Upper bounds: a standard deviation past the state's physical range tells the filter
    # nothing more (its variance, squared, overflowed at 1e300): a link's length (1 m, or 1 rad
    # for an elastic rotation), half a turn of a crank (π rad), and 1000 m/s or rad/s of speed.
    process_std_u_m: float = Field(1e-7, ge=0.0, le=MAX_STD_U)
    process_std_q_rad: float = Field(1e-7, ge=0.0, le=MAX_STD_Q)
    process_std_u_dot_m_s: float = Field(1e-3, ge=0.0, le=MAX_STD_RATE)
    process_std_q_dot_rad_s: float = Field(1e-4, ge=0.0, le=MAX_STD_RATE)
    initial_std_u_m: float = Field(1e-6, ge=0.0, le=MAX_STD_U)
    initial_std_q_rad: float = Field(1e-4, ge=0.0, le=MAX_STD_Q)
    initial_std_u_dot_m_s: float = Field(1e-4, ge=0.0, le=MAX_STD_RATE)
    initial_std_q_dot_rad_s: float = Field(1e-3, ge=0.0, le=MAX_STD_RATE)
    # a factor on variances: six orders of magnitude either way of the sensors' own noise
    measurement_noise_factor: float = Field(1.0, ge=1e-6, le=1e6)

    def block_vector(self, kind: str, n_u: int, n_q: int) -> np.ndarray:
        """Variances over ``[u, q, u̇, q̇]`` for ``kind`` ``"process"`` or ``"initial"``.

        Parameters
        ----------
        kind
            ``"process"`` or ``"initial"``.
        n_u, n_q
            Number of elastic coordinates and of crank angles.

        Returns
        -------
        numpy.ndarray
            ``(2 n_u + 2 n_q,)``: the squared standard deviations, block by block.
        """
        stds = [getattr(self, f"{kind}_std_{block}") for block in _BLOCKS]
        sizes = (n_u, n_q, n_u, n_q)
        return np.concatenate([np.full(n, s**2) for s, n in zip(stds, sizes, strict=True)])

    def estimator_settings(self) -> EstimatorSettings:
        """These settings as :class:`EstimatorSettings` (what the runner's EKF takes)."""
        return EstimatorSettings(**{name: getattr(self, name) for name in EKFTuning.model_fields})


class EstimatorSettings(EKFTuning):
    """The EKF's tuning (fields and defaults: :class:`EKFTuning`), frozen and validated when
    created.

    Raises
    ------
    ParameterError
        Naming the first invalid field (``estimator.<field>``) and what would be valid.
    """

    def __init__(self, **values: float) -> None:
        try:
            super().__init__(**values)
        except ValidationError as exc:
            error = exc.errors()[0]
            field = ".".join(str(part) for part in error["loc"]) or "(settings)"
            message = error["msg"].replace("Input should be", "must be")
            if error["type"] == "extra_forbidden":
                message = f"unknown setting (valid: {', '.join(EKFTuning.model_fields)})"
            raise ParameterError(
                f"estimator.{field}: {message}, got {error.get('input')!r}".splitlines()[0]
            ) from None
