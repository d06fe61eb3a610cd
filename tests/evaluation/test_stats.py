"""Fréchet distance, diversity, reference normalisation and the bootstrap (evaluation.stats)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import linalg

from cc_motiongen.errors import DataError, ShapeError
from cc_motiongen.evaluation.stats import (
    Estimate,
    bootstrap_frechet,
    bootstrap_mean,
    bootstrap_statistic,
    diversity,
    frechet_distance,
    frechet_distance_batch,
    normalize_to_reference,
)


def correlated(n: int, d: int, seed: int) -> np.ndarray:
    """``(n, d)`` rows with a full, non-diagonal covariance."""
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, d)) @ rng.normal(size=(d, d)) + rng.normal(size=d)


def reference_fid(a: np.ndarray, b: np.ndarray) -> float:
    """The pytorch-fid formula with scipy.linalg.sqrtm, as an independent implementation."""
    mu1, mu2 = a.mean(axis=0), b.mean(axis=0)
    s1, s2 = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    covmean = linalg.sqrtm(s1 @ s2).real
    diff = mu1 - mu2
    return float(diff @ diff + np.trace(s1) + np.trace(s2) - 2.0 * np.trace(covmean))


# ---------------------------------------------------------------- Fréchet distance


def test_frechet_distance_of_a_set_with_itself_is_zero() -> None:
    a = correlated(60, 12, seed=0)
    assert frechet_distance(a, a) == pytest.approx(0.0, abs=1e-6)


def test_frechet_distance_to_a_shifted_copy_is_the_squared_shift() -> None:
    a = correlated(50, 12, seed=1)
    delta = np.linspace(-1.0, 2.0, 12)
    assert frechet_distance(a, a + delta) == pytest.approx(float(delta @ delta), rel=1e-7)


def test_frechet_distance_of_diagonal_gaussians_matches_the_closed_form() -> None:
    rng = np.random.default_rng(2)
    s1, s2 = np.array([1.0, 4.0, 0.25, 2.0]), np.array([2.0, 1.0, 0.25, 9.0])
    mu = np.array([0.5, -1.0, 0.0, 2.0])
    a = rng.normal(size=(40_000, 4)) * np.sqrt(s1)
    b = rng.normal(size=(40_000, 4)) * np.sqrt(s2) + mu
    closed = float(mu @ mu + np.sum((np.sqrt(s1) - np.sqrt(s2)) ** 2))
    assert frechet_distance(a, b) == pytest.approx(closed, rel=0.03)
    assert frechet_distance(b, a) == pytest.approx(frechet_distance(a, b), rel=1e-9)


def test_frechet_distance_agrees_with_the_sqrtm_reference() -> None:
    a, b = correlated(80, 10, seed=3), 1.3 * correlated(70, 10, seed=4)
    assert frechet_distance(a, b) == pytest.approx(reference_fid(a, b), rel=1e-8)


def test_frechet_distance_with_singular_covariances_is_finite_and_non_negative() -> None:
    a = correlated(5, 12, seed=5)  # 5 rows: rank-4 covariance in 12 dimensions
    b = np.tile(correlated(1, 12, seed=6), (6, 1))  # all rows equal: zero covariance
    d = frechet_distance(a, b)
    assert math.isfinite(d) and d > 0.0
    assert frechet_distance(a, a) == pytest.approx(0.0, abs=1e-6)


def test_frechet_distance_needs_two_rows_and_equal_widths() -> None:
    a = correlated(10, 3, seed=7)
    assert math.isnan(frechet_distance(a[:1], a))
    with pytest.raises(ShapeError, match="width"):
        frechet_distance(a, a[:, :2])
    with pytest.raises(ShapeError, match=r"\(n, d\)"):
        frechet_distance(a[0], a)
    bad = a.copy()
    bad[3, 1] = np.nan
    with pytest.raises(DataError, match="non-finite") as info:
        frechet_distance(a, bad)
    assert info.value.key == "b" and info.value.found == 1


def test_batched_frechet_distances_equal_one_at_a_time() -> None:
    a, b = correlated(20, 6, seed=8), correlated(15, 6, seed=9)
    rng = np.random.default_rng(0)
    idx_a, idx_b = rng.integers(0, 20, (7, 20)), rng.integers(0, 15, (7, 15))
    batched = frechet_distance_batch(a, b, idx_a, idx_b)
    single = [frechet_distance(a[i], b[j]) for i, j in zip(idx_a, idx_b, strict=True)]
    np.testing.assert_allclose(batched, single, rtol=1e-10)


# ---------------------------------------------------------------- normalisation, diversity


def test_normalize_to_reference_standardises_the_reference_and_floors_its_std() -> None:
    rng = np.random.default_rng(10)
    reference = np.column_stack([rng.normal(3.0, 2.0, 200), np.full(200, 5.0)])
    generated = np.array([[3.0, 5.5], [7.0, 5.0]])
    g, r = normalize_to_reference(generated, reference, std_floor=0.1)
    np.testing.assert_allclose(r[:, 0].mean(), 0.0, atol=1e-12)
    np.testing.assert_allclose(r[:, 0].std(), 1.0, rtol=1e-12)
    np.testing.assert_array_equal(r[:, 1], 0.0)  # constant column: floored, not divided by 0
    np.testing.assert_allclose(g[:, 1], [5.0, 0.0])  # 0.5 / 0.1
    g2, _ = normalize_to_reference(generated, reference, std_floor=np.array([0.0, 0.25]))
    np.testing.assert_allclose(g2[:, 1], [2.0, 0.0])  # a floor per column
    assert np.isfinite(normalize_to_reference(generated, reference)[0]).all()


def test_normalize_to_reference_refuses_an_empty_reference() -> None:
    with pytest.raises(ShapeError, match="empty"):
        normalize_to_reference(np.ones((3, 2)), np.ones((0, 2)))


def test_diversity_of_identical_rows_is_zero_and_of_two_points_their_distance() -> None:
    assert diversity(np.tile([1.0, 2.0, 3.0], (5, 1))) == 0.0
    assert diversity(np.array([[0.0, 0.0], [3.0, 4.0]])) == pytest.approx(5.0)
    assert math.isnan(diversity(np.ones((1, 4))))


def test_diversity_is_the_mean_over_all_pairs() -> None:
    x = correlated(9, 4, seed=11)
    pairs = [np.linalg.norm(x[i] - x[j]) for i in range(9) for j in range(i + 1, 9)]
    assert diversity(x) == pytest.approx(float(np.mean(pairs)), rel=1e-12)


# ---------------------------------------------------------------- bootstrap


def test_bootstrap_interval_covers_the_true_mean_at_about_the_nominal_rate() -> None:
    rng = np.random.default_rng(12)
    true_mean = 2.0  # exponential with scale 2: skewed, so the test is not a Gaussian's
    hits = 0
    for experiment in range(200):
        sample = rng.exponential(true_mean, size=30)
        e = bootstrap_mean(sample, seed=experiment)
        assert e.low <= e.value <= e.high and e.n == 30
        hits += e.low <= true_mean <= e.high
    assert 0.88 <= hits / 200 <= 0.99


def test_bootstrap_mean_drops_non_finite_values_and_counts_the_rest() -> None:
    e = bootstrap_mean(np.array([1.0, np.nan, 3.0, np.inf, 2.0]), seed=0)
    assert e.n == 3 and e.value == pytest.approx(2.0)
    assert 1.0 <= e.low <= e.high <= 3.0


def test_bootstrap_mean_of_zero_and_one_items() -> None:
    empty = bootstrap_mean(np.array([np.nan]), seed=0)
    assert empty.n == 0 and all(math.isnan(x) for x in (empty.value, empty.low, empty.high))
    assert empty.to_json() == {"value": None, "low": None, "high": None, "n": 0}
    one = bootstrap_mean(np.array([4.5]), seed=0)
    assert (one.value, one.low, one.high, one.n) == (4.5, 4.5, 4.5, 1)


def test_bootstrap_is_seeded() -> None:
    x = np.random.default_rng(13).normal(size=25)
    assert bootstrap_mean(x, seed=5) == bootstrap_mean(x, seed=5)
    assert bootstrap_mean(x, seed=5).low != bootstrap_mean(x, seed=6).low


def test_bootstrap_refuses_a_level_outside_zero_one_and_an_unknown_interval() -> None:
    with pytest.raises(ValueError, match="level"):
        bootstrap_mean(np.ones(3), seed=0, level=1.0)
    with pytest.raises(ValueError, match="interval"):
        bootstrap_statistic(lambda i: 0.0, 3, seed=0, interval="bca")  # type: ignore[arg-type]


def test_estimate_json_is_strict() -> None:
    e = Estimate(value=1.5, low=-math.inf, high=math.nan, n=4)
    assert e.to_json() == {"value": 1.5, "low": None, "high": None, "n": 4}
    json.dumps(e.to_json(), allow_nan=False)


def test_bootstrap_statistic_resamples_a_set_metric() -> None:
    x = correlated(30, 5, seed=14)
    e = bootstrap_statistic(lambda i: diversity(x[i]), len(x), seed=0, resamples=300)
    assert e.value == pytest.approx(diversity(x)) and e.n == 30
    assert e.low < e.value < e.high
    assert bootstrap_statistic(lambda i: float(len(i)), 0, seed=0).n == 0
    one = bootstrap_statistic(lambda i: 7.0, 1, seed=0)
    assert (one.value, one.low, one.high) == (7.0, 7.0, 7.0)


def test_bootstrap_frechet_equals_the_generic_bootstrap_of_a_paired_distance() -> None:
    a, b = correlated(24, 6, seed=15), correlated(24, 6, seed=16)
    fast = bootstrap_frechet(a, b, seed=3, resamples=200, paired=True)
    slow = bootstrap_statistic(
        lambda i: frechet_distance(a[i], b[i]), 24, seed=3, resamples=200, interval="normal"
    )
    assert fast.value == pytest.approx(slow.value, rel=1e-12)
    assert (fast.low, fast.high) == pytest.approx((slow.low, slow.high), rel=1e-9)
    assert fast.high - fast.value == pytest.approx(fast.value - fast.low)  # normal: centred


def test_bootstrap_frechet_of_unpaired_sets_and_its_edge_cases() -> None:
    a, b = correlated(20, 4, seed=17), correlated(35, 4, seed=18) + 1.0
    e = bootstrap_frechet(a, b, seed=0, resamples=300)
    assert e.n == 20 and e.value == pytest.approx(frechet_distance(a, b))
    assert e.low < e.value < e.high
    with pytest.raises(ShapeError, match="paired"):
        bootstrap_frechet(a, b, seed=0, paired=True)
    short = bootstrap_frechet(a[:1], b, seed=0)
    assert short.n == 1 and math.isnan(short.value) and math.isnan(short.low)
