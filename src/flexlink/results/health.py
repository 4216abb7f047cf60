"""The health verdict of a completed run, from its outcomes: did it do its job, not only finish?

A run is unhealthy when it completed but broke one of its experiment's ``[limits]``; a run that
did not complete has no health (``None``: it diverged, failed or was interrupted). Each limit
bounds one metric of the run, named in :data:`LIMITS`, and ``false`` switches it off:

* ``joint_error_max_deg``: the largest joint error against the **plan** (the paper's 0.12°);
* ``joint_tracking_error_max_deg``: the largest joint error against the **crank reference**
  (the plan plus any bending compensation);
* ``cartesian_error_max_mm``: the largest end-effector error;
* ``residual_vibration_max_mm``: the residual vibration after the motion;
* ``saturated_fraction_max``: the share of samples with a torque at a bound;
* ``qp_failures_max``: the QP solves that failed.

A limit whose metric the run could not measure (the residual vibration of a run cut short
before the motion ended) is "not tested": listed in ``limits_not_tested``, not a failure.

The estimator's consistency (:mod:`flexlink.results.consistency`) is a verdict of its own,
``estimator_consistent``: an inconsistent estimator is a warning (``estimator_warning``), and
makes the run unhealthy only with ``require_consistent_estimator = true``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from flexlink.results.consistency import nis_consistency
from flexlink.simulation.closed_loop import ClosedLoopResult

__all__ = ["LIMITS", "assess_health", "saturated_fraction"]

LIMITS: dict[str, tuple[str, str, str]] = {
    "joint_error_max_deg": ("joint_error_max_deg", "joint error against the plan", "°"),
    "joint_tracking_error_max_deg": (
        "joint_tracking_error_max_deg", "joint error against the crank reference", "°",
    ),
    "cartesian_error_max_mm": ("cartesian_error_max_mm", "end-effector error", " mm"),
    "residual_vibration_max_mm": ("residual_vibration_mm", "residual vibration", " mm"),
    "saturated_fraction_max": (
        "torque_saturated_fraction", "share of samples with a saturated torque", "",
    ),
    "qp_failures_max": ("qp_failures", "failed QP solves", ""),
}  # fmt: skip
"""Each limit of ``[limits]``: the metric it bounds, what that is, and its unit."""

_AT_BOUND = 1e-6
"""A torque within this fraction of the bound range of a bound counts as saturated."""


def saturated_fraction(tau: np.ndarray, w_min: float, w_max: float) -> float:
    """Share of the samples (rows of ``tau``) in which some torque sits at a bound."""
    tau = np.asarray(tau, dtype=float)
    if tau.size == 0:
        return 0.0
    tol = _AT_BOUND * (w_max - w_min)
    at_bound = (tau >= w_max - tol) | (tau <= w_min + tol)
    return float(np.mean(np.any(at_bound.reshape(tau.shape[0], -1), axis=1)))


def _worst(value: Any) -> tuple[float | None, str]:
    """The largest entry of a metric and its label suffix (``[j]`` for per-joint lists)."""
    if isinstance(value, list):
        entries = [(v, j) for j, v in enumerate(value, start=1) if v is not None]
        if len(entries) < len(value):
            return None, ""
        v, j = max(entries) if entries else (None, 0)
        return v, f"[{j}]"
    return value, ""


def _consistency_warning(c: Mapping[str, Any]) -> str | None:
    if c["estimator_consistent"] is not False:
        return None
    mean, (low, high) = c["nis_test_mean"], c["nis_test_band"]
    which = "over-confident" if mean > high else "under-confident"
    return (
        f"estimator inconsistent ({which}): nis_test_mean {mean:.4g} outside "
        f"[{low:.4g}, {high:.4g}], the {c['nis_test_probability']:g} band for {c['nis_dof']} "
        f"measurements and {c['nis_effective_samples']:.3g} effective samples"
    )


def assess_health(
    result: ClosedLoopResult,
    metrics: Mapping[str, Any],
    limits: Mapping[str, Any],
    torque_bounds_Nm: tuple[float, float],
) -> dict[str, Any]:
    """The verdict of a run against ``limits`` (the keys of an experiment's ``[limits]``).

    Parameters
    ----------
    result
        The recorded run.
    metrics
        Its metrics (:func:`~flexlink.results.metrics.compute_metrics`).
    limits
        The bounds of :data:`LIMITS` (a number, or ``False`` for no check),
        ``require_consistent_estimator``, and the consistency test's ``nis_from_s`` and
        ``nis_probability``.
    torque_bounds_Nm
        The torque bounds ``(min, max)`` the saturation is measured against.

    Returns
    -------
    dict
        ``health`` (``"healthy"``, ``"unhealthy"``, or ``None`` for a run that did not
        complete), ``health_reasons`` (one line per broken limit, quoting the metric by name),
        ``limits_not_tested`` (one line per limit the run could not test),
        ``torque_saturated_fraction``, the consistency verdict
        (:func:`~flexlink.results.consistency.nis_consistency`) and ``estimator_warning``.
    """
    measured = dict(metrics)
    measured["torque_saturated_fraction"] = saturated_fraction(result.tau, *torque_bounds_Nm)
    consistency = nis_consistency(
        result.t, result.nis, len(result.y_names),
        from_s=limits.get("nis_from_s", 0.05), probability=limits.get("nis_probability", 0.95),
    )  # fmt: skip
    reasons: list[str] = []
    not_tested: list[str] = []
    for key, (metric, what, unit) in LIMITS.items():
        bound = limits.get(key, False)
        if bound is False or bound is None:
            continue
        if metric not in measured:
            not_tested.append(f"limits.{key}: the run does not measure {metric}")
            continue
        value, which = _worst(measured[metric])
        if value is None:
            if metric == "residual_vibration_mm" and measured[metric] is None:
                not_tested.append(f"limits.{key}: the run ended before the motion did")
            else:
                reasons.append(f"{metric} is not finite (limits.{key} = {bound:g}{unit})")
        elif not value <= bound:
            reasons.append(f"{what}: {metric}{which} {value:.4g}{unit} > {bound:g}{unit} "
                           f"(limits.{key})")  # fmt: skip
    warning = _consistency_warning(consistency)
    if limits.get("require_consistent_estimator", False):
        if warning is not None:
            reasons.append(f"{warning} (limits.require_consistent_estimator)")
        elif consistency["estimator_consistent"] is None:
            not_tested.append(
                f"limits.require_consistent_estimator: {consistency['nis_test_note']}"
            )
    verdict = "unhealthy" if reasons else "healthy"
    return {
        "health": verdict if result.completed else None,
        "health_reasons": reasons,
        "limits_not_tested": not_tested,
        "torque_saturated_fraction": measured["torque_saturated_fraction"],
        **consistency,
        "estimator_warning": warning,
    }
