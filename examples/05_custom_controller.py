"""Your own controller on the paper's plant, next to the paper's MPC, through the one runner.

Run: ``python examples/05_custom_controller.py``. A controller is any object with ``horizon``,
``reset(x0, w0)`` and ``step(x_hat, reference) -> (torque, info)`` (the step protocol of
``flexlink.control.protocol``). In an experiment file it is named by import path::

    [controller]
    kind = "my_package.my_module:CrankPD"    # built as CrankPD(experiment, **options)
    options = { kp = 1.0, kd = 0.005 }
"""

from __future__ import annotations

import numpy as np

from flexlink import Experiment

DURATION_S = 0.2


class CrankPD:
    """Decentralised PD on the estimated crank angles, the plan's slope as the speed reference.

    Collocated, so stable on any flexible arm in continuous time; at a 1 ms sample its damping
    gain must stay below 2 J / Ts, where J is what a torque step accelerates first: the hub and
    the first few millimetres of the crank (``dq̈/dτ`` ≈ 2·10⁴ rad/s² per N m here).
    """

    horizon = 2  # rows of the reference preview each step needs

    def __init__(self, experiment: Experiment, kp: float = 1.0, kd: float = 0.005) -> None:
        model = experiment.prediction
        self.n_u, self.n_q, self.Ts = model.n_u, model.n_q, experiment.loop.Ts_s
        self.kp, self.kd = kp, kd
        self.bounds = experiment.loop.torque_bounds

    def reset(self, x0: np.ndarray, w0: np.ndarray) -> None:
        """Nothing to forget: the law has no memory."""

    def step(self, x_hat: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, None]:
        """``kp (q_ref − q̂) + kd (q̇_ref − q̂̇)``, within the torque bounds."""
        n_u, n_q = self.n_u, self.n_q
        q, qd = x_hat[n_u : n_u + n_q], x_hat[2 * n_u + n_q :]
        qd_ref = (reference[1, :n_q] - reference[0, :n_q]) / self.Ts
        torque = self.kp * (reference[0, :n_q] - q) + self.kd * (qd_ref - qd)
        return np.clip(torque, *self.bounds), None


def main() -> None:
    """Run both controllers for the first 0.2 s of the paper's circle; print their errors."""
    experiment = Experiment.load("paper")
    for name, controller in (("paper's MPC", None), ("crank PD", CrankPD(experiment))):
        m = experiment.run(duration=DURATION_S, controller=controller).metrics
        joint = ", ".join(f"{v:.3f}" for v in m["joint_error_max_deg"])
        print(
            f"{name:12s} joint errors max {joint} deg, end-effector "
            f"{m['cartesian_error_max_mm']:.2f} mm, torque max {max(m['torque_max_Nm']):.2f} N m"
        )
    print("The PD cannot track this arm: its gains are bounded by the hub's tiny inertia, while")
    print("the MPC predicts the whole flexible structure over its horizon.")


if __name__ == "__main__":
    main()
