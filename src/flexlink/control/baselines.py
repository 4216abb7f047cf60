"""Baseline controllers for the same plant, sensors and estimator as the MPC.

* :class:`PDFeedforward`: decentralised PD on the crank angles with the rigid-body computed
  torque of the plan as feedforward (the industrial standard); with a
  :class:`~flexlink.planning.input_shaping.Shaper` it tracks the shaped plan instead (input
  shaping with PD).
* :class:`LinearQuadratic`: LQR from the discrete Riccati equation on the runner's linearised,
  discretised model, around the planned state (the plan with its quasi-static bending) with the
  computed torque as feedforward; with the EKF as its estimator, LQG.

Both follow the step protocol of :mod:`flexlink.control.protocol`. They track the planned motion
tabulated every ``Ts`` from their reset on (the ``k``-th step after a reset is the sample at
``k·Ts``), so the preview the runner passes them is not used.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.linalg

from flexlink.control.riccati import riccati_iteration
from flexlink.dynamics import ERLSModel
from flexlink.errors import ParameterError
from flexlink.planning import Trajectory
from flexlink.planning.input_shaping import Shaper
from flexlink.planning.planned_motion import PlannedMotion
from flexlink.validation import non_negative, positive

__all__ = [
    "RICCATI_FIRST_ITERATIONS",
    "RICCATI_ITERATIONS",
    "LinearQuadratic",
    "PDFeedforward",
]

RICCATI_ITERATIONS = 200
"""Most Riccati iterations per model refresh of :class:`LinearQuadratic`."""
RICCATI_FIRST_ITERATIONS = 20_000
"""Most Riccati iterations for the first gain, when the direct solver fails."""


def _feedback(P: np.ndarray, Ad: np.ndarray, Bd: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The LQR gain ``(R + BᵀPB)⁻¹ BᵀPA`` of a Riccati solution ``P``."""
    BtP = Bd.T @ P
    return np.linalg.solve(R + BtP @ Bd, BtP @ Ad)


class PDFeedforward:
    """Decentralised PD with computed-torque feedforward, optionally on a shaped plan.

    ``τ = τ_ff(k) + k_p (q_ref(k) − q̂) + k_d (q̇_ref(k) − q̂̇)``, clipped into the torque bounds.

    Parameters
    ----------
    model
        The controller's model (for the computed torque).
    trajectory
        The planned joint motion.
    Ts
        Sample time, s.
    kp_Nm_rad, kd_Nms_rad
        Proportional and derivative gains, the same on each motor.
    torque_bounds_Nm
        ``(min, max)`` torque of each motor.
    feedforward
        Add the computed torque (off: PD alone).
    shaper
        An input shaper applied to the plan, or ``None``.
    advance
        Advance the shaped plan by the shaper's centroid (:meth:`Shaper.apply`).
    """

    horizon = 1

    def __init__(
        self,
        model: ERLSModel,
        trajectory: Trajectory,
        Ts: float,
        kp_Nm_rad: float,
        kd_Nms_rad: float,
        torque_bounds_Nm: tuple[float, float],
        feedforward: bool = True,
        shaper: Shaper | None = None,
        advance: bool = True,
    ) -> None:
        self.kp = non_negative(kp_Nm_rad, "kp_Nm_rad")
        self.kd = non_negative(kd_Nms_rad, "kd_Nms_rad")
        self.plan = PlannedMotion(model, trajectory, Ts, shaper, advance)
        self.feedforward = bool(feedforward)
        self.bounds = torque_bounds_Nm
        self._q = slice(model.n_u, model.n_u + model.n_q)
        self._qd = slice(2 * model.n_u + model.n_q, model.n_x)
        self._k = 0

    def reset(self, x0: np.ndarray, w0: np.ndarray) -> None:
        """Start again at the first sample of the plan."""
        self._k = 0

    def step(self, x_hat: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, None]:
        """The torque of this sample (the preview is not used)."""
        i = self.plan.row(self._k)
        self._k += 1
        ref = self.plan.state[i]
        w = self.kp * (ref[self._q] - x_hat[self._q]) + self.kd * (ref[self._qd] - x_hat[self._qd])
        if self.feedforward:
            w = w + self.plan.torque[i]
        return np.clip(w, *self.bounds), None


class LinearQuadratic:
    """LQR on the linearised model around the planned state, with computed-torque feedforward.

    ``τ = τ_ff(k) − K (x̂ − x_ref(k))``, clipped into the torque bounds, with ``K`` the gain of the
    discrete Riccati equation for ``Σ ‖z‖²_W + r ‖τ − τ_ff‖²``, ``z = C_z x`` the controlled
    outputs (crank angles and penalised elastic outputs, weights ``W``) plus
    ``state_weight · ‖x‖²``. The gain is recomputed at every model the runner prepares; the first
    comes from the model linearised at rest at the start of the plan.

    Parameters
    ----------
    model
        The controller's model.
    trajectory
        The planned joint motion.
    Ts
        Sample time, s.
    output_weights
        ``W``: one weight per controlled output (crank angles per rad², elastic outputs per m²).
    linearize
        ``linearize(x, w)``: the discretised model (``Ad``, ``Bd``, ``C_z``) at a state and
        torque, as the runner prepares them (e.g.
        :meth:`~flexlink.simulation.prediction.PredictionModel.compute`); called once, at the
        start of the plan.
    input_weight
        ``r``, per (N m)².
    torque_bounds_Nm
        ``(min, max)`` torque of each motor.
    state_weight
        A small weight on every state, which keeps the Riccati equation well posed.
    """

    horizon = 1

    def __init__(
        self,
        model: ERLSModel,
        trajectory: Trajectory,
        Ts: float,
        output_weights: np.ndarray,
        linearize: Callable[[np.ndarray, np.ndarray], Any],
        input_weight: float,
        torque_bounds_Nm: tuple[float, float],
        state_weight: float = 1e-9,
    ) -> None:
        self.r = positive(input_weight, "input_weight")
        self.state_weight = non_negative(state_weight, "state_weight")
        self.Ts = positive(Ts, "Ts")
        self.plan = PlannedMotion(model, trajectory, Ts)
        self.bounds = torque_bounds_Nm
        first = linearize(self.plan.state[0], self.plan.torque[0])
        n_z = first.C_z.shape[0]
        self.weights = np.asarray(output_weights, dtype=float).reshape(-1)
        if self.weights.size != n_z or np.any(self.weights < 0):
            raise ParameterError(
                f"output_weights must be {n_z} non-negative numbers, one per output"
            )
        Q, R = self._weights(first)
        try:
            self._P = scipy.linalg.solve_discrete_are(first.Ad, first.Bd, Q, R)
        except (ValueError, np.linalg.LinAlgError):  # too ill-conditioned: iterate from Q
            self._P = riccati_iteration(first.Ad, first.Bd, Q, R, Q, RICCATI_FIRST_ITERATIONS)
        self.gain = _feedback(self._P, first.Ad, first.Bd, R)
        self._k = 0

    def _weights(self, lin: Any) -> tuple[np.ndarray, np.ndarray]:
        """``Q`` on the states of ``lin`` (from its ``C_z``) and ``R`` on its inputs."""
        C_z = lin.C_z
        Q = C_z.T @ (self.weights[:, None] * C_z) + self.state_weight * np.eye(lin.Ad.shape[0])
        return Q, self.r * np.eye(lin.Bd.shape[1])

    def prepare_model(self, linearization: Any) -> tuple[np.ndarray, np.ndarray]:
        """The Riccati solution and gain of a new model (``Ad``, ``Bd``, ``C_z``).

        The Riccati equation is iterated from the current solution until it settles (the
        generalised-Schur solver of the first gain fails on some configurations of the
        52-state model: it is too ill-conditioned); nothing changes here.
        """
        Ad, Bd = linearization.Ad, linearization.Bd
        Q, R = self._weights(linearization)
        P = riccati_iteration(Ad, Bd, Q, R, self._P, RICCATI_ITERATIONS)
        return P, _feedback(P, Ad, Bd, R)

    def set_prepared(self, prepared: tuple[np.ndarray, np.ndarray]) -> None:
        """Use a Riccati solution and gain from :meth:`prepare_model`."""
        self._P, self.gain = prepared

    def reset(self, x0: np.ndarray, w0: np.ndarray) -> None:
        """Start again at the first sample of the plan."""
        self._k = 0

    def step(self, x_hat: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, None]:
        """The torque of this sample (the preview is not used)."""
        i = self.plan.row(self._k)
        self._k += 1
        w = self.plan.torque[i] - self.gain @ (x_hat - self.plan.state[i])
        return np.clip(w, *self.bounds), None
