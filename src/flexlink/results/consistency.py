"""Is the estimator consistent? A test of its normalised innovations that holds in time.

A consistent filter's normalised innovation squared ``NIS(k) = νᵀ S⁻¹ ν`` has mean ``m``, the
number of measurements. The textbook test takes the ``N`` samples of a run as independent
χ²(m) draws, so that the mean of ``N`` of them lies within ``χ²(N m) / N``: ±4 % at N = 1000.
The innovations of a filter running on a plant are neither: quantisation, the model's missing
high modes and the slowly varying operating point make them correlated over tens of samples
(an integrated autocorrelation time of 30–90 samples on the paper's run), so that test rejects
every real filter.

This test asks the same question, whether ``E[NIS] = m``, with the uncertainty of the mean
measured on the run itself:

1. the samples before ``from_s`` (the filter's start-up transient) and non-finite ones are left
   out; ``N`` remain;
2. the integrated autocorrelation time ``τ`` of the NIS sequence is estimated with Geyer's
   initial positive sequence (the sum of the autocorrelations, taken in adjacent pairs while a
   pair is positive), and ``N_eff = N / τ`` is its effective sample size;
3. the standard error of the mean is ``s / √N_eff`` (``s`` the sample standard deviation: no
   χ² shape is assumed), and the filter is consistent when ``|mean − m|`` is at most the
   two-sided Student-t quantile of probability ``probability`` with ``N_eff − 1`` degrees of
   freedom times that error. The band ``m ± t·se`` is reported as ``nis_test_band``.

A run with fewer than :data:`MIN_NIS_SAMPLES` tested samples or fewer than
:data:`MIN_EFFECTIVE_SAMPLES` effective ones is not tested (``estimator_consistent`` is
``None``, and ``nis_test_note`` says why). An estimator without a NIS is not tested either.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.stats import t as student_t

__all__ = [
    "MIN_EFFECTIVE_SAMPLES",
    "MIN_NIS_SAMPLES",
    "integrated_autocorrelation_time",
    "nis_consistency",
]

MIN_NIS_SAMPLES = 50
"""Fewest tested samples: below this the autocorrelation itself cannot be estimated."""
MIN_EFFECTIVE_SAMPLES = 4
"""Fewest effective samples: below this the standard error of the mean is itself too uncertain
for a verdict. The Student-t quantile widens the band as they fall (3.2 standard errors at 4,
2.1 at the 15–40 of the paper's 1.2 s run), so a short run is judged only on what it shows."""


def integrated_autocorrelation_time(x: np.ndarray) -> float:
    """Integrated autocorrelation time ``τ = 1 + 2 Σ_k ρ_k`` of a sequence, in samples.

    Geyer's initial positive sequence estimator: the autocorrelations are summed in adjacent
    pairs ``ρ_2j + ρ_2j+1`` up to the first pair that is not positive. ``τ`` is 1 for
    independent samples and ``(1 + φ) / (1 − φ)`` for an AR(1) process of coefficient ``φ``.

    Parameters
    ----------
    x
        The sequence, 1-D, finite, at least 4 samples.

    Returns
    -------
    float
        ``τ ≥ 1`` (a constant sequence gives ``inf``).
    """
    x = np.asarray(x, dtype=float) - np.mean(x)
    n = x.size
    spectrum = np.fft.rfft(x, 2 * n)
    acov = np.fft.irfft(spectrum * np.conj(spectrum))[:n]
    if not acov[0] > 0.0:
        return float("inf")
    rho = acov / acov[0]
    pairs = rho[: 2 * (n // 2)].reshape(-1, 2).sum(axis=1)
    positive = np.flatnonzero(pairs <= 0.0)
    kept = pairs[: positive[0]] if positive.size else pairs
    return float(max(1.0, -1.0 + 2.0 * np.sum(kept)))


def nis_consistency(
    t: np.ndarray,
    nis: np.ndarray,
    n_measurements: int,
    from_s: float = 0.05,
    probability: float = 0.95,
) -> dict[str, Any]:
    """The consistency verdict of an estimator from its NIS sequence (method: module docstring).

    Parameters
    ----------
    t
        Sample times (s).
    nis
        The NIS at each sample (NaN where there was none).
    n_measurements
        ``m``, the measurements per sample: the mean of a consistent filter's NIS.
    from_s
        Samples before this time (the filter's start-up transient) are not tested.
    probability
        Probability of the acceptance band, in (0, 1).

    Returns
    -------
    dict
        ``estimator_consistent`` (``True``, ``False`` or ``None`` when not tested),
        ``nis_test_mean``, ``nis_test_samples``, ``nis_effective_samples``,
        ``nis_autocorrelation_time`` (samples), ``nis_test_band`` (``[low, high]`` for the mean),
        ``nis_test_probability``, ``nis_dof`` (``m``) and ``nis_test_note`` (why a run was not
        tested, else ``""``).
    """
    t = np.asarray(t, dtype=float)
    nis = np.asarray(nis, dtype=float)
    x = nis[np.isfinite(nis) & (t >= from_s)]
    verdict: dict[str, Any] = {
        "estimator_consistent": None,
        "nis_test_mean": float(np.mean(x)) if x.size else None,
        "nis_test_samples": int(x.size),
        "nis_effective_samples": None,
        "nis_autocorrelation_time": None,
        "nis_test_band": None,
        "nis_test_probability": float(probability),
        "nis_dof": int(n_measurements),
        "nis_test_note": "",
    }
    if n_measurements < 1 or not np.any(np.isfinite(nis)):
        verdict["nis_test_note"] = "the estimator reports no NIS"
        return verdict
    if x.size < MIN_NIS_SAMPLES:
        verdict["nis_test_note"] = (
            f"not tested: {x.size} samples after {from_s:g} s, the test needs {MIN_NIS_SAMPLES}"
        )
        return verdict
    tau = integrated_autocorrelation_time(x)
    n_eff = x.size / tau
    verdict["nis_autocorrelation_time"] = tau if np.isfinite(tau) else None
    verdict["nis_effective_samples"] = float(n_eff)
    if n_eff < MIN_EFFECTIVE_SAMPLES:
        verdict["nis_test_note"] = (
            f"not tested: {n_eff:.3g} effective samples (autocorrelation time {tau:.3g} "
            f"samples), the test needs {MIN_EFFECTIVE_SAMPLES}; run longer"
        )
        return verdict
    half = float(student_t.ppf(0.5 * (1.0 + probability), n_eff - 1.0)) * float(
        np.std(x, ddof=1) / np.sqrt(n_eff)
    )
    m = float(n_measurements)
    verdict["nis_test_band"] = [max(0.0, m - half), m + half]
    verdict["estimator_consistent"] = bool(abs(float(np.mean(x)) - m) <= half)
    return verdict
