"""Statistics of the evaluation: Fréchet distance, diversity, normalisation, bootstrap.

All NumPy (float64), features as ``(n, d)`` rows (one row per phrase or candidate):

* :func:`frechet_distance`: ``‖mu_a - mu_b‖² + Tr(S_a + S_b - 2 (S_a S_b)^{1/2})`` between the
  Gaussians fitted to two feature sets (``S`` the ``ddof=1`` covariance, as ``np.cov`` in the
  reference FID code). The trace of the matrix square root is taken from the eigenvalues of the
  symmetric ``S_a^{1/2} S_b S_a^{1/2}``, which has the same spectrum as ``S_a S_b``: no complex
  residue can arise, tiny negative eigenvalues from rounding are clipped to 0, and, as in the
  reference code, ``eps * I`` is added to both covariances when the result is not finite.
* :func:`kernel_distance`: KID, the unbiased squared MMD under a cubic polynomial kernel, for
  sets too small for a Fréchet distance;
* :func:`normalize_to_reference`: both sets z-scored by the reference's mean and standard
  deviation, the deviation floored at ``std_floor`` (Bailando's metrics do this before FID and
  diversity, with ``std + 1e-10``; a floor keeps a feature the reference holds constant finite).
* :func:`diversity`: the mean Euclidean distance over all unordered pairs of rows.
* :func:`bootstrap_mean`, :func:`bootstrap_statistic` and :func:`bootstrap_frechet` (vectorised
  over resamples): bootstrap intervals over items with a seeded ``np.random.default_rng``,
  returned as an :class:`Estimate`; percentile intervals, or ``"normal"`` (value ± z x the
  resamples' std), the default for Fréchet distances, whose resamples sit above the value.

Small samples: a Fréchet distance estimated from ``n`` rows is biased upwards by an amount that
grows with ``d`` and falls as ``1 / n`` (two samples of one 12-D Gaussian: about 3.4 at n = 30),
so distances are only comparable at equal ``n`` and ``d``; docs/evaluation.md says more.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from statistics import NormalDist
from typing import Literal, get_args

import numpy as np
from scipy.spatial.distance import pdist

from cc_motiongen.errors import DataError, ShapeError

FID_EPS = 1e-6  # added to both covariances' diagonals when the first attempt is not finite
STD_FLOOR = 1e-6  # normalize_to_reference: smallest standard deviation divided by
DEFAULT_RESAMPLES = 1000
DEFAULT_LEVEL = 0.95
Interval = Literal["percentile", "normal"]
INTERVALS: tuple[str, ...] = get_args(Interval)


@dataclass(frozen=True)
class Estimate:
    """A figure with its bootstrap interval ``[low, high]`` and the number of items behind it."""

    value: float
    low: float
    high: float
    n: int

    def to_json(self) -> dict[str, float | int | None]:
        """``{"value", "low", "high", "n"}`` with NaN and inf written as None (strict JSON)."""
        return {
            "value": stored_float(self.value),
            "low": stored_float(self.low),
            "high": stored_float(self.high),
            "n": int(self.n),
        }


def stored_float(x: float) -> float | None:
    """``x`` as strict JSON stores it: None where it is not finite."""
    return float(x) if math.isfinite(x) else None


def _features(x: np.ndarray, key: str) -> np.ndarray:
    """``(n, d)`` finite float64 rows, or a ShapeError/DataError naming ``key``."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ShapeError("features must be (n, d) rows", key=key, expected="(n, d)", found=x.shape)
    bad = int(np.size(x) - np.count_nonzero(np.isfinite(x)))
    if bad:
        raise DataError("features have non-finite values", key=key, expected=0, found=bad)
    return x


def _checked_pair(
    a: np.ndarray, b: np.ndarray, keys: tuple[str, str] = ("a", "b")
) -> tuple[np.ndarray, np.ndarray]:
    """Two ``(n, d)`` / ``(m, d)`` finite float64 feature sets of the same width ``d``."""
    a, b = _features(a, keys[0]), _features(b, keys[1])
    if a.shape[1] != b.shape[1]:
        raise ShapeError(
            "feature sets differ in width", key=keys[1], expected=a.shape[1], found=b.shape[1]
        )
    return a, b


# ---------------------------------------------------------------- Fréchet distance


def _sqrt_psd(s: np.ndarray) -> np.ndarray:
    """Symmetric square roots of PSD ``(..., d, d)`` matrices (negative eigenvalues -> 0)."""
    w, v = np.linalg.eigh(s)
    return (v * np.sqrt(np.clip(w, 0.0, None))[..., None, :]) @ np.swapaxes(v, -1, -2)


def trace_sqrt_product(s_a: np.ndarray, s_b: np.ndarray) -> np.ndarray:
    """``Tr((S_a S_b)^{1/2})`` of PSD ``(..., d, d)`` stacks, by the spectrum of S_a^½ S_b S_a^½:

    a symmetric matrix with the eigenvalues of ``S_a S_b`` (the two are similar), so a singular
    covariance needs no ``eps``: its zero eigenvalues stay zero.
    """
    root = _sqrt_psd(s_a)
    m = root @ s_b @ root
    w = np.linalg.eigvalsh((m + np.swapaxes(m, -1, -2)) / 2.0)
    return np.sqrt(np.clip(w, 0.0, None)).sum(axis=-1)


def frechet_from_moments(
    mu_a: np.ndarray, s_a: np.ndarray, mu_b: np.ndarray, s_b: np.ndarray, eps: float = FID_EPS
) -> np.ndarray:
    """Fréchet distances ``(...)`` of stacked Gaussians ``N(mu_a, S_a)``, ``N(mu_b, S_b)``, >= 0."""
    diff = mu_a - mu_b
    tr = np.asarray(trace_sqrt_product(s_a, s_b), dtype=np.float64)
    bad = ~np.isfinite(tr)
    if bad.any():  # the reference code's fallback for a product that failed: eps * I on both
        offset = np.eye(s_a.shape[-1]) * eps
        tr[bad] = trace_sqrt_product(s_a[bad] + offset, s_b[bad] + offset)
    traces = np.trace(s_a, axis1=-2, axis2=-1) + np.trace(s_b, axis1=-2, axis2=-1)
    d = np.sum(diff * diff, axis=-1) + traces - 2.0 * tr
    return np.maximum(d, 0.0)  # rounding can leave a tiny negative for identical sets


def moments(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean ``(..., d)`` and ``ddof=1`` covariance ``(..., d, d)`` of ``(..., n, d)`` rows."""
    mu = x.mean(axis=-2)
    centred = x - mu[..., None, :]
    return mu, np.swapaxes(centred, -1, -2) @ centred / (x.shape[-2] - 1)


def frechet_distance_batch(
    a: np.ndarray, b: np.ndarray, idx_a: np.ndarray, idx_b: np.ndarray
) -> np.ndarray:
    """``(R,)`` Fréchet distances of ``a[idx_a[r]]`` against ``b[idx_b[r]]`` (rows already checked).

    ``idx_a`` is ``(R, n')`` and ``idx_b`` ``(R, m')`` (n', m' >= 2); resamples are processed in
    blocks so the gathered ``(block, n', d)`` arrays stay near 32 MiB.
    """
    block = max(1, (1 << 22) // max(1, (idx_a.shape[1] + idx_b.shape[1]) * a.shape[1]))
    out = np.empty(idx_a.shape[0])
    for start in range(0, idx_a.shape[0], block):
        sl = slice(start, start + block)
        out[sl] = frechet_from_moments(*moments(a[idx_a[sl]]), *moments(b[idx_b[sl]]))
    return out


def frechet_distance(a: np.ndarray, b: np.ndarray) -> float:
    """FID-style distance between feature sets ``a`` ``(n, d)`` and ``b`` ``(m, d)``.

    NaN when either set has fewer than two rows (no covariance); non-finite features raise.
    """
    a, b = _checked_pair(a, b)
    if a.shape[0] < 2 or b.shape[0] < 2:
        return math.nan
    whole = (np.arange(a.shape[0])[None], np.arange(b.shape[0])[None])
    return float(frechet_distance_batch(a, b, *whole)[0])


def kernel_distance(a: np.ndarray, b: np.ndarray) -> float:
    """KID (Bińkowski et al., "Demystifying MMD GANs", ICLR 2018): the unbiased squared MMD of
    ``a`` ``(n, d)`` and ``b`` ``(m, d)`` under the kernel ``(x . y / d + 1)^3``.

    Unbiased at any n (it can fall below 0 when the sets agree), so it serves where a Fréchet
    distance cannot be estimated (fewer rows than about twice ``d``). NaN below two rows.
    """
    a, b = _checked_pair(a, b)
    n, m, d = a.shape[0], b.shape[0], a.shape[1]
    if n < 2 or m < 2:
        return math.nan
    k_aa, k_bb, k_ab = ((x @ y.T / d + 1.0) ** 3 for x, y in ((a, a), (b, b), (a, b)))
    within_a = (k_aa.sum() - np.trace(k_aa)) / (n * (n - 1))
    within_b = (k_bb.sum() - np.trace(k_bb)) / (m * (m - 1))
    return float(within_a + within_b - 2.0 * k_ab.mean())


# ---------------------------------------------------------------- normalisation and diversity


def normalize_to_reference(
    generated: np.ndarray, reference: np.ndarray, std_floor: float = STD_FLOOR
) -> tuple[np.ndarray, np.ndarray]:
    """``((g - mu_r) / s_r, (r - mu_r) / s_r)``, ``s_r = max(std_r, std_floor)`` per column."""
    g, r = _checked_pair(generated, reference, ("generated", "reference"))
    if r.shape[0] == 0:
        raise ShapeError("the reference set is empty", key="reference", expected=">= 1 row")
    mu = r.mean(axis=0)
    scale = np.maximum(r.std(axis=0), std_floor)
    return (g - mu) / scale, (r - mu) / scale


def diversity(features: np.ndarray) -> float:
    """Mean pairwise Euclidean distance of ``(n, d)`` rows; NaN when ``n < 2``."""
    x = _features(features, "features")
    if x.shape[0] < 2:
        return math.nan
    return float(pdist(x).mean())


# ---------------------------------------------------------------- bootstrap


def _check_bootstrap(resamples: int, level: float, interval: str = "percentile") -> None:
    if interval not in INTERVALS:
        raise ValueError(f"interval must be one of {INTERVALS}, found {interval!r}")
    if resamples < 1:
        raise ValueError(f"resamples must be a positive count, found {resamples!r}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), found {level!r}")


def _interval(
    value: float, stats: np.ndarray, n: int, level: float, method: Interval = "percentile"
) -> Estimate:
    """The interval of the finite resampled statistics: percentiles, or value ± z sd."""
    stats = stats[np.isfinite(stats)]
    if stats.size == 0:
        return Estimate(value, math.nan, math.nan, n)
    if method == "normal":
        half = NormalDist().inv_cdf(0.5 + level / 2.0) * float(
            stats.std(ddof=1 if stats.size > 1 else 0)
        )
        return Estimate(value, value - half, value + half, n)
    tail = 50.0 * (1.0 - level)
    low, high = np.percentile(stats, [tail, 100.0 - tail])
    return Estimate(value, float(low), float(high), n)


def bootstrap_mean(
    values: np.ndarray,
    seed: int,
    resamples: int = DEFAULT_RESAMPLES,
    level: float = DEFAULT_LEVEL,
) -> Estimate:
    """Mean of the finite ``values`` with a percentile bootstrap interval over items.

    Non-finite values (NaN, inf) are dropped and ``n`` counts the rest; ``n = 0`` gives NaNs,
    ``n = 1`` gives ``low = high = value``.
    """
    _check_bootstrap(resamples, level)
    x = np.asarray(values, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    value = float(x.mean())
    if n == 1:
        return Estimate(value, value, value, 1)
    idx = np.random.default_rng(seed).integers(0, n, size=(resamples, n))  # (R, n)
    return _interval(value, x[idx].mean(axis=1), n, level)


def member_rows(members: Sequence[np.ndarray], idx: np.ndarray) -> np.ndarray:
    """The rows of the members ``idx`` (a bootstrap draw of phrases), concatenated in order."""
    return np.concatenate([members[i] for i in idx])


def bootstrap_statistic(
    statistic: Callable[[np.ndarray], float],
    n_items: int,
    seed: int,
    resamples: int = DEFAULT_RESAMPLES,
    level: float = DEFAULT_LEVEL,
    interval: Interval = "percentile",
) -> Estimate:
    """A statistic of an index array over ``n_items`` items, with a bootstrap interval.

    ``value = statistic(arange(n_items))``; each resample calls ``statistic`` with ``n_items``
    indices drawn with replacement, so paired sets (generated and ground truth of the same
    phrases) are resampled jointly when the statistic indexes both. Resamples whose statistic is
    not finite (a statistic that is NaN for some draws) are left out of the interval.
    ``interval``: ``"percentile"`` (the resamples' quantiles) or ``"normal"`` (value ± z x their
    standard deviation), the one to use for a biased statistic such as a Fréchet distance,
    whose resamples (with duplicate rows) sit above the value (docs/evaluation.md).
    """
    _check_bootstrap(resamples, level, interval)
    if n_items < 0:
        raise ValueError(f"n_items must be >= 0, found {n_items!r}")
    if n_items == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    value = float(statistic(np.arange(n_items)))
    if n_items == 1:
        return Estimate(value, value, value, 1)
    idx = np.random.default_rng(seed).integers(0, n_items, size=(resamples, n_items))
    stats = np.fromiter((statistic(row) for row in idx), dtype=np.float64, count=resamples)
    return _interval(value, stats, n_items, level, interval)


def bootstrap_frechet(
    a: np.ndarray,
    b: np.ndarray,
    seed: int,
    resamples: int = DEFAULT_RESAMPLES,
    level: float = DEFAULT_LEVEL,
    paired: bool = False,
    interval: Interval = "normal",
) -> Estimate:
    """:func:`frechet_distance` of ``a`` against ``b`` with a vectorised bootstrap interval.

    ``paired``: ``a`` and ``b`` are row-aligned (generated and ground truth of the same phrases,
    ``n == m``) and each resample draws one index array for both; otherwise each set is drawn
    on its own (generated against a separate reference set). ``n`` is the number of rows of
    ``a``. The interval defaults to ``"normal"``: value ± z x the resamples' standard deviation
    (percentiles of resampled Fréchet distances sit above the value, docs/evaluation.md). The
    same as :func:`bootstrap_statistic` over a Fréchet distance, vectorised.
    """
    _check_bootstrap(resamples, level, interval)
    a, b = _checked_pair(a, b)
    n, m = a.shape[0], b.shape[0]
    if paired and n != m:
        raise ShapeError("paired sets must have the same rows", key="b", expected=n, found=m)
    value = frechet_distance(a, b)
    if n < 2 or m < 2:
        return Estimate(value, math.nan, math.nan, n)
    rng = np.random.default_rng(seed)
    idx_a = rng.integers(0, n, size=(resamples, n))
    idx_b = idx_a if paired else rng.integers(0, m, size=(resamples, m))
    est = _interval(value, frechet_distance_batch(a, b, idx_a, idx_b), n, level, interval)
    return replace(est, low=max(est.low, 0.0))  # a distance: the normal interval stops at 0
