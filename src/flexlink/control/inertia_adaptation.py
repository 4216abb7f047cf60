"""The rig's inertia error, estimated from the motor torques and added at the motors.

Nobody knows a rig's link masses or payload to better than about 10 %. Under such an error the
rig needs more (or less) torque than the controller's model to follow the plan, and a loop
that predicts with the model lags (or leads) the plan: ≈ 0.09° with the masses 20 % off. Its
integral action removes a constant disturbance, not one that follows the motion's
accelerations.

:class:`InertiaAdaptation` estimates, per motor ``j``, the fraction ``θ_j`` by which the torque
the motors apply exceeds the plan's computed torque ``τ_p`` (the controller's model's, with the
inertia of the changing bending: :meth:`~flexlink.planning.planned_motion.PlannedMotion.
flexible_torque`, which is what the loop applies on the model's own rig; with the bending
compensation, plus the torque of the reference's crank shift,
:meth:`~flexlink.planning.bending_compensation.BendingCompensation.shift_torque`): the weighted
least-squares fit of ``τ_j(k) − τ_p,j(k) ≈ θ_j τ_p,j(k)``. The fit forgets in proportion to
the excitation, by ``e`` over ``memory_s`` of the plan's mean-square torque: at rest nothing is
learnt and nothing is forgotten. The motors then get ``w + θ̂ ⊙ τ_p(k)`` for the controller's
``w``, and the estimator is told ``w``: the rig moves under that torque as the model does under
``w``, so the controller's predictions and the estimator's model hold again. (Telling the
estimator the motors' torque instead lost the heavy and the light rigs: its model then runs
ahead of them.)

The fit needs no model of the loop: whatever ``θ̂`` is, the loop makes the rig follow the plan
closely, so the torque the motors apply is the torque the rig needs. The vibration in the
torques (15 Hz and above) does not correlate with the plan's torque (about 1 Hz) over the
memory. A prior (:data:`PRIOR_WEIGHT`) keeps the estimate near 0 until the motion says
otherwise, it stays within ``±limit``, and the motors get nothing of it within
:data:`DEAD_ZONE`. An EKF estimating ``θ`` with the state instead was lost on the softer rigs:
it took their slower vibration for an inertia error.
"""

from __future__ import annotations

import numpy as np

from flexlink.validation import positive

__all__ = ["DEAD_ZONE", "PRIOR_WEIGHT", "InertiaAdaptation"]

DEAD_ZONE = 0.02
"""Estimated fractions within this of 0 are taken as 0: the spread of the fit on the model's
own rig."""

PRIOR_WEIGHT = 0.15
"""The prior of the fit: as if the memory held, with ``θ = 0``, this fraction of the plan's
mean-square torque."""


class InertiaAdaptation:
    """Least-squares estimate of the rig's inertia error and the torque that cancels it.

    Parameters
    ----------
    planned_torque
        The plan's computed torque every sample, N m, shape (N, n_q); the last row holds past
        the end of the plan.
    Ts
        Sample time, s.
    memory_s
        The fit's memory, s of the plan's mean-square torque.
    limit
        Bound on each estimated fraction.
    """

    def __init__(
        self, planned_torque: np.ndarray, Ts: float, memory_s: float, limit: float = 0.5
    ) -> None:
        self._torque = np.asarray(planned_torque, dtype=float)
        n_q = self._torque.shape[1]
        self._samples = positive(memory_s, "memory_s") / positive(Ts, "Ts")
        moving = np.any(self._torque != self._torque[-1], axis=1)
        square = self._torque[moving] ** 2 if moving.any() else np.zeros((1, n_q))
        self._mean_square = square.mean(axis=0) + np.finfo(float).tiny
        self._prior = PRIOR_WEIGHT * self._mean_square * self._samples
        self._limit = positive(limit, "limit")
        self._sxx = np.zeros(n_q)
        self._sxy = np.zeros(n_q)
        self.theta = np.zeros(n_q)
        """The estimated fractions ``θ̂``, one per motor."""

    def planned_torque(self, k: int) -> np.ndarray:
        """The plan's computed torque at sample ``k``, N m."""
        return self._torque[min(k, self._torque.shape[0] - 1)]

    def correction(self, k: int, substeps: int = 1) -> np.ndarray:
        """The torque added at the motors over sample ``k``, ``θ̂ ⊙ τ_p``, N m, one row per
        sub-interval: ``τ_p`` interpolated at their midpoints, so that the added torque steps
        by no more than the plan moves in a sub-interval."""
        used = np.sign(self.theta) * np.maximum(np.abs(self.theta) - DEAD_ZONE, 0.0)
        a, b = self.planned_torque(k), self.planned_torque(k + 1)
        s = (np.arange(substeps) + 0.5)[:, None] / substeps
        return used * (a + s * (b - a))

    def update(self, k: int, applied: np.ndarray) -> None:
        """Fit the torque the motors ``applied`` over sample ``k`` (their mean, N m)."""
        p = self.planned_torque(k)
        forget = np.exp(-(p * p) / (self._mean_square * self._samples))
        self._sxx = forget * self._sxx + p * p
        self._sxy = forget * self._sxy + p * (applied - p)
        self.theta = np.clip(self._sxy / (self._sxx + self._prior), -self._limit, self._limit)
