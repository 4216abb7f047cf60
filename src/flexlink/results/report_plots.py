"""The interactive plots of a run's report (:mod:`flexlink.results.report`), one per signal group.

Each is a `plotly <https://plotly.com/python/>`_ figure rendered as an HTML fragment (the page
inlines ``plotly.js`` once). Long series are reduced with a min/max-per-bucket decimation that
keeps peaks (:func:`decimate`). The planned path, the end-effector error, the ``S_C``
coefficients and the penalised outputs' estimation error need the run's models: they are rebuilt
from the stored settings by the package's model factory
(:func:`flexlink.dynamics.factory.model_from_settings`).
"""

from __future__ import annotations

import html
import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import xarray as xr

from flexlink.control.inertia_adaptation import DEAD_ZONE
from flexlink.dynamics.factory import model_from_settings
from flexlink.errors import FlexlinkError
from flexlink.results.closed_loop_io import planned_crank_angles

__all__ = ["decimate", "report_plots"]

_DEG = 180.0 / math.pi
_END_LINE = {"dash": "dot", "color": "#666", "width": 1}


# --------------------------------------------------------------------------- data reduction
def decimate(y: np.ndarray, max_points: int) -> np.ndarray:
    """Indices of the samples of ``y`` to plot: all of them, or each bucket's min and max.

    Parameters
    ----------
    y
        One series (NaNs allowed).
    max_points
        Largest number of indices returned (at least 4).

    Returns
    -------
    numpy.ndarray
        Sorted unique indices into ``y``; the first and last sample are always kept and, in every
        one of ``max_points // 2 - 1`` equal buckets, the minimum and the maximum, so peaks and
        oscillation envelopes survive the reduction.
    """
    y = np.asarray(y, dtype=float)
    n = y.size
    max_points = max(int(max_points), 4)
    if n <= max_points:
        return np.arange(n)
    n_buckets = max_points // 2 - 1
    edges = np.linspace(0, n, n_buckets + 1).astype(np.int64)
    keep = [0, n - 1]
    filled = np.where(np.isfinite(y), y, np.nan)
    for a, b in itertools.pairwise(edges):
        seg = filled[a:b]
        finite = np.isfinite(seg)
        if not finite.any():
            keep.append(int(a))
            continue
        keep.append(int(a + np.nanargmin(seg)))
        keep.append(int(a + np.nanargmax(seg)))
    return np.unique(np.asarray(keep, dtype=np.int64))


def _stride(n: int, max_points: int) -> np.ndarray:
    """Evenly spaced indices ``0 … n − 1`` (at most ``max_points``), for x–y curves."""
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(np.int64))


# --------------------------------------------------------------------------- model quantities
def _models(settings: Mapping[str, Any]) -> tuple[Any, Any, str]:
    """The plant and prediction models rebuilt from the settings, or ``None`` and the reason."""
    try:
        plant = model_from_settings(settings, "plant")
        table = "prediction_model" if "prediction_model" in settings else "plant"
        prediction = model_from_settings(settings, table)
    except (FlexlinkError, KeyError, TypeError, ValueError, OSError) as exc:
        return None, None, f"the models could not be rebuilt from the settings ({exc})"
    return plant, prediction, ""


def _per_sample(func: Any, q: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``func(q_k)`` for every row of ``q``; NaN where the kinematics fails (singular, invalid)."""
    out = np.full((q.shape[0], *shape), np.nan)
    for k, qk in enumerate(q):
        if not np.all(np.isfinite(qk)):
            continue
        try:
            out[k] = func(qk)
        except FlexlinkError:
            continue
    return out


def _state_block(ds: xr.Dataset, var: str, names: Sequence[str]) -> np.ndarray:
    """Columns ``names`` of the state variable ``var`` (NaN columns for names it lacks)."""
    labels = [str(s) for s in ds[ds[var].dims[1]].values]
    values = np.asarray(ds[var].values, dtype=float)
    out = np.full((values.shape[0], len(names)), np.nan)
    for i, name in enumerate(names):
        if name in labels:
            out[:, i] = values[:, labels.index(name)]
    return out


# --------------------------------------------------------------------------- figures
def _figure(rows: int, titles: Sequence[str], height_per_row: int = 300) -> Any:
    from plotly.subplots import make_subplots

    fig = make_subplots(
        rows=rows, cols=1, shared_xaxes=True, vertical_spacing=0.11 if rows > 1 else 0.0,
        subplot_titles=list(titles),
    )  # fmt: skip
    fig.update_layout(
        height=110 + height_per_row * rows,
        margin={"l": 70, "r": 20, "t": 50, "b": 50},
        template="plotly_white",
        hovermode="x unified",
        legend={"orientation": "h", "yanchor": "bottom", "y": 1.04, "x": 0.0},
        font={"family": "system-ui, -apple-system, Segoe UI, sans-serif", "size": 12},
    )
    return fig


class _Plotter:
    """Adds decimated time series to plotly figures and renders them as HTML fragments."""

    def __init__(self, t: np.ndarray, t_end: float | None, max_points: int) -> None:
        self.t = np.asarray(t, dtype=float)
        self.t_end = t_end
        self.max_points = max_points

    def line(
        self, fig: Any, y: np.ndarray, name: str, row: int = 1, unit: str = "", **style: Any
    ) -> None:
        import plotly.graph_objects as go

        y = np.asarray(y, dtype=float)
        idx = decimate(y, self.max_points)
        fig.add_trace(
            go.Scatter(
                x=self.t[idx], y=y[idx].astype(np.float32), name=name, mode="lines",
                hovertemplate=f"%{{y:.5g}} {unit}<extra>{html.escape(name)}</extra>", **style,
            ),
            row=row, col=1,
        )  # fmt: skip

    def finish(self, fig: Any, ylabels: Sequence[str]) -> None:
        rows = len(ylabels)
        for r, label in enumerate(ylabels, start=1):
            fig.update_yaxes(title_text=label, row=r, col=1, exponentformat="power")
        fig.update_xaxes(title_text="time [s]", row=rows, col=1)
        if self.t.size > 1:
            fig.update_xaxes(range=[float(self.t[0]), float(self.t[-1])])
        if self.t_end is not None and self.t.size and self.t[-1] > self.t_end:
            fig.add_vline(x=self.t_end, line=_END_LINE, row="all", col=1)


def _to_div(fig: Any, div_id: str) -> str:
    config = {
        "displaylogo": False,
        "responsive": True,
        "toImageButtonOptions": {"filename": div_id},
    }
    return fig.to_html(full_html=False, include_plotlyjs=False, div_id=div_id, config=config)


def report_plots(
    ds: xr.Dataset, settings: Mapping[str, Any], max_points: int
) -> list[dict[str, str]]:
    """The report's plots as ``{"id", "title", "note", "html"}``, in display order."""
    import plotly.graph_objects as go

    t = np.asarray(ds["time"].values, dtype=float)
    n = t.size
    t_end = ds.attrs.get("trajectory_duration_s")
    t_end = float(t_end) if t_end is not None else None
    p = _Plotter(t, t_end, max_points)
    joints = [str(j) for j in ds["joint"].values]
    n_q = len(joints)
    penalised = [str(s) for s in ds["penalised"].values]
    q_true = _state_block(ds, "x_true", joints)
    q_ref = np.asarray(ds["q_ref"].values, dtype=float)
    q_plan = planned_crank_angles(ds)
    ee_true = np.asarray(ds["end_effector_true"].values, dtype=float)
    plant, prediction, why = _models(settings)
    plots: list[dict[str, str]] = []

    def add(div_id: str, title: str, fig: Any, note: str = "") -> None:
        plots.append({"id": div_id, "title": title, "note": note, "html": _to_div(fig, div_id)})

    # Cartesian path ------------------------------------------------------------------------
    ee_ref = None
    if prediction is not None:
        ee_ref = _per_sample(prediction.linkage.end_effector, q_plan, (2,))
    fig = go.Figure()
    idx = _stride(n, max_points)
    if ee_ref is not None:
        fig.add_trace(go.Scatter(
            x=1e3 * ee_ref[idx, 0], y=1e3 * ee_ref[idx, 1], name="planned", mode="lines",
            line={"dash": "dash", "color": "black", "width": 1.2}, customdata=t[idx],
            hovertemplate="x %{x:.4f} mm<br>y %{y:.4f} mm<br>t %{customdata:.3f} s<extra>planned"
                          "</extra>",
        ))  # fmt: skip
    fig.add_trace(go.Scatter(
        x=1e3 * ee_true[idx, 0], y=1e3 * ee_true[idx, 1], name="true end-effector", mode="lines",
        line={"color": "#1f77b4", "width": 1.6}, customdata=t[idx],
        hovertemplate="x %{x:.4f} mm<br>y %{y:.4f} mm<br>t %{customdata:.3f} s<extra>true</extra>",
    ))  # fmt: skip
    fig.update_layout(
        height=560, template="plotly_white", margin={"l": 70, "r": 20, "t": 30, "b": 50},
        xaxis_title="x [mm]", yaxis_title="y [mm]", hovermode="closest",
        yaxis={"scaleanchor": "x", "scaleratio": 1},
        legend={"orientation": "h", "yanchor": "bottom", "y": 1.02, "x": 0.0},
    )  # fmt: skip
    add("plot-path", "Cartesian path", fig,
        "" if ee_ref is not None else f"Planned path not shown: {why}.")  # fmt: skip

    # Joint angles and errors ------------------------------------------------------------------
    fig = _figure(2, ["crank angles", "joint errors (plan − true; reference − true)"])
    compensated = not np.array_equal(q_ref, q_plan)  # the cranks' reference is not the plan
    colours = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"]
    for j, name in enumerate(joints):
        c = colours[j % len(colours)]
        p.line(fig, _DEG * q_plan[:, j], f"{name} plan", 1, "deg",
               line={"dash": "dash", "color": c, "width": 1})  # fmt: skip
        if compensated:
            p.line(fig, _DEG * q_ref[:, j], f"{name} reference", 1, "deg",
                   line={"dash": "dot", "color": c, "width": 1})  # fmt: skip
        p.line(fig, _DEG * q_true[:, j], f"{name} true", 1, "deg", line={"color": c})
        p.line(fig, _DEG * (q_plan[:, j] - q_true[:, j]), f"e{j + 1} (plan − true)", 2, "deg",
               line={"color": c})  # fmt: skip
        if compensated:
            p.line(fig, _DEG * (q_ref[:, j] - q_true[:, j]), f"e{j + 1} (reference − true)", 2,
                   "deg", line={"dash": "dot", "color": c})  # fmt: skip
    p.finish(fig, ["angle [deg]", "error [deg]"])
    add("plot-joints", "Joint angles and joint errors", fig)

    # Elastic displacements --------------------------------------------------------------------
    fig = _figure(2, ["penalised elastic outputs (true plant)",
                      "elastic displacement of the end-effector"])  # fmt: skip
    z_true = np.asarray(ds["z_elastic_true"].values, dtype=float).reshape(n, len(penalised))
    for i, name in enumerate(penalised):
        p.line(fig, 1e3 * z_true[:, i], name, 1, "mm")
    ee_el = np.asarray(ds["end_effector_elastic"].values, dtype=float)
    for i, axis in enumerate("xy"):
        p.line(fig, 1e3 * ee_el[:, i], f"end-effector {axis}", 2, "mm")
    p.finish(fig, ["displacement [mm]", "displacement [mm]"])
    add("plot-elastic", "Elastic displacements", fig)

    # Torques ----------------------------------------------------------------------------------
    fig = _figure(1, ["motor torques (held from the sample on)"])
    tau = np.asarray(ds["tau"].values, dtype=float)
    for j in range(n_q):
        p.line(fig, tau[:, j], f"τ{j + 1}", 1, "N m", line={"shape": "hv"})
    p.finish(fig, ["torque [N m]"])
    controller = settings.get("controller", {}) if isinstance(settings, Mapping) else {}
    for key in ("torque_min_Nm", "torque_max_Nm"):
        if isinstance(controller.get(key), (int, float)):
            fig.add_hline(
                y=float(controller[key]),
                line={"dash": "dash", "color": "#999"},
                annotation_text=key.split("_")[1],
                annotation_position="top left",
            )
    add("plot-torques", "Motor torques", fig, "Dashed lines: the controller's torque limits.")

    # S_C coefficients -------------------------------------------------------------------------
    fig = _figure(1, ["end-effector sensitivity S_C(q) = ∂C/∂q along the true crank angles"])
    note = ""
    if plant is not None:
        s_c = _per_sample(plant.linkage.end_effector_sensitivity, q_true, (2, n_q))
        for i, axis in enumerate("xy"):
            for j in range(n_q):
                p.line(fig, s_c[:, i, j], f"∂C{axis}/∂q{j + 1}", 1, "m/rad")
    else:
        note = f"S_C not shown: {why}."
    p.finish(fig, ["S_C coefficient [m/rad]"])
    add("plot-sensitivity", "S_C coefficients", fig, note)

    # End-effector error -----------------------------------------------------------------------
    fig = _figure(1, ["end-effector position error (planned − true)"])
    note = ""
    if ee_ref is not None:
        e_mm = 1e3 * (ee_ref - ee_true)
        p.line(fig, e_mm[:, 0], "x", 1, "mm")
        p.line(fig, e_mm[:, 1], "y", 1, "mm")
        p.line(fig, np.linalg.norm(e_mm, axis=1), "norm", 1, "mm",
               line={"color": "black", "width": 1})  # fmt: skip
    else:
        note = f"End-effector error not shown: {why}."
    p.finish(fig, ["error [mm]"])
    add("plot-ee-error", "End-effector error", fig, note)

    # Estimation error -------------------------------------------------------------------------
    speeds = [f"{j}_dot" for j in joints]
    fig = _figure(3, ["crank angle estimation error (estimate − true)",
                      "crank speed estimation error (estimate − true)",
                      "penalised output estimation error (estimate − true)"])  # fmt: skip
    dq = _state_block(ds, "x_hat", joints) - q_true
    dqd = _state_block(ds, "x_hat", speeds) - _state_block(ds, "x_true", speeds)
    for j, name in enumerate(joints):
        p.line(fig, _DEG * dq[:, j], f"{name}", 1, "deg")
        p.line(fig, _DEG * dqd[:, j], f"{name}_dot", 2, "deg/s")
    note = ""
    if prediction is not None and penalised:
        x_hat = np.asarray(ds["x_hat"].values, dtype=float)
        u_hat, q_hat, _, _ = prediction.split(x_hat)
        for i, name in enumerate(penalised):
            z_hat = _per_sample(lambda qk, _n=name: prediction.output_row(_n, qk), q_hat,
                                (prediction.n_u,))  # fmt: skip
            p.line(fig, 1e3 * (np.einsum("ku,ku->k", z_hat, u_hat) - z_true[:, i]), name, 3, "mm")
    elif prediction is None:
        note = f"Output estimation error not shown: {why}."
    p.finish(fig, ["error [deg]", "error [deg/s]", "error [mm]"])
    add("plot-estimation", "Estimation error", fig, note)

    # EKF innovations and consistency -----------------------------------------------------------
    fig = _figure(3, ["innovations of the angle measurements",
                      "innovations of the length measurements",
                      "normalised innovation squared and trace of P"])  # fmt: skip
    names = [str(s) for s in ds["measurement"].values]
    units = [str(s) for s in ds["measurement_units"].values] if names else []
    innov = np.asarray(ds["innovation"].values, dtype=float).reshape(n, len(names))
    for i, (name, unit) in enumerate(zip(names, units, strict=True)):
        if unit == "rad":
            p.line(fig, _DEG * innov[:, i], name, 1, "deg")
        else:
            p.line(fig, 1e3 * innov[:, i], name, 2, "mm")
    p.line(fig, np.asarray(ds["nis"].values, dtype=float), "NIS", 3, "")
    p.line(fig, np.asarray(ds["trace_p"].values, dtype=float), "trace P", 3, "(mixed)")
    fig.update_yaxes(type="log", row=3, col=1)
    p.finish(fig, ["innovation [deg]", "innovation [mm]", "NIS, trace P"])
    add("plot-ekf", "EKF innovations and consistency", fig,
        f"{len(names)} measurement(s); NIS is expected around {len(names)} for a consistent "
        "filter (trace P mixes units).")  # fmt: skip

    # inertia adaptation ------------------------------------------------------------------------
    if "inertia_error" in ds:
        fig = _figure(1, ["estimated inertia error per motor"], 260)
        theta = np.asarray(ds["inertia_error"].values, dtype=float)
        for j, joint in enumerate(str(v) for v in ds["joint"].values):
            p.line(fig, 100.0 * theta[:, j], f"motor {joint}", 1, "%")
        p.finish(fig, ["torque beyond the plan's [%]"])
        add("plot-inertia", "Inertia adaptation", fig,
            "The fraction of the plan's computed torque the rig needs beyond it, as fitted from "
            f"the motor torques; the motors get it less {100 * DEAD_ZONE:g} % (the fit's spread "
            "on the model's own rig).")  # fmt: skip

    # QP status and controller step time --------------------------------------------------------
    fig = _figure(3, ["QP status", "QP iterations", "controller step time"], 220)
    status = np.asarray(ds["qp_status"].values).astype(str)
    idx = _status_indices(status, max_points)
    fig.add_trace(go.Scatter(
        x=t[idx], y=status[idx], name="QP status", mode="markers", marker={"size": 4},
        hovertemplate="%{y}<extra>QP status</extra>",
    ), row=1, col=1)  # fmt: skip
    fig.update_yaxes(type="category", row=1, col=1)
    p.line(fig, np.asarray(ds["qp_iterations"].values, dtype=float), "QP iterations", 2, "",
           line={"shape": "hv"})  # fmt: skip
    p.line(fig, 1e3 * np.asarray(ds["controller_step_time"].values, dtype=float),
           "step time", 3, "ms")  # fmt: skip
    ts = controller.get("Ts_s")
    if isinstance(ts, (int, float)):
        fig.add_hline(y=1e3 * float(ts), line={"dash": "dash", "color": "#d62728"}, row=3, col=1,
                      annotation_text="Ts", annotation_position="top left")  # fmt: skip
    p.finish(fig, ["status", "iterations", "time [ms]"])
    fig.update_layout(hovermode="closest")
    add(
        "plot-qp",
        "QP status and controller step time",
        fig,
        "Dashed line: the sampling time Ts (the controller must finish within it in real time).",
    )
    return plots


def _status_indices(status: np.ndarray, max_points: int) -> np.ndarray:
    """Every sample whose status is not the most common one, plus evenly spaced others."""
    if status.size == 0:
        return np.arange(0)
    values, counts = np.unique(status, return_counts=True)
    rare = np.flatnonzero(status != values[np.argmax(counts)])
    return np.unique(np.concatenate([rare, _stride(status.size, max_points)]))
