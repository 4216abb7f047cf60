"""The HTML report of a sweep directory (``DIR/report.html``): one self-contained page.

It shows the counts of the outcomes, the summary table (min, median, p95, max per metric), a
histogram per headline metric over the completed runs, each headline metric against each swept
key (one marker per run, coloured by outcome), and the worst runs, ranked by the ranking metric
(failed and diverged runs first), each linked to its own run report. A sweep of
``[[sweep.case]]`` groups gets a table of its cases: outcomes and the worst headline metrics.
The run reports of the :data:`WORST_REPORTS` worst runs are written when missing (sweep runs
write none themselves).
The plots are plotly figures; ``plotly.js`` is inlined once, so the page opens offline.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from string import Template
from typing import Any

from flexlink import __version__
from flexlink.atomic import write_text_atomic
from flexlink.errors import FlexlinkError
from flexlink.studies.aggregate import metric_columns, why
from flexlink.studies.index import utc_now

__all__ = [
    "HEADLINE_METRICS",
    "METRIC_LABELS",
    "RANKING_METRIC",
    "SWEEP_REPORT_FILE",
    "WORST_REPORTS",
    "sweep_report_html",
    "write_sweep_report",
]

SWEEP_REPORT_FILE = "report.html"
"""Name of the sweep report in its directory."""

HEADLINE_METRICS = (
    "joint_error_max_deg_1",
    "joint_error_max_deg_2",
    "joint_tracking_error_max_deg_1",
    "joint_tracking_error_max_deg_2",
    "cartesian_error_max_mm",
    "residual_vibration_mm",
    "torque_max_Nm_1",
    "nis_mean",
)
"""Metrics plotted (those with a value in some run); the table lists every metric."""

METRIC_LABELS = {
    "joint_error_max_deg": "joint error max vs plan [deg]",
    "joint_error_rms_deg": "joint error RMS vs plan [deg]",
    "joint_tracking_error_max_deg": "joint tracking error max vs crank reference [deg]",
    "joint_tracking_error_rms_deg": "joint tracking error RMS vs crank reference [deg]",
    "reference_offset_max_deg": "crank reference offset from plan max [deg]",
    "cartesian_error_max_mm": "end-effector error max vs plan [mm]",
    "cartesian_error_rms_mm": "end-effector error RMS vs plan [mm]",
    "residual_vibration_mm": "residual vibration [mm]",
    "torque_max_Nm": "torque max [Nm]",
    "nis_mean": "NIS mean",
}
"""What a metric measures, and against what, by its name (per-joint entries add the joint)."""


def metric_label(name: str) -> str:
    """``name`` with what it measures: ``joint_error_max_deg_1 (joint error max vs plan [deg],
    joint 1)``; a name without a label is itself."""
    base, _, joint = name.rpartition("_")
    if base in METRIC_LABELS and joint.isdigit():
        return f"{name} ({METRIC_LABELS[base]}, joint {joint})"
    if name in METRIC_LABELS:
        return f"{name} ({METRIC_LABELS[name]})"
    return name


RANKING_METRIC = "cartesian_error_max_mm"
"""Metric that ranks the worst runs (after failed and diverged runs)."""

WORST_REPORTS = 5
"""Number of worst runs whose run report is written and linked."""

_COLOURS = {"complete": "#1565c0", "unhealthy": "#ef6c00", "diverged": "#c62828",
            "failed": "#6a1b9a", "interrupted": "#757575", "pending": "#bdbdbd"}  # fmt: skip

_PAGE = Template("""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>$title</title>
<style>
body { font-family: system-ui, sans-serif; margin: 0 auto; max-width: 1200px; padding: 0 18px;
       color: #222; background: #fafafa; }
section { background: #fff; border: 1px solid #ddd; border-radius: 6px; margin: 18px 0;
          padding: 12px 18px 14px; }
table { border-collapse: collapse; font-size: 13px; }
th, td { text-align: left; padding: 3px 12px 3px 0; border-bottom: 1px solid #eee; }
td { font-variant-numeric: tabular-nums; }
.grid { display: grid; grid-template-columns: repeat(auto-fill, minmax(520px, 1fr)); gap: 12px; }
.note { color: #666; font-size: 13px; }
footer { color: #666; font-size: 12px; text-align: center; padding: 0 0 24px; }
</style>
<script type="text/javascript">$plotlyjs</script>
</head>
<body>
<h1>$title</h1>
<section id="counts"><h2>Outcomes</h2>$counts</section>
$cases
<section id="worst"><h2>Worst runs</h2>
<p class="note">Failed and diverged runs first, then by $ranking (largest first).</p>
$worst</section>
<section id="histograms"><h2>Distributions over the completed runs</h2>
<div class="grid">$histograms</div></section>
<section id="against"><h2>Metrics against the swept keys</h2>
<div class="grid">$against</div></section>
<section id="summary"><h2>Every metric (completed runs)</h2>$table</section>
<footer>Written by flexlink $version on $created from $source.</footer>
</body>
</html>
""")


def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, float):
        return f"{value:.4g}"
    return html.escape(str(value))


def _outcome(row: Mapping[str, Any]) -> str:
    status = str(row.get("status"))
    if status == "complete" and row.get("health") == "unhealthy":
        return "unhealthy"
    return "pending" if status == "running" else status


def _value(row: Mapping[str, Any], name: str) -> float:
    v = row.get(name)
    return float(v) if isinstance(v, (int, float)) and v is not None else math.nan


def worst_runs(rows: Sequence[Mapping[str, Any]], count: int = 10) -> list[Mapping[str, Any]]:
    """The ``count`` worst runs: failed, then diverged, then by :data:`RANKING_METRIC`."""
    rank = {"failed": 0, "diverged": 1}

    def key(row: Mapping[str, Any]) -> tuple[int, float]:
        v = _value(row, RANKING_METRIC)
        return (rank.get(str(row.get("status")), 2), -v if math.isfinite(v) else math.inf)

    candidates = [r for r in rows if r.get("status") in ("failed", "diverged", "complete")]
    return sorted(candidates, key=key)[:count]


def _div(fig: Any, div_id: str) -> str:
    config = {"displaylogo": False, "responsive": True}
    return fig.to_html(full_html=False, include_plotlyjs=False, div_id=div_id, config=config)


def _histograms(rows: Sequence[Mapping[str, Any]], metrics: list[str]) -> str:
    import plotly.graph_objects as go

    completed = [r for r in rows if r.get("status") == "complete"]
    parts = []
    for name in metrics:
        values = [v for v in (_value(r, name) for r in completed) if math.isfinite(v)]
        fig = go.Figure(go.Histogram(x=values, name=name, marker_color=_COLOURS["complete"]))
        fig.update_layout(title=metric_label(name), height=320, template="plotly_white",
                          bargap=0.05,
                          margin={"l": 50, "r": 10, "t": 40, "b": 40},
                          xaxis_title=name, yaxis_title="runs")  # fmt: skip
        parts.append(_div(fig, f"hist-{name}"))
    return "\n".join(parts)


def _against(rows: Sequence[Mapping[str, Any]], axes: Sequence[str], metrics: list[str]) -> str:
    import plotly.graph_objects as go

    parts = []
    for a, axis in enumerate(axes):
        for name in metrics:
            fig = go.Figure()
            for outcome, colour in _COLOURS.items():
                chosen = [r for r in rows if _outcome(r) == outcome]
                if not chosen:
                    continue
                fig.add_trace(go.Scatter(
                    x=[r.get(axis) for r in chosen], y=[_value(r, name) for r in chosen],
                    mode="markers", name=outcome, marker={"color": colour, "size": 8},
                    text=[str(r["run_id"]) for r in chosen],
                    hovertemplate="run %{text}<br>%{x}: %{y}<extra></extra>",
                ))  # fmt: skip
            fig.update_layout(title=f"{metric_label(name)} against {axis}", height=340,
                              template="plotly_white",
                              margin={"l": 50, "r": 10, "t": 40, "b": 40},
                              xaxis_title=axis, yaxis_title=name)  # fmt: skip
            parts.append(_div(fig, f"vs-{a}-{name}"))
    return "\n".join(parts)


def _table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    lines = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in body)
    return f"<table><tr>{head}</tr>{lines}</table>"


def sweep_report_html(
    rows: Sequence[Mapping[str, Any]],
    axes: Sequence[str],
    summary: Mapping[str, Any],
    linked: set[str] | frozenset[str] = frozenset(),
    source: str = "",
) -> str:
    """The self-contained page of a sweep (content in the module doc).

    Parameters
    ----------
    rows
        The index rows.
    axes
        The swept keys.
    summary
        The summary (:func:`flexlink.studies.aggregate.summarize`).
    linked
        Run ids whose ``runs/<id>/report.html`` exists (linked from the worst runs).
    source
        The sweep directory (shown in the footer).
    """
    import plotly.offline

    present = [m for m in metric_columns(rows, axes)
               if any(math.isfinite(_value(r, m)) for r in rows)]  # fmt: skip
    metrics = [m for m in HEADLINE_METRICS if m in present] or present[:6]
    counts = _table(["outcome", "runs"], [[k, str(v)] for k, v in summary["counts"].items()])
    worst_body = []
    for row in worst_runs(rows):
        rid = html.escape(str(row["run_id"]))
        link = f'<a href="runs/{rid}/report.html">{rid}</a>' if row["run_id"] in linked else rid
        worst_body.append([link, html.escape(_outcome(row)),
                           *[_fmt(row.get(a)) for a in axes], _fmt(row.get(RANKING_METRIC)),
                           html.escape(why(row)[:300])])  # fmt: skip
    worst = _table(["run", "outcome", *axes, RANKING_METRIC, "why"], worst_body)
    stats = summary["metrics"]
    cases = ""
    if summary.get("cases"):
        body = []
        for name, case in summary["cases"].items():
            c = case["counts"]
            body.append([html.escape(name), str(c["completed"]), str(c["healthy"]),
                         str(c["diverged"] + c["failed"]),
                         *[_fmt(case["worst"].get(m)) for m in metrics]])  # fmt: skip
        header = ["case", "completed", "healthy", "diverged or failed",
                  *[f"worst {m}" for m in metrics]]  # fmt: skip
        cases = f'<section id="cases"><h2>Cases</h2>{_table(header, body)}</section>'
    table = _table(["metric", "n", "min", "median", "p95", "max"],
                   [[html.escape(metric_label(m)), str(s["n"]), *[_fmt(s[k]) for k in
                     ("min", "median", "p95", "max")]] for m, s in stats.items()])  # fmt: skip
    return _PAGE.substitute(
        title=f"Sweep of {summary['n_runs']} runs over {', '.join(axes) or 'seeds'}",
        plotlyjs=plotly.offline.get_plotlyjs(),
        counts=counts,
        cases=cases,
        ranking=html.escape(RANKING_METRIC),
        worst=worst,
        histograms=_histograms(rows, metrics),
        against=_against(rows, axes, metrics) or '<p class="note">No swept key.</p>',
        table=table,
        version=__version__,
        created=utc_now(),
        source=html.escape(source),
    )


def _robustness(run_dir: Path) -> dict[str, Any] | None:
    """The robustness summary of the run in ``run_dir``, from its stored settings (``None``
    when it has none to read: the report then says why)."""
    from flexlink.experiments.output import robustness_of_settings
    from flexlink.results.closed_loop_io import read_closed_loop

    try:
        settings = json.loads(str(read_closed_loop(run_dir).attrs.get("settings", "")))
    except (OSError, ValueError, RuntimeError):
        return None
    return robustness_of_settings(settings) if isinstance(settings, dict) and settings else None


def write_sweep_report(
    out: Path,
    rows: Sequence[Mapping[str, Any]],
    axes: Sequence[str],
    summary: Mapping[str, Any],
) -> Path:
    """Write the worst runs' own reports (when missing) and ``out/report.html``, atomically.

    A sweep's runs are written without their reports; the robustness summary a run's report
    shows is computed here, for the runs whose report is written.
    """
    from flexlink.results.report import REPORT_FILE, build_report

    linked = set()
    for row in worst_runs(rows, WORST_REPORTS):
        run_dir = out / "runs" / str(row["run_id"])
        if not (run_dir / REPORT_FILE).is_file():
            try:
                build_report(run_dir, robustness=_robustness(run_dir))
            except FlexlinkError:
                continue  # a failed run may have no run.nc: listed, not linked
        linked.add(str(row["run_id"]))
    page = sweep_report_html(rows, axes, summary, linked, source=str(out))
    return write_text_atomic(page, out / SWEEP_REPORT_FILE)
