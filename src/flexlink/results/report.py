"""Self-contained interactive HTML report of a closed-loop run directory (``report.html``).

The report shows the run's status, the experiment settings, the metrics table and one interactive
plot (zoom, pan, hover) per recorded signal group:

* Cartesian path: planned vs true end-effector (mm);
* crank angles (planned and true, deg) and joint errors (deg);
* elastic displacements: the penalised outputs and the end-effector's elastic part (mm);
* motor torques (N m, held from the sample on) with the controller's torque limits;
* the coefficients of ``S_C(q) = ∂C/∂q`` along the true crank angles (m/rad);
* end-effector error, planned minus true (x, y and norm, mm);
* estimation error ``x̂ − x`` of the crank angles and speeds and of the penalised outputs;
* EKF innovations, normalised innovation squared and trace of the covariance;
* QP status, QP iterations and controller step time (ms) against the sampling time.

The plots use `plotly <https://plotly.com/python/>`_: it is a well-kept library that writes the
figure and its JavaScript runtime (``plotly.js``) into one HTML file, so the report opens offline in
any browser with zoom, pan, hover and PNG export, and nothing has to be hand-written in JavaScript.
``plotly.js`` is inlined once in the page head; every figure only carries its (base64-packed) data.
Long series are reduced with a min/max-per-bucket decimation that keeps peaks (see
:func:`decimate`), so that a report stays a few megabytes whatever the run length.
"""

from __future__ import annotations

import html
import itertools
import json
import math
import os
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from string import Template
from typing import Any

import numpy as np
import xarray as xr

from flexlink import __version__
from flexlink.atomic import check_writable_file, write_text_atomic
from flexlink.errors import ConfigurationError, FlexlinkError
from flexlink.results.closed_loop_io import (
    METRICS_FILE,
    RUN_FILE,
    planned_crank_angles,
    read_closed_loop,
    read_metrics,
)
from flexlink.results.compare import format_value
from flexlink.results.summary import summary_rows
from flexlink.simulation.inertia_adaptation import DEAD_ZONE

__all__ = [
    "DEFAULT_MAX_POINTS",
    "REPORT_FILE",
    "REPORT_SUFFIXES",
    "build_report",
    "check_run_dir",
    "decimate",
    "report_html",
]

REPORT_FILE = "report.html"
"""Default name of the report in a run directory."""

REPORT_SUFFIXES = (".html", ".htm")
"""Accepted suffixes of a report file."""

DEFAULT_MAX_POINTS = 4000
"""Largest number of points kept per plotted trace (see :func:`decimate`)."""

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
    from flexlink.experiments.models import model_from_settings

    try:
        plant = model_from_settings(settings, "plant")
        table = "prediction_model" if "prediction_model" in settings else "plant"
        prediction = model_from_settings(settings, table)
    except (FlexlinkError, KeyError, TypeError, ValueError, OSError) as exc:
        return None, None, f"the models could not be rebuilt from the settings ({exc})"
    return plant, prediction, ""


def _robustness_html(settings: Mapping[str, Any]) -> str:
    """The mismatch grid and disk margins of the run's controller, as an HTML fragment."""
    from flexlink.experiments.config import experiment_keys_in_effect, parse_experiment
    from flexlink.experiments.robustness import robustness_summary

    try:
        document = experiment_keys_in_effect(dict(settings))
        summary = robustness_summary(parse_experiment(document, "the run's settings"))
    except (FlexlinkError, KeyError, TypeError, ValueError, OSError) as exc:
        return f'<p class="note">Not available: {html.escape(str(exc))}</p>'
    stiffness, mass = summary["values"]
    head = "".join(f"<th>mass × {m:g}</th>" for m in mass)
    body = []
    for e, row in zip(stiffness, summary["spectral_radius"], strict=True):
        cells = "".join(f'<td class="{"bad" if r >= 1.0 else "ok"}">{r:.5f}</td>' for r in row)
        body.append(f"<tr><th>E × {e:g}</th>{cells}</tr>")
    q = ", ".join(f"{v:.1f}°" for v in summary["q_deg"])
    note = (
        f"The controller's model and a plant with the stiffness and mass of each cell, meshed "
        f"with {summary['elements_per_link']} elements per link, linearised at rest in the "
        f"planned configuration at t = {summary['at_s']:.3g} s (q = {q}); the unconstrained MPC "
        "and the stationary Kalman filter close the loop. A spectral radius ≥ 1 (red) marks a "
        "plant the loop cannot hold."
    )
    m = summary["margins"]
    if m["stable"]:
        multi = m["multiloop"]
        margins = (
            f"Disk margin at the motors, both at once: ±{multi['gain_margin_db']:.2f} dB, "
            f"±{multi['phase_margin_deg']:.1f}° (worst at {multi['frequency_Hz']:.1f} Hz); "
            + "; ".join(
                f"motor {j} alone: ±{one['gain_margin_db']:.2f} dB, ±{one['phase_margin_deg']:.1f}°"
                for j, one in enumerate(m["loop_at_a_time"], start=1)
            )
            + "."
        )
    else:
        margins = "The nominal linearised loop is unstable: no margins."
    return (
        f'<p class="note">{html.escape(note)}</p>'
        f'<table class="grid"><tr><th></th>{head}</tr>{"".join(body)}</table>'
        f"<p>{html.escape(margins)}</p>"
    )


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


def _plots(ds: xr.Dataset, settings: Mapping[str, Any], max_points: int) -> list[dict[str, str]]:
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


# --------------------------------------------------------------------------- tables
def _fmt(value: Any) -> str:
    if isinstance(value, str) and value == "":
        return "—"
    if isinstance(value, (list, tuple)):
        return ", ".join(_fmt(v) for v in value) if value else "(none)"
    return format_value(value, digits=6)


def _flatten(data: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            rows.extend(_flatten(value, f"{name} · "))
        else:
            rows.append((name, value))
    return rows


def _table(rows: Sequence[tuple[str, Any]], css: str = "kv") -> str:
    body = "\n".join(
        f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(_fmt(v))}</td></tr>" for k, v in rows
    )
    return f'<table class="{css}">\n{body}\n</table>'


def _metrics_html(metrics: Mapping[str, Any] | None, settings: Mapping[str, Any]) -> str:
    """The summary (figures with units and targets), then every metric as stored."""
    if not metrics:
        return "<p>No metrics.</p>"
    limits = settings.get("limits") if isinstance(settings, Mapping) else None
    rows = summary_rows(metrics, limits if isinstance(limits, Mapping) else None)
    body = "\n".join(
        f"<tr><th>{html.escape(figure)}</th><td>{html.escape(value)}</td>"
        f"<td>{html.escape(target)}</td></tr>"
        for figure, value, target in rows
    )
    return (f'<table class="kv summary">\n{body}\n</table>\n<h3>All metrics (metrics.json)</h3>'
            f'{_table(_flatten(metrics), "kv metrics")}')  # fmt: skip


def _settings_html(settings: Mapping[str, Any]) -> str:
    if not settings:
        return "<p>No settings were recorded.</p>"
    top = [(k, v) for k, v in settings.items() if not isinstance(v, Mapping)]
    parts = []
    if top:
        parts.append(f'<div class="card"><h3>experiment</h3>{_table(top)}</div>')
    for key, value in settings.items():
        if isinstance(value, Mapping):
            parts.append(
                f'<div class="card"><h3>{html.escape(str(key))}</h3>{_table(_flatten(value))}</div>'
            )
    return '<div class="cards">' + "\n".join(parts) + "</div>"


# --------------------------------------------------------------------------- page
_PAGE = Template("""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="flexlink $version">
<title>$title</title>
<style>
:root { --fg: #1d2330; --muted: #5b6473; --line: #dde1e7; --bg: #f6f7f9; --accent: #1f5fa8; }
* { box-sizing: border-box; }
body { margin: 0; font: 14px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif;
       color: var(--fg); background: var(--bg); }
header { background: #fff; border-bottom: 1px solid var(--line); padding: 18px 28px 10px; }
header h1 { margin: 0 0 4px; font-size: 22px; }
header p { margin: 2px 0; color: var(--muted); }
nav { position: sticky; top: 0; z-index: 10; background: #fff; border-bottom: 1px solid var(--line);
      padding: 6px 28px; display: flex; flex-wrap: wrap; gap: 4px 14px; }
nav a { color: var(--accent); text-decoration: none; font-size: 13px; }
nav a:hover { text-decoration: underline; }
main { max-width: 1200px; margin: 0 auto; padding: 10px 28px 40px; }
section { background: #fff; border: 1px solid var(--line); border-radius: 6px; margin: 18px 0;
          padding: 12px 18px 14px; }
section h2 { margin: 0 0 8px; font-size: 17px; }
.note { color: var(--muted); margin: 0 0 6px; font-size: 13px; }
.badge { display: inline-block; padding: 1px 9px; border-radius: 10px; font-weight: 600;
         font-size: 12px; color: #fff; vertical-align: middle; }
.ok { background: #2e7d32; } .bad { background: #c62828; }
table { border-collapse: collapse; font-size: 13px; }
table th, table td { text-align: left; padding: 3px 10px 3px 0; vertical-align: top;
                     border-bottom: 1px solid var(--line); }
table th { font-weight: 500; color: var(--muted); white-space: nowrap; }
table td { font-variant-numeric: tabular-nums; word-break: break-word; }
.cards { display: grid; grid-template-columns: repeat(auto-fill, minmax(330px, 1fr)); gap: 12px; }
.card { border: 1px solid var(--line); border-radius: 5px; padding: 8px 12px; }
.card h3 { margin: 0 0 6px; font-size: 14px; }
.plot { min-height: 200px; }
table.grid td { text-align: right; font-family: monospace; }
table.grid td.bad { background: #fde2e1; color: #a4161a; }
table.grid td.ok { background: #e3f4e8; }
footer { color: var(--muted); font-size: 12px; text-align: center; padding: 0 0 24px; }
</style>
<script type="text/javascript">$plotlyjs</script>
</head>
<body>
<header>
<h1>$title</h1>
<p>$status_badge $summary</p>
$message
</header>
<nav>$nav</nav>
<main>
<section id="metrics"><h2>Metrics</h2>
$metrics
</section>
$plots
<section id="robustness"><h2>Robustness before simulating</h2>
$robustness
</section>
<section id="settings"><h2>Settings</h2>
$settings
</section>
</main>
<footer>Report written by flexlink $version on $created from $source. Plots: zoom by dragging,
double-click to reset, hover for values, click legend entries to hide traces.</footer>
</body>
</html>
""")


def report_html(
    ds: xr.Dataset,
    metrics: Mapping[str, Any] | None = None,
    *,
    source: str = "",
    max_points: int = DEFAULT_MAX_POINTS,
) -> str:
    """The self-contained HTML page of a closed-loop run.

    Parameters
    ----------
    ds
        The run's dataset (:func:`flexlink.results.closed_loop_io.read_closed_loop`).
    metrics
        The metrics to tabulate; by default those stored in the dataset's ``metrics`` attribute.
    source
        Where the run came from (shown in the footer).
    max_points
        Largest number of points per plotted trace.

    Returns
    -------
    str
        The whole page; it loads nothing from the network.
    """
    import plotly.offline

    settings = _json_attr(ds, "settings")
    if metrics is None:
        metrics = _json_attr(ds, "metrics")
    plots = _plots(ds, settings, max_points)
    completed = bool(int(ds.attrs.get("completed", 1)))
    badge = (
        '<span class="badge ok">complete</span>'
        if completed
        else '<span class="badge bad">incomplete</span>'
    )
    health = (metrics or {}).get("health")
    reasons = (metrics or {}).get("health_reasons") or []
    if health == "healthy":
        badge += ' <span class="badge ok">healthy</span>'
    elif health == "unhealthy":
        badge += ' <span class="badge bad">unhealthy</span>'
    n = int(ds.sizes.get("time", 0))
    t = np.asarray(ds["time"].values, dtype=float)
    facts = [
        f"mechanism {ds.attrs.get('mechanism', '?')}",
        f"{n} samples",
        f"simulated {t[-1] - t[0] if n else 0.0:.4g} s",
    ]
    if "trajectory_duration_s" in ds.attrs:
        facts.append(f"planned motion {float(ds.attrs['trajectory_duration_s']):.4g} s")
    if "wall_time_s" in ds.attrs:
        facts.append(f"wall time {float(ds.attrs['wall_time_s']):.3g} s")
    if "qp_failures" in ds.attrs:
        facts.append(f"QP failures {int(ds.attrs['qp_failures'])}")
    if ds.attrs.get("created_utc"):
        facts.append(f"run {ds.attrs['created_utc']}")
    message = str(ds.attrs.get("message", "") or "")
    name = settings.get("name") if isinstance(settings, Mapping) else None
    title = f"flexlink run: {name}" if name else str(ds.attrs.get("title", "flexlink run"))
    description = settings.get("description") if isinstance(settings, Mapping) else None
    nav = ['<a href="#metrics">Metrics</a>']
    nav += [f'<a href="#{p["id"]}-section">{html.escape(p["title"])}</a>' for p in plots]
    nav.append('<a href="#robustness">Robustness</a>')
    nav.append('<a href="#settings">Settings</a>')
    sections = []
    for p in plots:
        note = f'<p class="note">{html.escape(p["note"])}</p>' if p["note"] else ""
        sections.append(
            f'<section id="{p["id"]}-section"><h2>{html.escape(p["title"])}</h2>{note}'
            f'<div class="plot">{p["html"]}</div></section>'
        )
    extra = []
    if description:
        extra.append(f"<p>{html.escape(str(description))}</p>")
    if message:
        extra.append(f"<p><strong>Message:</strong> {html.escape(message)}</p>")
    if reasons:
        items = "".join(f"<li>{html.escape(str(r))}</li>" for r in reasons)
        extra.append(f"<p><strong>Unhealthy:</strong></p><ul>{items}</ul>")
    warning = (metrics or {}).get("estimator_warning")
    if warning:
        extra.append(f'<p class="warning"><strong>Warning:</strong> {html.escape(str(warning))}'
                     " (a warning: no limit requires a consistent estimator)</p>"
                     if "require_consistent_estimator" not in " ".join(map(str, reasons))
                     else "")  # fmt: skip
    untested = (metrics or {}).get("limits_not_tested") or []
    if untested:
        items = "".join(f"<li>{html.escape(str(r))}</li>" for r in untested)
        extra.append(f"<p><strong>Not tested:</strong></p><ul>{items}</ul>")
    return _PAGE.substitute(
        version=html.escape(__version__),
        title=html.escape(title),
        plotlyjs=plotly.offline.get_plotlyjs(),
        status_badge=badge,
        summary=html.escape(" · ".join(facts)),
        message="\n".join(extra),
        nav=" ".join(nav),
        metrics=_metrics_html(metrics, settings),
        plots="\n".join(sections),
        robustness=_robustness_html(settings) if settings else "<p>No settings stored.</p>",
        settings=_settings_html(settings),
        created=datetime.now(UTC).isoformat(timespec="seconds"),
        source=html.escape(source or "a dataset"),
    )


def _json_attr(ds: xr.Dataset, key: str) -> dict[str, Any]:
    text = ds.attrs.get(key)
    if not text:
        return {}
    try:
        value = json.loads(str(text))
    except json.JSONDecodeError:
        return {}
    return value if isinstance(value, dict) else {}


def check_run_dir(run_dir: str | os.PathLike[str]) -> Path:
    """Return ``run_dir`` as a path if it is a directory holding ``run.nc``.

    Raises
    ------
    ConfigurationError
        If it does not exist, is not a directory, or has no ``run.nc``.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ConfigurationError(f"run directory {run_dir} does not exist or is not a directory")
    if not (run_dir / RUN_FILE).is_file():
        raise ConfigurationError(f"{run_dir} is not a run directory: {RUN_FILE} is missing")
    return run_dir


def build_report(
    run_dir: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    *,
    max_points: int = DEFAULT_MAX_POINTS,
    force: bool = True,
) -> Path:
    """Write the self-contained HTML report of a run directory, atomically.

    Parameters
    ----------
    run_dir
        A directory written by ``flexlink run``/``flexlink paper`` (holding ``run.nc``; the
        metrics come from ``metrics.json`` when present, else from the dataset).
    out
        The report file; default ``run_dir/report.html``.
    max_points
        Largest number of points per plotted trace (longer series are decimated).
    force
        Whether an existing report file may be replaced (the ``report`` command passes its
        ``--force``; ``run``/``paper`` have checked their output directory already).

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    ConfigurationError
        If ``run_dir`` is not a run directory or its files cannot be read.
    OutputError
        If the report file cannot be written there, or exists and ``force`` is false; checked
        before the run is read.
    """
    run_dir = check_run_dir(run_dir)
    target = Path(out) if out is not None else run_dir / REPORT_FILE
    check_writable_file(target, "report file", force, REPORT_SUFFIXES)
    try:
        ds = read_closed_loop(run_dir)
    except (OSError, ValueError, RuntimeError) as exc:
        raise ConfigurationError(f"{run_dir / RUN_FILE}: cannot be read ({exc})") from None
    required = ("x_true", "x_hat", "q_ref", "tau", "end_effector_true")
    missing = [v for v in required if v not in ds]
    if missing:
        raise ConfigurationError(
            f"{run_dir / RUN_FILE} is not a closed-loop run: missing {', '.join(missing)}"
        )
    metrics = None
    metrics_file = run_dir / METRICS_FILE
    if metrics_file.is_file():
        try:
            metrics = read_metrics(run_dir)
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigurationError(f"{metrics_file}: not valid JSON ({exc})") from None
    page = report_html(ds, metrics, source=str(run_dir), max_points=max_points)
    return write_text_atomic(page, target)
