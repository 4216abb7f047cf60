"""The health verdict of a completed run: did it do its job, not only finish?

A run can complete without diverging and still fail: torques pinned at their bounds, a joint
error of tens of degrees, or an estimator whose innovations are far from consistent. The limits
(an experiment's ``[limits]`` table, each check switched off by ``false``) are:

* ``joint_error_max_deg``: the largest joint error (default 0.12°, the paper's bound);
* ``cartesian_error_max_mm``: the largest end-effector error (default 1.5 mm);
* ``saturated_fraction_max``: the share of samples with a torque at a bound (default 5 %);
* ``nis_band``: the mean normalised innovation squared (NIS) of the EKF must lie in a two-sided
  χ² interval of probability ``nis_probability`` (default 0.99). ``"sample"`` (default) takes
  the interval of one sample's NIS, χ²(m) for m measurements: a check of gross inconsistency
  (an estimator that ignores its sensors or trusts them blindly). ``"mean"`` takes that of the
  mean of N independent samples, χ²(N m) / N: the textbook consistency test, strict because
  real innovations are correlated in time. The NIS of the filter's start-up transient (before
  ``nis_from_s``, default 50 ms) is left out, and a run with fewer than
  :data:`MIN_NIS_SAMPLES` samples after it is not judged on its NIS.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.stats import chi2

from flexlink.simulation.closed_loop import ClosedLoopResult

__all__ = ["MIN_NIS_SAMPLES", "assess_health", "nis_interval", "saturated_fraction"]

MIN_NIS_SAMPLES = 50
"""Fewest samples whose mean NIS is judged (a shorter mean says little)."""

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


def nis_interval(band: str, probability: float, n_measurements: int, n_samples: int) -> tuple:
    """The two-sided χ² interval of probability ``probability`` for the mean NIS.

    Parameters
    ----------
    band
        ``"sample"`` (χ²(m)) or ``"mean"`` (χ²(N m) / N).
    probability
        Probability of the interval, in (0, 1).
    n_measurements
        m, the measurements per sample.
    n_samples
        N, the samples averaged.

    Returns
    -------
    tuple of float
        ``(low, high)``.
    """
    tail = 0.5 * (1.0 - probability)
    if band == "sample":
        return float(chi2.ppf(tail, n_measurements)), float(chi2.ppf(1.0 - tail, n_measurements))
    dof = n_measurements * n_samples
    return float(chi2.ppf(tail, dof)) / n_samples, float(chi2.ppf(1.0 - tail, dof)) / n_samples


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
        ``joint_error_max_deg``, ``cartesian_error_max_mm``, ``saturated_fraction_max`` (a
        number, or ``False`` for no check), ``nis_band`` (``"sample"``, ``"mean"`` or
        ``False``) and ``nis_probability``.
    torque_bounds_Nm
        The controller's torque bounds ``(min, max)``.

    Returns
    -------
    dict
        ``health`` (``"healthy"``, ``"unhealthy"``, or ``None`` for a run that did not
        complete), ``health_reasons`` (one line per broken limit), ``torque_saturated_fraction``
        and ``nis_interval`` (``[low, high]`` or ``None``).
    """
    reasons: list[str] = []
    saturated = saturated_fraction(result.tau, *torque_bounds_Nm)
    nis = np.asarray(result.nis, dtype=float)
    t = np.asarray(result.t, dtype=float)
    nis = nis[np.isfinite(nis) & (t >= limits.get("nis_from_s", 0.0))]
    band = limits.get("nis_band", False)
    interval = None
    if band and nis.size >= MIN_NIS_SAMPLES:
        interval = nis_interval(band, limits["nis_probability"], len(result.y_names), nis.size)

    def exceeds(value: float | None, key: str, what: str, unit: str) -> None:
        bound = limits.get(key, False)
        if bound is not False and (value is None or not value <= bound):
            shown = "not finite" if value is None else f"{value:.4g}{unit}"
            reasons.append(f"{what} {shown} > {bound:g}{unit} (limits.{key})")

    joint = [v for v in metrics.get("joint_error_max_deg", []) if v is not None]
    exceeds(max(joint) if joint else None, "joint_error_max_deg", "joint error", "°")
    exceeds(metrics.get("cartesian_error_max_mm"), "cartesian_error_max_mm",
            "end-effector error", " mm")  # fmt: skip
    exceeds(saturated, "saturated_fraction_max", "share of samples with a saturated torque", "")
    if interval is not None:
        mean = float(np.mean(nis))
        if not interval[0] <= mean <= interval[1]:
            reasons.append(
                f"EKF NIS mean {mean:.4g} outside the {limits['nis_probability']:g} χ² interval "
                f"[{interval[0]:.4g}, {interval[1]:.4g}] (limits.nis_band = {band!r})"
            )
    verdict = "unhealthy" if reasons else "healthy"
    return {
        "health": verdict if result.completed else None,
        "health_reasons": reasons,
        "torque_saturated_fraction": saturated,
        "nis_interval": list(interval) if interval is not None else None,
    }
