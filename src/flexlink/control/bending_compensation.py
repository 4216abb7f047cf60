"""The controller's reference with the links' predicted bending pre-compensated.

Tracking the planned crank angles exactly still leaves the end-effector off the path by the
links' bending under the motion's inertial loads (≈ 1 mm on the paper's circle, against
≈ 0.01 mm from the joint errors). :class:`BendingCompensation` predicts that bending along the
plan with the controller's model (:func:`~flexlink.dynamics.quasi_static.quasi_static_motion`)
and shifts the reference so that the bent mechanism's end-effector lies on the path:

* crank angles ``q*(t) = q(t) − S_C(q(t))⁻¹ u_C(t)``, with ``S_C = ∂C/∂q`` the end-effector
  sensitivity and ``u_C`` the predicted elastic displacement of the end-effector joint;
* penalised elastic outputs ``c(q(t)) · u(t)`` (the predicted bending) instead of zero, so that
  their weight acts on the vibration about it only.

The correction is first order in the bending (``u`` at the shifted motion differs from ``u`` at
the planned one by second-order terms).
"""

from __future__ import annotations

import numpy as np

from flexlink.dynamics import ERLSModel
from flexlink.dynamics.quasi_static import quasi_static_motion
from flexlink.planning import Trajectory
from flexlink.validation import positive

__all__ = ["BendingCompensation"]


class BendingCompensation:
    """Reference rows ``[q*, c·u]`` along a plan, tabulated every ``Ts`` (module docstring).

    Parameters
    ----------
    model
        The controller's model.
    trajectory
        The planned joint motion.
    Ts
        Sample time of the table, s.
    penalised
        Names of the penalised elastic outputs (columns after the crank angles).
    elastic_unit_m
        Unit of the elastic outputs (their rows are divided by it).
    shift_cranks
        Shift the crank angles (off: the planned ones, for a controller whose crank outputs
        already see the end-effector's bending).
    """

    def __init__(
        self,
        model: ERLSModel,
        trajectory: Trajectory,
        Ts: float,
        penalised: tuple[str, ...],
        elastic_unit_m: float = 1.0,
        shift_cranks: bool = True,
    ) -> None:
        positive(Ts, "Ts")
        n = int(np.ceil(trajectory.duration_s / Ts)) + 1
        self._t = np.arange(n) * Ts
        s = trajectory.sample(self._t)
        motion = quasi_static_motion(model, s.q, s.qd, s.qdd)
        ee = model.mechanism.end_effector
        u_ee = motion.u[:, [model.dofs.free_index(f"{ee}.{axis}") for axis in "xy"]]
        table = np.empty((n, model.n_q + len(penalised)))
        for k in range(n):
            s_c = model.linkage.end_effector_sensitivity(s.q[k])
            table[k, : model.n_q] = s.q[k] - np.linalg.solve(s_c, u_ee[k]) * shift_cranks
            for i, name in enumerate(penalised):
                table[k, model.n_q + i] = model.output_row(name, s.q[k]) @ motion.u[k]
        table[:, model.n_q :] /= elastic_unit_m
        self._table = table
        self.torque = motion.tau
        """The rigid-body computed torque at the table's times, N m, shape (N, n_q)."""

    @property
    def times(self) -> np.ndarray:
        """Times of the table's rows, s."""
        return self._t

    def rows(self, t: np.ndarray) -> np.ndarray:
        """Reference rows at the times ``t`` (s), shape (len(t), n_z); held outside the plan."""
        t = np.asarray(t, dtype=float).reshape(-1)
        return np.column_stack([np.interp(t, self._t, col) for col in self._table.T])
