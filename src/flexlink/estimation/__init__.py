"""State estimators: the Estimator protocol, the extended Kalman filter and its tuning."""

from flexlink.estimation.ekf import EKFSettings, EKFUpdate, ExtendedKalmanFilter, covariance_matrix
from flexlink.estimation.model_ekf import ModelEKF
from flexlink.estimation.protocol import Estimator, ModelBasedEstimator
from flexlink.estimation.settings import EKFTuning, EstimatorSettings

__all__ = [
    "EKFSettings",
    "EKFTuning",
    "EKFUpdate",
    "Estimator",
    "EstimatorSettings",
    "ExtendedKalmanFilter",
    "ModelBasedEstimator",
    "ModelEKF",
    "covariance_matrix",
]
