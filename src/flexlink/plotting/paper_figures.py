"""Figures of a closed-loop run that correspond to the paper's Figs. 3a, 3b, 4a, 4b, 5a and 5b.

All quantities are those of the **true plant** (see :mod:`flexlink.results.metrics`):

* ``fig3a_cartesian_path.png``: planned end-effector path and the true one (ERLS + elastic), mm;
* ``fig3b_joint_angles.png``: the crank reference (the planned angles, shifted by the bending
  compensation if any) and the true crank angles (deg), and the joint errors (deg);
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
from flexlink.errors import ConfigurationError, KinematicsError
from flexlink.planning import Trajectory
from flexlink.plotting._save import save_png
from flexlink.results.metrics import end_effector_true, penalised_outputs_true
from flexlink.simulation.closed_loop import ClosedLoopResult

__all__ = ["FIGURE_FILES", "FIGURE_KINDS", "paper_figure", "paper_figures"]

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


FIGURE_KINDS = {
    "path": "3a",
    "joints": "3b",
    "elastic": "4a",
    "torques": "4b",
    "sensitivity": "5a",
    "end_effector_error": "5b",
}
"""Names of the figures (for :meth:`RunResult.plot`), by the paper's figure number."""


class _RunData:
    """The arrays of a run the figures draw, computed once."""

    def __init__(self, result: ClosedLoopResult, plant: ERLSModel, trajectory: Trajectory):
        self.result, self.plant, self.trajectory = result, plant, trajectory
        self.t = np.asarray(result.t, dtype=float)
        n, self.n_q = self.t.size, plant.n_q
        self.t_end = float(trajectory.duration_s)
        x = np.asarray(result.x_true, dtype=float).reshape(n, plant.n_x)
        self.q_true = plant.split(x)[1]
        self.q_ref = np.asarray(result.q_ref, dtype=float).reshape(n, self.n_q)
        self.q_plan = np.asarray(result.planned_q, dtype=float).reshape(n, self.n_q)
        self.tau = np.asarray(result.tau, dtype=float).reshape(n, self.n_q)
        self.ee_true = end_effector_true(result, plant)
        self.ee_ref = (
            np.asarray(trajectory.end_effector(self.t), dtype=float).reshape(-1, 2)
            if n
            else np.zeros((0, 2))
        )
        self.suffix = "" if result.completed else " (incomplete run)"

    def finish(self, ax: Axes, ylabel: str, title: str) -> None:
        """Label a single panel against time, mark the end of the motion, legend and title."""
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        _mark_end(ax, self.t_end, self.t)
        ax.legend(loc="best")
        ax.set_title(title + self.suffix)


def _fig3a(d: _RunData) -> Figure:
    fig, ax = plt.subplots(figsize=(6, 6), layout="constrained")
    path = np.asarray(d.trajectory.end_effector(np.linspace(0.0, d.t_end, 400)), dtype=float)
    ax.plot(1e3 * path[:, 0], 1e3 * path[:, 1], "k--", lw=1.0, label="planned path")
    ax.plot(1e3 * d.ee_true[:, 0], 1e3 * d.ee_true[:, 1], lw=1.2, label="true end-effector")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    ax.set_title("Fig. 3a: end-effector path" + d.suffix)
    return fig


def _fig3b(d: _RunData) -> Figure:
    fig, (ax_q, ax_e) = plt.subplots(2, 1, sharex=True, figsize=(7.5, 6), layout="constrained")
    compensated = not np.array_equal(d.q_ref, d.q_plan)  # the cranks' reference is not the plan
    for j in range(d.n_q):
        (line,) = ax_q.plot(d.t, np.degrees(d.q_plan[:, j]), "--", lw=1.0, label=f"q{j + 1} plan")
        colour = line.get_color()
        ax_q.plot(d.t, np.degrees(d.q_true[:, j]), color=colour, label=f"q{j + 1} true")
        ax_e.plot(d.t, np.degrees(d.q_plan[:, j] - d.q_true[:, j]), color=colour,
                  label=f"e{j + 1} (plan − true)")  # fmt: skip
        if compensated:
            ax_e.plot(d.t, np.degrees(d.q_ref[:, j] - d.q_true[:, j]), ":", color=colour,
                      lw=1.0, label=f"e{j + 1} (reference − true)")  # fmt: skip
    ax_q.set_ylabel("crank angle [deg]")
    ax_e.set_ylabel("joint error [deg]")
    ax_e.set_xlabel("time [s]")
    for ax in (ax_q, ax_e):
        _mark_end(ax, d.t_end, d.t)
        ax.legend(loc="best")
    fig.suptitle("Fig. 3b: joint angles and joint errors" + d.suffix)
    return fig


def _fig4a(d: _RunData) -> Figure:
    fig, ax = plt.subplots(figsize=(7.5, 4), layout="constrained")
    for name, values in penalised_outputs_true(d.result, d.plant).items():
        ax.plot(d.t, 1e3 * values, label=name)
    d.finish(
        ax, "elastic displacement [mm]", "Fig. 4a: penalised elastic displacements (true plant)"
    )
    return fig


def _fig4b(d: _RunData) -> Figure:
    fig, ax = plt.subplots(figsize=(7.5, 4), layout="constrained")
    for j in range(d.n_q):
        ax.step(d.t, d.tau[:, j], where="post", label=f"τ{j + 1}")
    d.finish(ax, "motor torque [N m]", "Fig. 4b: input torques")
    return fig


def _fig5a(d: _RunData) -> Figure:
    fig, ax = plt.subplots(figsize=(7.5, 4), layout="constrained")
    s_c = _sensitivity(d.plant, d.q_true)
    for i, axis in enumerate("xy"):
        for j in range(d.n_q):
            ax.plot(d.t, s_c[:, i, j], label=f"∂C{axis}/∂q{j + 1}")
    d.finish(ax, "S_C coefficient [m/rad]", "Fig. 5a: end-effector sensitivity S_C(q)")
    return fig


def _fig5b(d: _RunData) -> Figure:
    fig, ax = plt.subplots(figsize=(7.5, 4), layout="constrained")
    err_mm = 1e3 * (d.ee_ref - d.ee_true)
    ax.plot(d.t, err_mm[:, 0], label="x")
    ax.plot(d.t, err_mm[:, 1], label="y")
    ax.plot(d.t, np.linalg.norm(err_mm, axis=1), "k", lw=1.0, label="norm")
    d.finish(ax, "planned − true position [mm]", "Fig. 5b: end-effector position error")
    return fig


_BUILDERS = {"3a": _fig3a, "3b": _fig3b, "4a": _fig4a, "4b": _fig4b, "5a": _fig5a, "5b": _fig5b}


def paper_figure(
    kind: str, result: ClosedLoopResult, plant: ERLSModel, trajectory: Trajectory
) -> Figure:
    """One figure of a run: ``kind`` is a name of :data:`FIGURE_KINDS` or a figure number.

    Raises
    ------
    ConfigurationError
        For an unknown ``kind``.
    """
    number = FIGURE_KINDS.get(kind, kind)
    if number not in _BUILDERS:
        valid = ", ".join([*FIGURE_KINDS, *_BUILDERS])
        raise ConfigurationError(f"figure kind {kind!r} is unknown; valid: {valid}")
    return _BUILDERS[number](_RunData(result, plant, trajectory))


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
    data = _RunData(result, plant, trajectory)
    return [_save(build(data), out / FIGURE_FILES[number]) for number, build in _BUILDERS.items()]
