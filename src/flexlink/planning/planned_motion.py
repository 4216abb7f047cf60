"""The plan tabulated every sample time: the states to track and the computed torque.

Row ``k`` holds the sample at ``k·Ts`` of the planned motion (optionally shaped by an input
shaper), with the links' quasi-static bending along it and the rigid-body computed torque
(:func:`~flexlink.dynamics.quasi_static.quasi_static_motion`); past the end of the plan the last
row holds. The baselines track it, and the bending compensation shifts the MPC's reference by it.

:meth:`PlannedMotion.flexible_torque` adds what the rigid torque leaves out: the inertia of the
bending as it changes along the motion. With the coupled mass matrix ``M_c(q)`` of the ERLS
equations, the accelerations ``a₀`` the model has at the planned state ``[u, q, u̇, q̇]`` under no
torque, and the planned accelerations ``a = [ü, q̈]`` (``u̇``, ``ü`` differentiated along the
table), the torque is the crank rows of ``M_c (a − a₀)`` (the torques act on the crank rows
only). On the paper's circle it differs from the rigid torque by up to 0.017 N m (3 %), a
fraction that grows with the square of the speed; it is what the loop applies on the drawing's
own rig (the rigid torque is 1.5 % short of it, correlated, on the 1 s circle and 4 % on the
0.6 s one). At the plan's ends, where the quasi-static bending starts and stops moving at a
finite rate, the bending's acceleration is an impulse the table cannot hold: it is left out
there, and the two torques agree.
"""

from __future__ import annotations

import numpy as np

from flexlink.dynamics import ERLSModel
from flexlink.dynamics.quasi_static import quasi_static_motion
from flexlink.planning.input_shaping import Shaper
from flexlink.planning.trajectory import Trajectory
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
        self._model, self._Ts, self._qdd = model, Ts, np.asarray(qdd).reshape(self.torque.shape)
        self._moving = (t > 0.0) & (t < trajectory.duration_s + lag)

    def flexible_torque(self) -> np.ndarray:
        """The computed torque with the inertia of the changing bending (module docstring),
        N m, (N, n_q)."""
        m, n_u, n_q = self._model, self._model.n_u, self._model.n_q
        x = self.state.copy()
        inside = np.flatnonzero(self._moving)
        rates = np.zeros((x.shape[0], n_u))
        accelerations = np.zeros((x.shape[0], n_u + n_q))
        if inside.size >= 3:
            u = x[inside, :n_u]
            rates[inside] = np.gradient(u, self._Ts, axis=0, edge_order=2)
            accelerations[inside, :n_u] = np.gradient(rates[inside], self._Ts, axis=0, edge_order=2)
        x[:, n_u + n_q : 2 * n_u + n_q] = rates
        accelerations[:, n_u:] = self._qdd
        torque = np.array(self.torque)
        zero = np.zeros(n_q)
        for k in inside:
            a0 = m.rhs(x[k], zero)[n_u + n_q :]
            mass = m.matrices(x[k, n_u : n_u + n_q])["mass"]
            torque[k] = (mass @ (accelerations[k] - a0))[n_u:]
        return torque

    def row(self, k: int) -> int:
        """The table row of step ``k``."""
        return min(k, self.torque.shape[0] - 1)

    @property
    def times(self) -> np.ndarray:
        """Times of the rows, s."""
        return self._t

    @property
    def moving(self) -> np.ndarray:
        """Whether each row lies strictly inside the motion (bool, (N,))."""
        return self._moving
