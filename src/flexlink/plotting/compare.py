"""Overlay figure of several closed-loop runs (``flexlink compare``).

Three stacked panels against time, one colour per run:

* the joint errors (planned minus true crank angle, deg), one line style per joint;
* the norm of the end-effector error (planned ERLS end-effector minus the true one, mm);
* the penalised elastic displacements on the true plant (mm), one line style per output.

The PNG is written atomically (temporary file in the same directory, then :func:`os.replace`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from flexlink.plotting._save import save_png
from flexlink.results.compare import ResultRun, plant_model, reference_end_effector, run_labels

__all__ = ["plot_comparison", "save_comparison"]

_STYLES = ("-", "--", ":", "-.")


def plot_comparison(runs: Sequence[ResultRun], labels: Sequence[str] | None = None) -> Figure:
    """Overlay the joint errors, end-effector errors and elastic displacements of ``runs``.

    Parameters
    ----------
    runs
        The loaded runs (:func:`flexlink.results.compare.load_runs`).
    labels
        Legend label per run (default: :func:`flexlink.results.compare.run_labels`).

    Returns
    -------
    matplotlib.figure.Figure
        The figure (close it with :func:`matplotlib.pyplot.close` when done).
    """
    labels = list(labels) if labels is not None else run_labels(runs)
    fig, (ax_q, ax_c, ax_u) = plt.subplots(
        3, 1, sharex=True, figsize=(8.0, 8.0), layout="constrained"
    )
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (run, label) in enumerate(zip(runs, labels, strict=True)):
        ds = run.dataset
        color = colors[i % len(colors)]
        t = np.asarray(ds["time"].values, dtype=float)
        err = np.degrees(np.asarray(ds["joint_error"].values, dtype=float))
        for j, joint in enumerate(ds["joint"].values):
            ax_q.plot(t, err[:, j], color=color, linestyle=_STYLES[j % len(_STYLES)],
                      label=f"{label}: {joint}")  # fmt: skip
        model = plant_model(run)
        planned = reference_end_effector(model, np.asarray(ds["q_ref"].values, dtype=float))
        true = np.asarray(ds["end_effector_true"].values, dtype=float)
        ax_c.plot(t, 1e3 * np.linalg.norm(planned - true, axis=1), color=color, label=label)
        z = np.asarray(ds["z_elastic_true"].values, dtype=float)
        for j, name in enumerate(ds["penalised"].values):
            ax_u.plot(t, 1e3 * z[:, j], color=color, linestyle=_STYLES[j % len(_STYLES)],
                      label=f"{label}: {name}")  # fmt: skip
    ax_q.set_ylabel("joint error [deg]")
    ax_c.set_ylabel("end-effector error ‖e_C‖ [mm]")
    ax_u.set_ylabel("elastic displacement [mm]")
    ax_u.set_xlabel("time [s]")
    ax_q.set_title("planned minus true, on the true plant")
    for ax in (ax_q, ax_c, ax_u):
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize="small")
    return fig


def save_comparison(
    runs: Sequence[ResultRun],
    out: str | os.PathLike[str],
    labels: Sequence[str] | None = None,
    dpi: int = 120,
) -> Path:
    """Write :func:`plot_comparison` of ``runs`` as a PNG to ``out``, atomically.

    Parameters
    ----------
    runs
        The loaded runs.
    out
        Target PNG file (its directory is created if missing).
    labels
        Legend label per run.
    dpi
        Resolution.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    target = Path(out)
    fig = plot_comparison(runs, labels)
    return save_png(fig, target, dpi=dpi, close=True)
