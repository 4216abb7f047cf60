"""Minimum time-jerk trajectories: the paper's circle and a straight line.

Run: ``python examples/02_planning.py``.
"""

from __future__ import annotations

import numpy as np

from flexlink.planning import PlannerSettings, Segment, Trajectory, plan, plan_paper_circle


def describe(name: str, trajectory: Trajectory) -> None:
    """Print the duration, the kinematic peaks and the path deviation of a trajectory."""
    info = trajectory.info
    peaks = np.degrees(info.peaks)  # rows |q̇|, |q̈|, |q⃛| per crank
    deviation = trajectory.path_deviation
    print(
        f"{name}: duration {trajectory.duration_s:.3f} s, planned in {info.planning_time_s:.2f} s"
    )
    print(
        f"  peak crank speeds {peaks[0].round(1)} deg/s, accelerations {peaks[1].round(0)} deg/s²"
    )
    print(f"  largest deviation from the path {1e6 * deviation.max_m:.3f} µm")


def main() -> None:
    """Plan both paths and sample the circle's reference as the MPC sees it."""
    circle = plan_paper_circle()
    describe("paper circle (r = 0.10 m)", circle)
    ref = circle.sample(0.3)
    print(f"  at t = 0.3 s: q = {np.degrees(ref.q).round(3)} deg")
    ee = circle.cartesian(0.3)
    speed = np.linalg.norm(ee.velocity_m_s)
    print(f"  end-effector {ee.position_m.round(4)} m, speed {speed:.3f} m/s")
    horizon = circle.preview(0.3, 5, 1e-3)  # the next 5 samples of a 1 kHz MPC
    print(f"  preview of 5 samples: q1 = {np.degrees(horizon.q[:, 0]).round(3)} deg")

    line = plan(Segment((0.10, 0.48), (0.22, 0.55)), PlannerSettings(n_via=11))
    describe("straight line (0.14 m)", line)


if __name__ == "__main__":
    main()
