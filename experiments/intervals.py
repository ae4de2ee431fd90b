"""The confidence intervals of the result tables: Wilson's for a proportion, a bootstrap over
episodes for a rate of steps, and Student's t over seeds for a mean."""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import ValidationError


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95 % by default); (nan, nan) for n = 0."""
    if n <= 0:
        return float("nan"), float("nan")
    if not (0 <= successes <= n):
        raise ValidationError("successes", f"an integer in [0, {n}]", successes)
    p = successes / n
    denom = 1.0 + z * z / n
    center = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, center - half)  # exact ends (no round-off) at 0 and n
    hi = 1.0 if successes == n else min(1.0, center + half)
    return lo, hi


def episode_bootstrap_interval(
    counts: list[int], steps: list[int], level: float = 0.95, resamples: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``sum(counts) / sum(steps)`` over episodes (resampled with
    replacement, a fixed seed): the steps of one episode are correlated, so a rate of steps has a
    wider interval than the Wilson interval that treats them as independent.  (nan, nan) for none."""
    c = np.asarray(counts, float)
    n = np.asarray(steps, float)
    if c.size == 0 or n.sum() <= 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, c.size, size=(resamples, c.size))
    ratios = c[idx].sum(axis=1) / np.maximum(n[idx].sum(axis=1), 1.0)
    alpha = (1.0 - level) / 2.0
    return float(np.quantile(ratios, alpha)), float(np.quantile(ratios, 1.0 - alpha))


def mean_ci(values: np.ndarray, bounds: tuple[float, float] = (-math.inf, math.inf)) -> tuple[float, float, float, int]:
    """Mean and 95 % Student-t interval over the finite ``values`` (seeds), the interval clipped to
    the quantity's range ``bounds``; (nan, nan, nan, n) for none."""
    from scipy import stats

    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return float("nan"), float("nan"), float("nan"), 0
    m = float(np.mean(v))
    if n == 1:
        return m, float("nan"), float("nan"), 1
    h = float(stats.t.ppf(0.975, n - 1) * np.std(v, ddof=1) / math.sqrt(n))
    return m, max(m - h, bounds[0]), min(m + h, bounds[1]), n
