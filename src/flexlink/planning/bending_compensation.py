"""The controller's reference with the links' predicted bending pre-compensated.

Tracking the planned crank angles exactly still leaves the end-effector off the path by the
links' bending under the motion's inertial loads (≈ 1 mm on the paper's circle, against
≈ 0.01 mm from the joint errors). :class:`BendingCompensation` predicts that bending along the
plan with the controller's model (:class:`~flexlink.planning.planned_motion.PlannedMotion`)
and shifts the reference so that the bent mechanism's end-effector lies on the path:

* crank angles ``q*(t) = q(t) − S_C(q(t))⁻¹ u_C(t)``, with ``S_C = ∂C/∂q`` the end-effector
  sensitivity and ``u_C`` the predicted elastic displacement of the end-effector joint;
* penalised elastic outputs ``c(q(t)) · u(t)`` (the predicted bending) instead of zero, so that
  their weight acts on the vibration about it only.

The correction is first order in the bending (``u`` at the shifted motion differs from ``u`` at
the planned one by second-order terms). A fraction ``f < 1`` of the crank shift,
``q + f (q* − q)``, trades the end-effector's error against the cranks' distance from the rigid
plan; ``f = 0`` keeps the planned crank angles and only aims the elastic outputs' reference at
the predicted bending.
"""

from __future__ import annotations

import numpy as np

from flexlink.dynamics import ERLSModel
from flexlink.errors import ConfigurationError
from flexlink.planning.planned_motion import PlannedMotion
from flexlink.planning.trajectory import Trajectory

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
    crank_fraction
        Fraction ``f`` in [0, 1] of the crank shift applied (module docstring; 0: the planned
        angles, for instance for a controller whose crank outputs already see the
        end-effector's bending).
    planned_elastic
        Aim the penalised elastic outputs at the predicted bending (off: at zero).
    plan
        The plan tabulated with ``model`` every ``Ts``, if already built.
    """

    def __init__(
        self,
        model: ERLSModel,
        trajectory: Trajectory,
        Ts: float,
        penalised: tuple[str, ...],
        elastic_unit_m: float = 1.0,
        crank_fraction: float = 1.0,
        planned_elastic: bool = True,
        plan: PlannedMotion | None = None,
    ) -> None:
        if not 0.0 <= crank_fraction <= 1.0:
            raise ConfigurationError(f"crank_fraction must be in [0, 1], got {crank_fraction}")
        if plan is None:
            plan = PlannedMotion(model, trajectory, Ts)
        n_u, n_q = model.n_u, model.n_q
        u, q = plan.state[:, :n_u], plan.state[:, n_u : n_u + n_q]
        ee = model.mechanism.end_effector
        u_ee = u[:, [model.dofs.free_index(f"{ee}.{axis}") for axis in "xy"]]
        table = np.empty((q.shape[0], n_q + len(penalised)))
        for k in range(q.shape[0]):
            s_c = model.linkage.end_effector_sensitivity(q[k])
            table[k, :n_q] = q[k] - crank_fraction * np.linalg.solve(s_c, u_ee[k])
            for i, name in enumerate(penalised):
                table[k, n_q + i] = model.output_row(name, q[k]) @ u[k]
        table[:, n_q:] *= planned_elastic / elastic_unit_m
        self._t, self._table = plan.times, table
        self._shift_rates = np.gradient(table[:, :n_q] - q, plan.times, axis=0)
        self._trajectory = trajectory
        self._model, self._q, self._moving = model, q, plan.moving

    @property
    def times(self) -> np.ndarray:
        """Times of the table's rows, s."""
        return self._t

    def cranks(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The crank reference (rad) and its rate (rad/s) at the times ``t`` (s), each
        (len(t), n_q): the crank columns of :meth:`rows`; the rate is the plan's plus that of
        the shift, by differences of the table."""
        t = np.asarray(t, dtype=float).reshape(-1)
        n_q = self._shift_rates.shape[1]
        planned = np.reshape(self._trajectory.sample(t).qd, (t.size, n_q))
        return self.rows(t)[:, :n_q], planned + _interpolated(t, self._t, self._shift_rates)

    def shift_torque(self) -> np.ndarray:
        """The torque that gives the cranks the acceleration of their shift, per row, N m,
        (N, n_q): ``M_qq(q) δ̈`` with ``δ`` the crank shift and ``M_qq`` the cranks' block of
        the coupled mass matrix. Added to the plan's computed torque, it is the torque of the
        shifted reference to first order in the bending. ``δ̈`` is differenced within the
        motion only: where the shift starts and stops, at a finite rate, it is left out, as the
        bending's acceleration is in :meth:`PlannedMotion.flexible_torque`."""
        n_u, n_q = self._model.n_u, self._q.shape[1]
        torque = np.zeros((self._t.size, n_q))
        inside = np.flatnonzero(self._moving)
        if inside.size < 3:
            return torque
        shift = self._table[inside, :n_q] - self._q[inside]
        t = self._t[inside]
        rates = np.gradient(shift, t, axis=0, edge_order=2)
        accelerations = np.gradient(rates, t, axis=0, edge_order=2)
        for k, acceleration in zip(inside, accelerations, strict=True):
            mass = self._model.matrices(self._q[k])["mass"]
            torque[k] = mass[n_u:, n_u:] @ acceleration
        return torque

    def rows(self, t: np.ndarray) -> np.ndarray:
        """Reference rows at the times ``t`` (s), shape (len(t), n_z); held outside the plan."""
        return _interpolated(t, self._t, self._table)


def _interpolated(t: np.ndarray, times: np.ndarray, table: np.ndarray) -> np.ndarray:
    """The columns of ``table`` (rows at ``times``) interpolated at ``t``, held outside."""
    t = np.asarray(t, dtype=float).reshape(-1)
    return np.column_stack([np.interp(t, times, col) for col in table.T])
