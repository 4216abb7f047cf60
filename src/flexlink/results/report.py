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
:func:`decimate`), so that a report stays a few megabytes whatever the run length. The plots are
drawn by :mod:`flexlink.results.report_plots`.

The robustness section shows what the run stored when it was written (the attribute
:data:`ROBUSTNESS_ATTR` of ``run.nc``): the report computes nothing about the controller itself.
"""

from __future__ import annotations

import html
import json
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
from flexlink.errors import ConfigurationError
from flexlink.results.closed_loop_io import METRICS_FILE, RUN_FILE, read_closed_loop, read_metrics
from flexlink.results.compare import format_value
from flexlink.results.report_plots import decimate, report_plots
from flexlink.results.summary import summary_rows

__all__ = [
    "DEFAULT_MAX_POINTS",
    "REPORT_FILE",
    "REPORT_SUFFIXES",
    "ROBUSTNESS_ATTR",
    "build_report",
    "check_run_dir",
    "decimate",
    "report_html",
]

REPORT_FILE = "report.html"
"""Default name of the report in a run directory."""

REPORT_SUFFIXES = (".html", ".htm")
"""Accepted suffixes of a report file."""

ROBUSTNESS_ATTR = "robustness"
"""Attribute of ``run.nc`` holding the robustness summary the report shows (JSON), computed when
the run was written."""

NOT_STORED = (
    "Not stored with this run: the robustness summary is computed when <code>flexlink run</code> "
    "writes a run with its report."
)

DEFAULT_MAX_POINTS = 4000
"""Largest number of points kept per plotted trace (see :func:`decimate`)."""


def _robustness_html(summary: Mapping[str, Any] | None) -> str:
    """The mismatch grid and disk margins of the run's controller, as an HTML fragment.

    ``summary`` is what the run stored (:data:`ROBUSTNESS_ATTR`): the summary of
    :func:`flexlink.experiments.robustness.robustness_summary`, ``{"unavailable": reason}``, or
    ``None`` for a run that stored none.
    """
    if not summary:
        return f'<p class="note">{NOT_STORED}</p>'
    if "unavailable" in summary:
        return f'<p class="note">Not available: {html.escape(str(summary["unavailable"]))}</p>'
    try:
        return _robustness_table(summary)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        return f'<p class="note">Not available: the stored summary is not valid ({exc})</p>'


def _robustness_table(summary: Mapping[str, Any]) -> str:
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
    robustness: Mapping[str, Any] | None = None,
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
    robustness
        The robustness summary to show; by default the one stored in the dataset's
        :data:`ROBUSTNESS_ATTR` attribute (a run without one says it is not stored).

    Returns
    -------
    str
        The whole page; it loads nothing from the network.
    """
    import plotly.offline

    settings = _json_attr(ds, "settings")
    if metrics is None:
        metrics = _json_attr(ds, "metrics")
    plots = report_plots(ds, settings, max_points)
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
    limits = settings.get("limits") if isinstance(settings, Mapping) else None
    required = isinstance(limits, Mapping) and limits.get("require_consistent_estimator")
    if warning and not required:  # when a limit requires it, it is among the reasons above
        extra.append(f'<p class="warning"><strong>Warning:</strong> {html.escape(str(warning))}'
                     " (a warning: no limit requires a consistent estimator)</p>")  # fmt: skip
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
        robustness=_robustness_html(robustness or _json_attr(ds, ROBUSTNESS_ATTR))
        if settings
        else "<p>No settings stored.</p>",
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
    robustness: Mapping[str, Any] | None = None,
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
    robustness
        The robustness summary to show instead of the one the run stored (see
        :func:`report_html`).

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
    check_writable_file(target, "report file", force, REPORT_SUFFIXES, "force=True")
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
    page = report_html(ds, metrics, source=str(run_dir), max_points=max_points,
                       robustness=robustness)  # fmt: skip
    return write_text_atomic(page, target)
