"""The end-of-run summary a person reads: a table of the run's figures, with units and targets.

Each row is ``(figure, value, target)``: the value rounded to 4 significant digits in the unit
the label names (degrees, millimetres, N m), the target the bound of the experiment's
``[limits]`` that applies to it, or the paper's own figure where the paper gives one. The
exact values stay in ``metrics.json`` (and ``--json``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["PAPER_JOINT_ERROR_DEG", "summary_rows", "summary_table"]

PAPER_JOINT_ERROR_DEG = 0.12
"""The paper's headline: joint errors against the plan never above 0.12°."""


def _num(value: Any, scale: float = 1.0) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | float):
        return f"{value * scale:.4g}"
    return str(value)


def _nums(values: Any, scale: float = 1.0) -> str:
    if isinstance(values, Mapping):
        return ", ".join(f"{k} {_num(v, scale)}" for k, v in values.items())
    if isinstance(values, list | tuple):
        return ", ".join(_num(v, scale) for v in values)
    return _num(values, scale)


def _bound(limits: Mapping[str, Any], key: str, unit: str, scale: float = 1.0) -> str:
    bound = limits.get(key, False)
    if bound is False or bound is None:
        return ""
    return f"≤ {bound * scale:g}{unit} (limits.{key})"


def summary_rows(
    metrics: Mapping[str, Any], limits: Mapping[str, Any] | None = None
) -> list[tuple[str, str, str]]:
    """The rows ``(figure, value, target)`` of a run's summary.

    Parameters
    ----------
    metrics
        The run's metrics (``metrics.json``).
    limits
        The experiment's ``[limits]``, for the targets (none shown without).

    Returns
    -------
    list of tuple of str
    """
    m, lim = metrics, limits or {}
    paper = f"paper: ≤ {PAPER_JOINT_ERROR_DEG:g}°"
    joint_target = "; ".join(filter(None, [_bound(lim, "joint_error_max_deg", "°"), paper]))
    status = str(m.get("status", "complete" if m.get("completed") else "incomplete"))
    health = m.get("health") or "–"
    rows = [
        ("status", status if status == "complete" else f"{status}: {m.get('message', '')}", ""),
        ("health", health, "; ".join(m.get("health_reasons") or [])),
        ("joint error vs plan, max [deg]", _nums(m.get("joint_error_max_deg")), joint_target),
        ("joint error vs plan, rms [deg]", _nums(m.get("joint_error_rms_deg")), ""),
        ("joint error vs crank reference, max [deg]",
         _nums(m.get("joint_tracking_error_max_deg")),
         _bound(lim, "joint_tracking_error_max_deg", "°")),
        ("joint error vs crank reference, rms [deg]",
         _nums(m.get("joint_tracking_error_rms_deg")), ""),
        ("crank reference offset from plan, max [deg]", _nums(m.get("reference_offset_max_deg")),
         ""),
        ("end-effector error, max [mm]", _num(m.get("cartesian_error_max_mm")),
         _bound(lim, "cartesian_error_max_mm", " mm")),
        ("end-effector error, rms [mm]", _num(m.get("cartesian_error_rms_mm")), ""),
        ("residual vibration [mm]", _num(m.get("residual_vibration_mm")),
         _bound(lim, "residual_vibration_max_mm", " mm")),
        ("elastic outputs, max [mm]", _nums(m.get("elastic_max_m"), 1e3), ""),
        ("elastic outputs after the motion, max [mm]",
         _nums(m.get("elastic_residual_max_m"), 1e3), ""),
        ("torque, max [N m]", _nums(m.get("torque_max_Nm")), ""),
        ("torque rate, max [N m/s]", _nums(m.get("torque_rate_max_Nm_s")), ""),
        ("samples with a saturated torque [%]", _num(m.get("torque_saturated_fraction"), 100.0),
         _bound(lim, "saturated_fraction_max", " %", 100.0)),
        ("failed QP solves", _num(m.get("qp_failures")), _bound(lim, "qp_failures_max", "")),
    ]  # fmt: skip
    if m.get("nis_dof"):
        band = m.get("nis_test_band")
        target = (f"{_num(band[0])} to {_num(band[1])} (the {m.get('nis_test_probability'):g} "
                  f"band for {m['nis_dof']} measurements)" if band else "")  # fmt: skip
        rows += [
            ("estimator NIS mean, tested [1]", _num(m.get("nis_test_mean")), target),
            ("estimator consistent",
             "not tested" if m.get("estimator_consistent") is None
             else _num(m.get("estimator_consistent")),
             m.get("nis_test_note") or ""),
        ]  # fmt: skip
    step = m.get("controller_step_ms") or {}
    rows += [
        ("controller step median / p99 / max [ms]",
         " / ".join(_num(step.get(k)) for k in ("median", "p99", "max")), ""),
        ("simulated [s] / wall time [s]",
         f"{_num(m.get('simulated_s'))} / {_num(m.get('wall_time_s'))}", ""),
    ]  # fmt: skip
    for line in m.get("limits_not_tested") or []:
        rows.append(("not tested", line, ""))
    return rows


def summary_table(metrics: Mapping[str, Any], limits: Mapping[str, Any] | None = None) -> str:
    """:func:`summary_rows` as aligned text, one row a line, the targets after the values."""
    rows = summary_rows(metrics, limits)
    width = max(len(r[0]) for r in rows)
    value_width = min(40, max(len(r[1]) for r in rows))
    lines = []
    for figure, value, target in rows:
        line = f"{figure:<{width}}  {value:<{value_width}}  {target}".rstrip()
        lines.append(line)
    return "\n".join(lines)
