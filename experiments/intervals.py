"""The confidence intervals of the result tables: Wilson's for a proportion, a bootstrap over
episodes for a rate of steps, and Student's t over seeds for a mean."""

from __future__ import annotations

import functools
import math

import numpy as np

from ..core.errors import ValidationError


def wilson_interval(successes: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95 % by default), from
    :func:`scipy.stats.binomtest`'s ``proportion_ci(method="wilson")``: exactly 0 at ``successes`` 0 and
    1 at ``n``; (nan, nan) for n = 0."""
    if n <= 0:
        return float("nan"), float("nan")
    if isinstance(successes, bool) or not (0 <= successes <= n) or successes != int(successes):
        raise ValidationError("successes", f"an integer in [0, {n}]", successes)
    from scipy import stats

    ci = stats.binomtest(int(successes), int(n)).proportion_ci(confidence_level=level, method="wilson")
    return max(0.0, float(ci.low)), min(1.0, float(ci.high))


def _rate(counts: np.ndarray, steps: np.ndarray, axis: int = -1) -> np.ndarray:
    """``sum(counts) / sum(steps)`` of resampled episodes (at least one step)."""
    return counts.sum(axis=axis) / np.maximum(steps.sum(axis=axis), 1.0)


def episode_bootstrap_interval(
    counts: list[int], steps: list[int], level: float = 0.95, resamples: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``sum(counts) / sum(steps)`` over episodes (resampled with
    replacement, a fixed seed): the steps of one episode are correlated, so a rate of steps has a
    wider interval than the Wilson interval that treats them as independent.  (nan, nan) for none.

    The resamples are :func:`scipy.stats.bootstrap`'s (paired: an episode's counts and steps stay
    together), drawn from ``numpy.random.default_rng(seed)``; the ends are ``numpy.quantile``'s of its
    bootstrap distribution.  scipy draws the resamples as the records' interval always was
    (``rng.integers(0, episodes, (resamples, episodes))``), so the distribution is the same to the bit;
    its own percentile ends (``scipy.stats.quantile``) round the same interpolation differently in the
    last bit (up to 1.1e-16 on the committed records), which would change committed ``results.json``
    figures recomputed from their records: ``numpy.quantile`` keeps them."""
    c = np.asarray(counts, float)
    n = np.asarray(steps, float)
    if c.size == 0 or n.sum() <= 0:
        return float("nan"), float("nan")
    if c.size == 1:  # every resample is the one episode (scipy needs two)
        only = float(_rate(c, n))
        return only, only
    from scipy import stats

    seeded = {_rng_keyword(): np.random.default_rng(seed)}
    result = stats.bootstrap(
        (c, n), _rate, n_resamples=resamples, paired=True, vectorized=True, method="percentile", **seeded
    )
    alpha = (1.0 - level) / 2.0
    ratios = result.bootstrap_distribution
    return float(np.quantile(ratios, alpha)), float(np.quantile(ratios, 1.0 - alpha))


@functools.cache
def _rng_keyword() -> str:
    """``scipy.stats.bootstrap``'s seed keyword: ``rng`` from scipy 1.15, ``random_state`` before."""
    import inspect

    from scipy import stats

    return "rng" if "rng" in inspect.signature(stats.bootstrap).parameters else "random_state"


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
