"""State estimators: the Estimator protocol and the extended Kalman filter."""

from flexlink.estimation.ekf import EKFSettings, EKFUpdate, ExtendedKalmanFilter, covariance_matrix
from flexlink.estimation.protocol import Estimator

__all__ = ["EKFSettings", "EKFUpdate", "Estimator", "ExtendedKalmanFilter", "covariance_matrix"]
