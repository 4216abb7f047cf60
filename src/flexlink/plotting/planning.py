"""Figures of a planned trajectory: the paper's Fig. 3a (Cartesian path) and the joint half of
Fig. 3b (crank angles against time), plus the joint velocity, acceleration and jerk profiles.

matplotlib is imported here only (lazily), figures render with the Agg canvas; every figure is
written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path as FilePath
from typing import TYPE_CHECKING

import numpy as np

from flexlink.plotting._save import save_png

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from flexlink.planning import Trajectory

__all__ = [
    "PLANNING_FIGURES",
    "plot_cartesian_path",
    "plot_joint_profiles",
    "plot_joint_trajectories",
    "save_planning_figures",
]


PLANNING_FIGURES: dict[str, str] = {
    "cartesian_path": "plan_cartesian_path.png",
    "joint_trajectories": "plan_joints.png",
    "joint_profiles": "plan_joint_profiles.png",
}
"""File name of each figure :func:`save_planning_figures` writes."""


def _figure(rows: int = 1, cols: int = 1, size: tuple[float, float] = (6.0, 4.5)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)  # render with Agg without touching pyplot's global backend
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def _save(fig: Figure, path: str | os.PathLike[str]) -> FilePath:
    return save_png(fig, FilePath(path), dpi=150, mode=0o644)  # creates the directory


def plot_cartesian_path(trajectory: Trajectory, path: str | os.PathLike[str]) -> FilePath:
    """Fig. 3a: the end-effector path in the plane, with the mechanism at the start pose."""
    fig, ax = _figure(size=(5.5, 5.5))
    ax = ax[0, 0]
    s = np.linspace(0.0, 1.0, 721)
    exact = trajectory.path.point(s)
    t = np.linspace(0.0, trajectory.duration_s, 1001)
    ee = trajectory.end_effector(t)
    ax.plot(exact[:, 0], exact[:, 1], color="0.6", lw=3.0, label="geometric path")
    ax.plot(ee[:, 0], ee[:, 1], color="C0", lw=1.2, label="planned end-effector")
    via = trajectory.via.points_m
    ax.plot(via[:, 0], via[:, 1], "o", ms=3, color="C1", label=f"{len(via)} via-points")
    joints = trajectory.linkage.joint_positions(trajectory.sample(0.0).q)
    for chain in (("A", "B", "C"), ("E", "D", "C")):
        if all(j in joints for j in chain):
            xy = np.array([joints[j] for j in chain])
            ax.plot(xy[:, 0], xy[:, 1], "-o", color="k", lw=1.0, ms=3)
    ax.plot([], [], "-o", color="k", lw=1.0, ms=3, label="mechanism at t = 0")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    dev = trajectory.path_deviation.max_m
    ax.set_title(f"Cartesian path (max deviation {dev * 1e6:.2f} µm)")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_joint_trajectories(trajectory: Trajectory, path: str | os.PathLike[str]) -> FilePath:
    """Joint half of Fig. 3b: crank angles q1, q2 (deg) against time, via-points marked."""
    fig, axes = _figure(trajectory.n_q, 1, size=(6.5, 2.2 * trajectory.n_q + 0.6))
    t = np.linspace(0.0, trajectory.duration_s, 1001)
    q = np.degrees(trajectory.sample(t).q)
    qv = np.degrees(trajectory.via.q_rad)
    for j in range(trajectory.n_q):
        ax = axes[j, 0]
        ax.plot(t, q[:, j], color=f"C{j}")
        ax.plot(trajectory.via_times_s, qv[:, j], "o", ms=3, color="0.3")
        ax.set_ylabel(f"q{j + 1} [deg]")
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    axes[0, 0].set_title(
        f"{trajectory.info.primitive} trajectory, duration {trajectory.duration_s:.3f} s"
    )
    return _save(fig, path)


def plot_joint_profiles(trajectory: Trajectory, path: str | os.PathLike[str]) -> FilePath:
    """Joint velocity, acceleration and jerk against time, with the bounds dashed."""
    fig, axes = _figure(3, 1, size=(6.5, 7.0))
    t = np.linspace(0.0, trajectory.duration_s, 2001)
    smp = trajectory.sample(t)
    data = (smp.qd, smp.qdd, smp.qddd)
    labels = ("velocity [rad/s]", "acceleration [rad/s²]", "jerk [rad/s³]")
    for k, (y, label) in enumerate(zip(data, labels, strict=True)):
        ax = axes[k, 0]
        for j in range(trajectory.n_q):
            ax.plot(t, y[:, j], color=f"C{j}", label=f"q{j + 1}")
            b = trajectory.info.bounds[k, j]
            ax.axhline(b, color=f"C{j}", ls="--", lw=0.8)
            ax.axhline(-b, color=f"C{j}", ls="--", lw=0.8)
        peak = np.abs(y).max()
        ax.set_ylim(-1.3 * peak, 1.3 * peak)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    return _save(fig, path)


def save_planning_figures(
    trajectory: Trajectory, directory: str | os.PathLike[str]
) -> dict[str, FilePath]:
    """Write the three planning figures into ``directory``; return their paths by name.

    The file names are those of :data:`PLANNING_FIGURES`.
    """
    d = FilePath(directory)
    plots = {
        "cartesian_path": plot_cartesian_path,
        "joint_trajectories": plot_joint_trajectories,
        "joint_profiles": plot_joint_profiles,
    }
    return {name: plots[name](trajectory, d / file) for name, file in PLANNING_FIGURES.items()}
