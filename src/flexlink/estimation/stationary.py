"""The stationary Kalman filter: the gain the EKF settles to near an operating point.

Its prior covariance solves the filter's discrete algebraic Riccati equation (SciPy's
``solve_discrete_are``), or, where that solver fails on an ill-conditioned model, the project's
one Riccati recursion in its dual form (:func:`flexlink.control.riccati.riccati_iteration` with
``(Aᵀ, Cᵀ)``).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from flexlink.control.riccati import riccati_iteration
from flexlink.errors import ParameterError

__all__ = ["steady_state_kalman_gain"]


def steady_state_kalman_gain(
    A: np.ndarray, C_y: np.ndarray, process_noise: np.ndarray, measurement_noise: np.ndarray
) -> np.ndarray:
    """The stationary gain ``L = P Cᵀ (C P Cᵀ + R)⁻¹`` of the Kalman filter's update.

    Parameters
    ----------
    A, C_y
        Discrete model and measurement matrix.
    process_noise, measurement_noise
        Covariances ``Q`` (n_x × n_x, or its diagonal) and ``R`` (n_y × n_y, or its diagonal).

    Returns
    -------
    numpy.ndarray
        ``L`` (n_x × n_y), from the prior covariance ``P`` of the discrete Riccati equation.
    """
    Q = np.diag(process_noise) if np.ndim(process_noise) == 1 else np.asarray(process_noise)
    R = np.diag(measurement_noise) if np.ndim(measurement_noise) == 1 else measurement_noise
    try:
        P = scipy.linalg.solve_discrete_are(A.T, C_y.T, Q, R)
    except (ValueError, np.linalg.LinAlgError):  # ill-conditioned: iterate the filter instead
        try:  # the dual recursion, (Aᵀ, Cᵀ): the filter's prior covariance
            P = riccati_iteration(A.T, C_y.T, Q, R, Q.copy(), 200_000, 1e-12,
                                  require_settled=True)  # fmt: skip
        except ParameterError:
            raise ParameterError(
                "the Kalman filter's covariance does not settle (no stationary gain): the model "
                "may be unobservable from the sensors or the noise settings degenerate"
            ) from None
    return P @ C_y.T @ np.linalg.inv(C_y @ P @ C_y.T + R)
