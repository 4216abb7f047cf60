"""Figures of a closed-loop run that correspond to the paper's Figs. 3a, 3b, 4a, 4b, 5a and 5b.

All quantities are those of the **true plant** (see :mod:`flexlink.results.metrics`):

* ``fig3a_cartesian_path.png``: planned end-effector path and the true one (ERLS + elastic), mm;
* ``fig3b_joint_angles.png``: planned and true crank angles (deg) and the joint errors (deg);
* ``fig4a_elastic_displacements.png``: the two penalised elastic displacements (mm);
* ``fig4b_torques.png``: the motor torques (N m);
* ``fig5a_sensitivity.png``: the four coefficients of ``S_C(q) = ∂C/∂q`` along the run (m/rad);
* ``fig5b_end_effector_error.png``: planned minus true end-effector position, x, y and norm (mm).

A vertical dotted line marks the end of the planned motion. PNGs are written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from flexlink.dynamics import ERLSModel
from flexlink.errors import KinematicsError
from flexlink.planning import Trajectory
from flexlink.plotting._save import save_png
from flexlink.results.metrics import end_effector_true, penalised_outputs_true
from flexlink.simulation.closed_loop import ClosedLoopResult

__all__ = ["FIGURE_FILES", "paper_figures"]

FIGURE_FILES = {
    "3a": "fig3a_cartesian_path.png",
    "3b": "fig3b_joint_angles.png",
    "4a": "fig4a_elastic_displacements.png",
    "4b": "fig4b_torques.png",
    "5a": "fig5a_sensitivity.png",
    "5b": "fig5b_end_effector_error.png",
}
"""File name of each figure, by the paper's figure number."""


def _save(fig: Figure, target: Path) -> Path:
    """Write ``fig`` as PNG to ``target`` atomically and close it."""
    return save_png(fig, target, dpi=120, close=True)


def _mark_end(ax: Axes, t_end: float, t: np.ndarray) -> None:
    if t.size and t[-1] > t_end:
        ax.axvline(t_end, color="0.4", linestyle=":", linewidth=1.0)
    ax.grid(True, alpha=0.3)


def _sensitivity(plant: ERLSModel, q: np.ndarray) -> np.ndarray:
    """``S_C`` at every sample, ``(N, 2, n_q)``; NaN where the linkage is (near) singular."""
    out = np.full((q.shape[0], 2, plant.n_q), np.nan)
    for k, qk in enumerate(q):
        try:
            out[k] = plant.linkage.end_effector_sensitivity(qk)
        except KinematicsError:
            continue
    return out


def paper_figures(
    result: ClosedLoopResult,
    plant: ERLSModel,
    trajectory: Trajectory,
    out_dir: str | os.PathLike[str],
) -> list[Path]:
    """Write the six figures of the paper's experiment for ``result`` into ``out_dir``.

    Parameters
    ----------
    result
        The recorded closed-loop run (complete or not).
    plant
        The true plant model the run was simulated with.
    trajectory
        The planned trajectory.
    out_dir
        Directory for the PNGs (created if missing); file names in :data:`FIGURE_FILES`.

    Returns
    -------
    list of pathlib.Path
        The files written, in the order 3a, 3b, 4a, 4b, 5a, 5b.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(result.t, dtype=float)
    n, n_q = t.size, plant.n_q
    t_end = float(trajectory.duration_s)
    q_true = plant.split(np.asarray(result.x_true, dtype=float).reshape(n, plant.n_x))[1]
    q_ref = np.asarray(result.q_ref, dtype=float).reshape(n, n_q)
    tau = np.asarray(result.tau, dtype=float).reshape(n, n_q)
    ee_true = end_effector_true(result, plant)
    ee_ref = (
        np.asarray(trajectory.end_effector(t), dtype=float).reshape(-1, 2)
        if n
        else np.zeros((0, 2))
    )
    suffix = "" if result.completed else " (incomplete run)"
    written: list[Path] = []

    def _finish(ax: Axes, ylabel: str, title: str) -> None:
        """Label a single panel against time, mark the end of the motion, legend and title."""
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        _mark_end(ax, t_end, t)
        ax.legend(loc="best")
        ax.set_title(title + suffix)

    # Fig. 3a: Cartesian path
    fig, ax = plt.subplots(figsize=(6, 6), layout="constrained")
    path = np.asarray(trajectory.end_effector(np.linspace(0.0, t_end, 400)), dtype=float)
    ax.plot(1e3 * path[:, 0], 1e3 * path[:, 1], "k--", lw=1.0, label="planned path")
    ax.plot(1e3 * ee_true[:, 0], 1e3 * ee_true[:, 1], lw=1.2, label="true end-effector")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    ax.set_title("Fig. 3a: end-effector path" + suffix)
    written.append(_save(fig, out / FIGURE_FILES["3a"]))

    # Fig. 3b: joint angles and errors
    fig, (ax_q, ax_e) = plt.subplots(2, 1, sharex=True, figsize=(7.5, 6), layout="constrained")
    for j in range(n_q):
        (line,) = ax_q.plot(t, np.degrees(q_ref[:, j]), "--", lw=1.0, label=f"q{j + 1} planned")
        ax_q.plot(t, np.degrees(q_true[:, j]), color=line.get_color(), label=f"q{j + 1} true")
        ax_e.plot(t, np.degrees(q_ref[:, j] - q_true[:, j]), label=f"e{j + 1}")
    ax_q.set_ylabel("crank angle [deg]")
    ax_e.set_ylabel("joint error (planned − true) [deg]")
    ax_e.set_xlabel("time [s]")
    for ax in (ax_q, ax_e):
        _mark_end(ax, t_end, t)
        ax.legend(loc="best")
    fig.suptitle("Fig. 3b: joint angles and joint errors" + suffix)
    written.append(_save(fig, out / FIGURE_FILES["3b"]))

    # Fig. 4a: penalised elastic displacements
    fig, ax = plt.subplots(figsize=(7.5, 4), layout="constrained")
    for name, values in penalised_outputs_true(result, plant).items():
        ax.plot(t, 1e3 * values, label=name)
    _finish(
        ax, "elastic displacement [mm]", "Fig. 4a: penalised elastic displacements (true plant)"
    )
    written.append(_save(fig, out / FIGURE_FILES["4a"]))

    # Fig. 4b: torques
    fig, ax = plt.subplots(figsize=(7.5, 4), layout="constrained")
    for j in range(n_q):
        ax.step(t, tau[:, j], where="post", label=f"τ{j + 1}")
    _finish(ax, "motor torque [N m]", "Fig. 4b: input torques")
    written.append(_save(fig, out / FIGURE_FILES["4b"]))

    # Fig. 5a: S_C coefficients
    fig, ax = plt.subplots(figsize=(7.5, 4), layout="constrained")
    s_c = _sensitivity(plant, q_true)
    for i, axis in enumerate("xy"):
        for j in range(n_q):
            ax.plot(t, s_c[:, i, j], label=f"∂C{axis}/∂q{j + 1}")
    _finish(ax, "S_C coefficient [m/rad]", "Fig. 5a: end-effector sensitivity S_C(q)")
    written.append(_save(fig, out / FIGURE_FILES["5a"]))

    # Fig. 5b: end-effector position error
    fig, ax = plt.subplots(figsize=(7.5, 4), layout="constrained")
    err_mm = 1e3 * (ee_ref - ee_true)
    ax.plot(t, err_mm[:, 0], label="x")
    ax.plot(t, err_mm[:, 1], label="y")
    ax.plot(t, np.linalg.norm(err_mm, axis=1), "k", lw=1.0, label="norm")
    _finish(ax, "planned − true position [mm]", "Fig. 5b: end-effector position error")
    written.append(_save(fig, out / FIGURE_FILES["5b"]))
    return written
