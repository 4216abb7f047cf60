"""The estimator-consistency test: calibrated on sequences whose truth is known, then shown on
the closed loop of the nominal rig with a consistent filter and with filters told 3× too little
and 3× too much measurement noise."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter
from scipy.stats import chi2

from flexlink.results.consistency import (
    MIN_NIS_SAMPLES,
    integrated_autocorrelation_time,
    nis_consistency,
)

CONSISTENT_FACTOR = 4.0
"""The measurement-noise factor that makes the paper's EKF consistent on its nominal rig: its
tested NIS mean was 3.57–4.27 over 19 of 20 seeds (5.43 on one, outside its band); with the
shipped 2.5 it is 5.2–6.7 (the 2-element model's numerical prediction error and the
quantisation are not in the filter's noise), inside the band in 1 of 8 seeds, and 7.5 gives
2.0–2.3."""


def _ar1(phi: float, n: int, rng: np.random.Generator, columns: int = 1) -> np.ndarray:
    """Unit-variance AR(1) sequences (``columns`` of them): correlated, marginally N(0, 1)."""
    e = rng.standard_normal((n + 2000, columns)) * np.sqrt(1.0 - phi**2)
    return lfilter([1.0], [1.0, -phi], e, axis=0)[2000:]


@pytest.mark.parametrize("phi", [0.0, 0.5, 0.9])
def test_autocorrelation_time_of_an_ar1_process(phi: float) -> None:
    """τ = (1 + φ) / (1 − φ) for an AR(1) process, the independent oracle."""
    x = _ar1(phi, 200_000, np.random.default_rng(1))[:, 0]
    assert integrated_autocorrelation_time(x) == pytest.approx((1 + phi) / (1 - phi), rel=0.08)


def _correlated_nis(phi: float, n: int, m: int, seed: int) -> np.ndarray:
    """The NIS of innovations that are correct in covariance but correlated in time: the sum of
    squares of m unit-variance AR(1) sequences, exactly χ²(m) at every sample."""
    return np.sum(_ar1(phi, n, np.random.default_rng(seed), m) ** 2, axis=1)


def test_a_consistent_filter_with_correlated_innovations_is_accepted() -> None:
    """The textbook band for N independent χ²(m) samples rejects almost every such filter; this
    test accepts at about its nominal probability (0.95)."""
    n, m, t = 1200, 4, np.arange(1200) * 1e-3
    accepted, textbook = 0, 0
    for seed in range(100):
        nis = _correlated_nis(0.95, n, m, seed)
        accepted += bool(nis_consistency(t, nis, m, from_s=0.0)["estimator_consistent"])
        low, high = chi2.ppf([0.025, 0.975], n * m) / n
        textbook += bool(low <= nis.mean() <= high)
    assert accepted >= 88, accepted
    assert textbook <= 50, textbook


@pytest.mark.parametrize("scale", [1 / 3, 3.0])
def test_a_filter_wrong_by_three_in_its_innovation_covariance_is_rejected(scale: float) -> None:
    """The same innovations with the covariance the filter assumes 3× off either way."""
    n, m, t = 1200, 4, np.arange(1200) * 1e-3
    rejected = sum(
        nis_consistency(t, scale * _correlated_nis(0.95, n, m, seed), m, from_s=0.0)[
            "estimator_consistent"
        ]
        is False
        for seed in range(50)
    )
    assert rejected == 50


def test_a_diverging_filter_cannot_widen_its_own_band() -> None:
    """Innovations growing without bound spread as much as they grow: the band comes from the
    variance a consistent filter has, so the run is rejected however correlated it is."""
    t = np.arange(1200) * 1e-3
    nis = _correlated_nis(0.95, 1200, 4, 0) * np.exp(t / 0.1)
    verdict = nis_consistency(t, nis, 4, from_s=0.0)
    assert verdict["estimator_consistent"] is False
    assert verdict["nis_test_band"][1] < 12.0  # no wider than one χ²(4) sample's 95 % interval


def test_too_short_a_run_is_not_tested_and_says_why() -> None:
    t = np.arange(MIN_NIS_SAMPLES + 49) * 1e-3
    nis = np.random.default_rng(0).chisquare(4, t.size)
    verdict = nis_consistency(t, nis, 4, from_s=0.05)  # the first 50 samples are left out
    assert verdict["estimator_consistent"] is None
    assert verdict["nis_test_samples"] == MIN_NIS_SAMPLES - 1
    assert (
        "not tested" in verdict["nis_test_note"]
        and str(MIN_NIS_SAMPLES) in verdict["nis_test_note"]
    )
    no_nis = nis_consistency(t, np.full(t.size, np.nan), 4)
    assert no_nis["estimator_consistent"] is None and "no NIS" in no_nis["nis_test_note"]


def _paper_verdicts(factor: float, seeds: range) -> list[bool | None]:
    from flexlink.experiments.runner import Experiment

    verdicts = []
    for seed in seeds:
        run = Experiment.load(
            "paper", {"seed": seed, "estimator.measurement_noise_factor": factor}
        ).run()
        assert run.completed
        verdicts.append(run.metrics["estimator_consistent"])
    return verdicts


@pytest.mark.parametrize(
    ("factor", "consistent"),
    [(CONSISTENT_FACTOR, True), (CONSISTENT_FACTOR / 3, False), (3 * CONSISTENT_FACTOR, False)],
)
def test_the_nominal_rigs_filter_is_judged_right(factor: float, consistent: bool) -> None:
    """One seed of the paper's run on its nominal rig: the consistent filter passes, filters
    told 3× too little or 3× too much measurement noise fail."""
    assert _paper_verdicts(factor, range(1)) == [consistent]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("factor", "consistent"),
    [(CONSISTENT_FACTOR, True), (CONSISTENT_FACTOR / 3, False), (3 * CONSISTENT_FACTOR, False)],
)
def test_the_nominal_rigs_filter_is_judged_right_over_20_seeds(
    factor: float, consistent: bool
) -> None:
    """20 seeds of the sensors' noise: the consistent filter is accepted in at least 18, the
    filters 3× off rejected in at least 18."""
    verdicts = _paper_verdicts(factor, range(20))
    assert sum(v is consistent for v in verdicts) >= 18, verdicts
