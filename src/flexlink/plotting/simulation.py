"""Figure of an open-loop run: crank angles and mid-span transverse deflections against time."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from flexlink.plotting._save import save_png

__all__ = ["plot_open_loop", "save_open_loop_plot"]


def plot_open_loop(dataset: xr.Dataset) -> Figure:
    """Two stacked panels: crank angles (deg, from their start) and mid-span deflections (mm).

    Parameters
    ----------
    dataset
        A dataset laid out as by :func:`flexlink.results.timeseries.open_loop_dataset`.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (close it with :func:`matplotlib.pyplot.close` when done).
    """
    t = np.asarray(dataset["time"].values, dtype=float)
    fig, (ax_q, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(7.5, 5.5), layout="constrained")
    j = 1
    while f"q{j}" in dataset:
        q_deg = np.degrees(dataset[f"q{j}"].values)
        start = q_deg[0] if q_deg.size else 0.0
        ax_q.plot(t, q_deg - start, label=f"q{j} (start {start:.2f}°)")
        j += 1
    ax_q.set_ylabel("crank angle − start [deg]")
    ax_q.legend(loc="best")
    ax_q.grid(True, alpha=0.3)
    for name in dataset.data_vars:
        if str(name).endswith("_mid_transverse"):
            label = str(name).removesuffix("_mid_transverse")
            ax_u.plot(t, 1e3 * dataset[name].values, label=f"{label} mid-span")
    ax_u.set_ylabel("transverse deflection [mm]")
    ax_u.set_xlabel("time [s]")
    ax_u.legend(loc="best")
    ax_u.grid(True, alpha=0.3)
    title = f"{dataset.attrs.get('mechanism', '')} open-loop run"
    if dataset.attrs.get("status") == "incomplete":
        title += " (incomplete: diverged)"
    fig.suptitle(title)
    return fig


def save_open_loop_plot(dataset: xr.Dataset, path: str | os.PathLike[str]) -> Path:
    """Plot ``dataset`` with :func:`plot_open_loop` and write it as a PNG atomically.

    The image goes to a temporary file in the same directory first and is moved into place
    with :func:`os.replace`; on failure nothing is left behind.
    """
    target = Path(path)
    fig = plot_open_loop(dataset)
    return save_png(fig, target, dpi=120, close=True)
