"""Extended Kalman filter with a Joseph-form update and recorded innovation statistics.

Model, with ``v ~ N(0, Qn)`` and ``e ~ N(0, Rn)``:

.. math::

    x(k+1) = f(x(k), w(k)) + v(k), \\qquad y(k) = h(x(k)) + e(k).

The user supplies ``transition(x, w) -> (f(x, w), F)`` with ``F = ∂f/∂x`` and
``measure(x) -> (h(x), H)`` with ``H = ∂h/∂x``. On a linear model the filter is exactly the
standard Kalman filter.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from flexlink.errors import ConfigurationError, ParameterError, SimulationError
from flexlink.estimation._kernels import (
    UPDATE_OK,
    covariance_prediction,
    joseph_update,
    measurement_update,
)

__all__ = ["EKFSettings", "EKFUpdate", "ExtendedKalmanFilter", "covariance_matrix"]

Transition = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
Measurement = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
_ERR = ConfigurationError


def covariance_matrix(
    value: Sequence[float] | Sequence[Sequence[float]] | np.ndarray,
    field: str,
    *,
    definite: bool = False,
) -> np.ndarray:
    """Return a covariance as a read-only symmetric matrix, validating it.

    Parameters
    ----------
    value : array_like
        A vector (the diagonal) or a square matrix.
    field : str
        Name used in error messages.
    definite : bool
        Require positive definite instead of positive semi-definite.

    Raises
    ------
    ConfigurationError
        Not finite, not square, not symmetric, or not positive (semi-)definite.
    """
    try:
        M = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise _ERR(f"{field} must be a vector of variances or a square matrix") from None
    if M.ndim == 0:
        M = M.reshape(1)
    if M.ndim == 1:
        M = np.diag(M)
    if M.ndim != 2 or M.shape[0] != M.shape[1] or M.shape[0] == 0:
        raise _ERR(f"{field} must be a vector of variances or a square matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise _ERR(f"{field} must be finite")
    scale = max(float(np.max(np.abs(M))), np.finfo(float).tiny)
    if np.max(np.abs(M - M.T)) > 1e-12 * scale:
        raise _ERR(f"{field} must be symmetric")
    M = 0.5 * (M + M.T)
    eig_min = float(np.linalg.eigvalsh(M)[0])
    if definite and eig_min <= 0.0:
        raise _ERR(
            f"{field} must be positive definite (all variances > 0), min eigenvalue {eig_min:g}"
        )
    if eig_min < -1e-12 * scale:
        raise _ERR(
            f"{field} must be positive semi-definite (variances >= 0), min eigenvalue {eig_min:g}"
        )
    M.setflags(write=False)
    return M


@dataclass(frozen=True, eq=False)
class EKFSettings:
    """Noise covariances and initial covariance of :class:`ExtendedKalmanFilter`.

    Each may be given as a vector (the diagonal, i.e. variances) or a full symmetric matrix; they
    are stored as read-only matrices.

    Parameters
    ----------
    process_noise : array_like
        ``Qn`` (n_x × n_x), symmetric positive semi-definite, per sample of the discrete model.
    measurement_noise : array_like
        ``Rn`` (n_y × n_y), symmetric positive definite (so the innovation covariance is
        invertible).
    initial_covariance : array_like
        ``P0`` (n_x × n_x), symmetric positive semi-definite.
    """

    process_noise: np.ndarray
    measurement_noise: np.ndarray
    initial_covariance: np.ndarray

    def __post_init__(self) -> None:
        Qn = covariance_matrix(self.process_noise, "process_noise")
        Rn = covariance_matrix(self.measurement_noise, "measurement_noise", definite=True)
        P0 = covariance_matrix(self.initial_covariance, "initial_covariance")
        if P0.shape != Qn.shape:
            raise _ERR(
                f"initial_covariance must be {Qn.shape[0]} x {Qn.shape[0]} like process_noise, "
                f"got {P0.shape[0]} x {P0.shape[1]}"
            )
        object.__setattr__(self, "process_noise", Qn)
        object.__setattr__(self, "measurement_noise", Rn)
        object.__setattr__(self, "initial_covariance", P0)

    @property
    def n_x(self) -> int:
        """Number of states."""
        return self.process_noise.shape[0]

    @property
    def n_y(self) -> int:
        """Number of measurements."""
        return self.measurement_noise.shape[0]


@dataclass(frozen=True, slots=True, eq=False)
class EKFUpdate:
    """Record of one measurement update.

    Attributes
    ----------
    x : numpy.ndarray
        Posterior state estimate ``x(k|k)`` (a copy).
    innovation : numpy.ndarray
        ``ν = y − h(x(k|k−1))``.
    innovation_covariance : numpy.ndarray
        ``S = H P(k|k−1) Hᵀ + Rn``.
    nis : float
        Normalised innovation squared ``νᵀ S⁻¹ ν``; on a consistent filter its mean is n_y.
    trace_P : float
        Trace of the posterior covariance.
    skipped : bool
        True when the update was skipped (non-finite measurement or prediction, or ``S`` not
        positive definite); the estimate is then the prediction.
    """

    x: np.ndarray
    innovation: np.ndarray
    innovation_covariance: np.ndarray
    nis: float
    trace_P: float
    skipped: bool = False


class ExtendedKalmanFilter:
    """Discrete-time extended Kalman filter.

    Parameters
    ----------
    transition : callable
        ``transition(x, w) -> (x_next, F)``, the discrete process model and its Jacobian
        ``F = ∂x_next/∂x`` (n_x × n_x).
    measure : callable
        ``measure(x) -> (y, H)``, the measurement model and its Jacobian (n_y × n_x).
    settings : EKFSettings
        Covariances ``Qn``, ``Rn`` and ``P0``.
    x0 : numpy.ndarray
        Initial state estimate, shape (n_x,).
    defer_covariance : bool
        The default of :meth:`update`'s ``defer_covariance``.

    Notes
    -----
    In a loop sampled at ``k``: ``step(w_prev, y_k)`` predicts with the input applied over the
    last interval and then updates with the new measurement, giving ``x(k|k)`` for the controller.
    The filter keeps only ``x`` and ``P``; the caller records the history.
    """

    def __init__(
        self,
        transition: Transition,
        measure: Measurement,
        settings: EKFSettings,
        x0: np.ndarray,
        defer_covariance: bool = False,
    ) -> None:
        if not isinstance(settings, EKFSettings):
            raise ConfigurationError(f"settings must be an EKFSettings, got {type(settings)!r}")
        if not (callable(transition) and callable(measure)):
            raise ConfigurationError("transition and measure must be callables")
        self.settings = settings
        self._f = transition
        self._h = measure
        self._defer = bool(defer_covariance)
        self._Q = np.array(settings.process_noise)
        self._R = np.array(settings.measurement_noise)
        self._work = np.empty((settings.n_x, settings.n_x))
        self.reset(x0)
        # compile (or load) the kernels now rather than in the first update
        n, m = settings.n_x, settings.n_y
        measurement_update(self._x, self._P, np.zeros(m), np.zeros(m), np.zeros((m, n)),
                           self._R, np.empty(n), np.empty((n, m)), np.empty(m),
                           np.empty((m, m)))  # fmt: skip
        joseph_update(np.eye(n), np.zeros((n, m)), np.zeros((m, n)), self._R)
        covariance_prediction(np.eye(n), np.eye(n), self._Q, self._work)

    # ------------------------------------------------------------------ state
    @property
    def x(self) -> np.ndarray:
        """Current state estimate (a copy)."""
        return self._x.copy()

    @property
    def covariance(self) -> np.ndarray:
        """Current estimate covariance (a copy)."""
        self._finish_update()
        return self._P.copy()

    @property
    def skipped_updates(self) -> int:
        """Number of updates skipped since the last reset."""
        return self._skipped

    def reset(self, x0: np.ndarray, P0: np.ndarray | None = None) -> None:
        """Restart from ``x0`` with covariance ``P0`` (default: the settings' initial covariance).

        Raises
        ------
        ParameterError
            ``x0`` has the wrong size or is not finite.
        ConfigurationError
            ``P0`` is not a valid covariance of the right size.
        """
        n = self.settings.n_x
        x = np.array(x0, dtype=float).reshape(-1)
        if x.size != n or not np.all(np.isfinite(x)):
            raise ParameterError(f"x0 must be {n} finite numbers, got size {x.size}")
        if P0 is None:
            P = np.array(self.settings.initial_covariance)
        else:
            P = np.array(covariance_matrix(P0, "P0"))
            if P.shape != (n, n):
                raise ConfigurationError(f"P0 must be {n} x {n}, got {P.shape}")
        self._x, self._P = x, P
        self._pending_gain: tuple[np.ndarray, np.ndarray] | None = None
        self._skipped = 0

    # ------------------------------------------------------------------ filter
    def predict(self, w: np.ndarray) -> np.ndarray:
        """Propagate the estimate over one sample with input ``w``; return ``x(k+1|k)`` (copy).

        Raises
        ------
        ParameterError
            The transition returns arrays of the wrong shape.
        SimulationError
            The transition returns non-finite values (the model diverged).
        """
        self._finish_update()
        x_next, F = self._f(self._x, np.asarray(w, dtype=float))
        x_next = np.asarray(x_next, dtype=float)
        F = np.asarray(F, dtype=float)
        n = self.settings.n_x
        if x_next.shape != (n,) or F.shape != (n, n):
            raise ParameterError(
                f"transition must return x_next of shape ({n},) and F of shape ({n}, {n}), "
                f"got {x_next.shape} and {F.shape}"
            )
        if not (np.all(np.isfinite(x_next)) and np.all(np.isfinite(F))):
            raise SimulationError("EKF prediction is not finite: the process model diverged")
        covariance_prediction(self._P, np.ascontiguousarray(F), self._Q, self._work)
        self._x = x_next
        return x_next.copy()

    def update(self, y: np.ndarray, defer_covariance: bool | None = None) -> EKFUpdate:
        """Correct the estimate with the measurement ``y`` (Joseph-form covariance update).

        With ``defer_covariance`` the covariance update (the costly part) is postponed to the
        next :meth:`predict` or :attr:`covariance`, so that a controller gets the estimate
        sooner; the result is the same. The reported trace is then ``tr P − tr(K S Kᵀ)``.
        ``None`` takes the filter's default (its constructor's ``defer_covariance``).

        Returns
        -------
        EKFUpdate
            Posterior estimate, innovation, its covariance, NIS and trace of ``P``. A non-finite
            measurement or a non-positive-definite ``S`` skips the update (``skipped=True``,
            counted in :attr:`skipped_updates`) instead of raising.

        Raises
        ------
        ParameterError
            ``y`` or the measurement model's output has the wrong shape.
        """
        self._finish_update()
        if defer_covariance is None:
            defer_covariance = self._defer
        n, m = self.settings.n_x, self.settings.n_y
        y = np.asarray(y, dtype=float).reshape(-1)
        y_hat, H = self._h(self._x)
        y_hat = np.asarray(y_hat, dtype=float).reshape(-1)
        H = np.asarray(H, dtype=float)
        if y.shape != (m,) or y_hat.shape != (m,) or H.shape != (m, n):
            raise ParameterError(
                f"measurement must have {m} entries and H shape ({m}, {n}), got y {y.shape}, "
                f"h(x) {y_hat.shape}, H {H.shape}"
            )
        K, nu, S = np.empty((n, m)), np.empty(m), np.empty((m, m))
        x_post = np.empty(n)
        status, nis, trace_drop = measurement_update(self._x, self._P, y, y_hat, H, self._R,
                                                     x_post, K, nu, S)  # fmt: skip
        if status != UPDATE_OK:
            return self._skip(nu, S)
        self._x = x_post
        self._pending_gain = (K, H)
        if defer_covariance:
            trace = float(np.trace(self._P)) - trace_drop  # K S Kᵀ = K (P Hᵀ)ᵀ
        else:
            self._finish_update()
            trace = float(np.trace(self._P))
        return EKFUpdate(x_post.copy(), nu, S, nis, trace)

    def _finish_update(self) -> None:
        """Apply a pending Joseph-form covariance update ``(I − KH) P (I − KH)ᵀ + K R Kᵀ``."""
        if self._pending_gain is None:
            return
        K, H = self._pending_gain
        self._pending_gain = None
        joseph_update(self._P, K, np.ascontiguousarray(H), self._R)

    def step(self, w: np.ndarray, y: np.ndarray) -> EKFUpdate:
        """``predict(w)`` then ``update(y)``: ``w`` is the input held over the last sample."""
        self.predict(w)
        return self.update(y)

    def _skip(self, nu: np.ndarray, S: np.ndarray) -> EKFUpdate:
        self._skipped += 1
        return EKFUpdate(self._x.copy(), nu, S, float("nan"), float(np.trace(self._P)), True)
