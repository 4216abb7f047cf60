"""Is the estimator consistent? A test of its normalised innovations that holds in time.

A consistent filter's normalised innovation squared ``NIS(k) = νᵀ S⁻¹ ν`` has mean ``m``, the
number of measurements. The textbook test takes the ``N`` samples of a run as independent
χ²(m) draws, so that the mean of ``N`` of them lies within ``χ²(N m) / N``: ±4 % at N = 1000.
The innovations of a filter running on a plant are neither: quantisation, the model's missing
high modes and the slowly varying operating point make them correlated over tens of samples
(an integrated autocorrelation time of 30–90 samples on the paper's run), so that test rejects
every real filter.

This test asks the same question, whether ``E[NIS] = m``, with the number of independent
samples the run really holds:

1. the samples before ``from_s`` (the filter's start-up transient) and non-finite ones are left
   out; ``N`` remain;
2. the integrated autocorrelation time ``τ`` of the NIS sequence is estimated with Geyer's
   initial positive sequence (the sum of the autocorrelations, taken in adjacent pairs while a
   pair is positive), and ``N_eff = N / τ``, kept within ``[1, N]``, is its effective sample
   size;
3. the filter is consistent when the mean lies in the two-sided χ² band of probability
   ``probability`` for the mean of ``N_eff`` independent χ²(m) samples,
   ``χ²(N_eff m) / N_eff``: the textbook band with the effective sample size. It is reported
   as ``nis_test_band``.

The band's width comes from the χ² variance a consistent filter has (``2m``), not from the run's
own spread: a diverging or badly mismatched filter, whose NIS spreads as much as it grows,
cannot widen its own band. With ``N_eff = 1`` (innovations correlated over the whole run) the
band is that of one sample's χ²(m), the most a correlated run can be allowed.

A run with fewer than :data:`MIN_NIS_SAMPLES` tested samples is not tested
(``estimator_consistent`` is ``None``, and ``nis_test_note`` says why). An estimator without a
NIS is not tested either.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.stats import chi2

__all__ = [
    "MIN_NIS_SAMPLES",
    "integrated_autocorrelation_time",
    "nis_consistency",
]

MIN_NIS_SAMPLES = 50
"""Fewest tested samples: below this the autocorrelation itself cannot be estimated."""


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
    n_eff = float(min(x.size, max(1.0, x.size / tau)))
    verdict["nis_autocorrelation_time"] = tau if np.isfinite(tau) else None
    verdict["nis_effective_samples"] = n_eff
    tail = 0.5 * (1.0 - probability)
    dof = n_eff * n_measurements
    low, high = (float(chi2.ppf(p, dof)) / n_eff for p in (tail, 1.0 - tail))
    verdict["nis_test_band"] = [low, high]
    verdict["estimator_consistent"] = bool(low <= float(np.mean(x)) <= high)
    return verdict
