"""The closed loop's EKF: :class:`ExtendedKalmanFilter` on the runner's prediction model.

:class:`ModelEKF` follows the :class:`~flexlink.estimation.protocol.ModelBasedEstimator`
protocol: its process model is the prediction model's ``transition`` (the nonlinear model over a
sample, with ``F = A_d`` of the linearisation in force), its measurement model the prediction
model's ``measure``, and the runner hands it each relinearised model (``set_model``). Its noise
covariances come from the tuning (:class:`~flexlink.estimation.settings.EKFTuning`) and the
sensors' own noise variances.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from flexlink.estimation.ekf import EKFSettings, ExtendedKalmanFilter
from flexlink.estimation.settings import EKFTuning

__all__ = ["MIN_MEASUREMENT_VARIANCE", "ModelEKF", "PredictionModelLike"]

MIN_MEASUREMENT_VARIANCE = 1e-18
"""Floor of the measurement noise variances: keeps the innovation covariance invertible for
noise-free sensors."""


class PredictionModelLike(Protocol):
    """What the filter needs of a prediction model
    (:class:`~flexlink.simulation.prediction.PredictionModel`)."""

    model: Any  # with n_u and n_q

    def transition(self, x: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The state one sample on and ``F``."""
        ...

    def measure(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The predicted measurement and ``H``."""
        ...

    def apply(self, linearization: Any) -> None:
        """Make ``linearization`` the model in force."""
        ...


class ModelEKF(ExtendedKalmanFilter):
    """The EKF of a closed-loop run on ``prediction`` (module docstring).

    Parameters
    ----------
    prediction
        The prediction model, linearised once already (its ``A_d`` and ``C_y`` are set).
    tuning
        Process and initial standard deviations per state block, and the factor on the sensors'
        noise variances.
    sensor_variances
        The sensors' own noise variances, one per measurement.
    x0
        The first estimate.
    """

    def __init__(
        self,
        prediction: PredictionModelLike,
        tuning: EKFTuning,
        sensor_variances: np.ndarray,
        x0: np.ndarray,
    ) -> None:
        m = prediction.model
        noise = np.maximum(
            np.asarray(sensor_variances, dtype=float) * tuning.measurement_noise_factor,
            MIN_MEASUREMENT_VARIANCE,
        )
        self.prediction = prediction
        super().__init__(
            prediction.transition,
            prediction.measure,
            EKFSettings(
                process_noise=tuning.block_vector("process", m.n_u, m.n_q),
                measurement_noise=noise,
                initial_covariance=tuning.block_vector("initial", m.n_u, m.n_q),
            ),
            x0,
            defer_covariance=True,  # its covariance update waits until the torque is out
        )

    def set_model(self, linearization: Any) -> None:
        """Propagate the covariance with ``linearization`` from now on."""
        self.prediction.apply(linearization)
