"""The plan tabulated every sample time: the states to track and the computed torque.

Row ``k`` holds the sample at ``k·Ts`` of the planned motion (optionally shaped by an input
shaper), with the links' quasi-static bending along it and the rigid-body computed torque
(:func:`~flexlink.dynamics.quasi_static.quasi_static_motion`); past the end of the plan the last
row holds. The baselines track it, and the bending compensation shifts the MPC's reference by it.
"""

from __future__ import annotations

import numpy as np

from flexlink.control.input_shaping import Shaper
from flexlink.dynamics import ERLSModel
from flexlink.dynamics.quasi_static import quasi_static_motion
from flexlink.planning import Trajectory
from flexlink.validation import positive

__all__ = ["PlannedMotion"]


class PlannedMotion:
    """The plan tabulated every ``Ts``: the state to track and the computed torque.

    Row ``k`` holds the sample at ``k·Ts``; past the end of the plan the last row holds.

    Parameters
    ----------
    model
        The controller's model.
    trajectory
        The planned joint motion.
    Ts
        Sample time, s.
    shaper
        An input shaper applied to the plan, or ``None``.
    advance
        Advance the shaped plan by the shaper's centroid (:meth:`Shaper.apply`).
    """

    def __init__(
        self,
        model: ERLSModel,
        trajectory: Trajectory,
        Ts: float,
        shaper: Shaper | None = None,
        advance: bool = True,
    ) -> None:
        positive(Ts, "Ts")
        lag = shaper.duration_s if shaper is not None else 0.0
        n = int(np.ceil((trajectory.duration_s + lag) / Ts)) + 2
        t = np.arange(n) * Ts
        self._t = t
        if shaper is None:
            s = trajectory.sample(t)
            q, qd, qdd = s.q, s.qd, s.qdd
        else:
            q, qd, qdd = shaper.apply(trajectory, t, advance)
        motion = quasi_static_motion(model, q, qd, qdd)
        self.state = np.column_stack((motion.u, q, np.zeros_like(motion.u), qd))
        """The planned states ``[u, q, 0, q̇]`` with the quasi-static bending ``u``, (N, n_x)."""
        self.torque = motion.tau
        """The rigid-body computed torque, N m, (N, n_q)."""

    def row(self, k: int) -> int:
        """The table row of step ``k``."""
        return min(k, self.torque.shape[0] - 1)

    @property
    def times(self) -> np.ndarray:
        """Times of the rows, s."""
        return self._t
