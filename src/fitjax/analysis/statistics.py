"""Statistics behind every verdict: sample std, IQM, stratified-bootstrap intervals, paired
comparisons, three-way claim verdicts and a regret-growth verdict that can say "linear".

The rules are fixed here, before any run is read (numpy only, deterministic given ``seed``):

* **Intervals** are 95% percentile intervals of a stratified bootstrap (Agarwal et al. 2021):
  each stratum (a task, or one quarter of a regret curve) is resampled with replacement on its
  own, ``reps`` times, and the statistic is recomputed on every resample.
* **Paired comparisons** take per-unit differences first (one unit = one seed and one goal; FIT
  and PETS of one seed share their evaluation goals), then bootstrap the units.
* **A claim** "statistic > threshold" (or ``<``) *holds* when the whole interval lies on the
  claimed side, *does not hold* when the whole interval lies on the other side, and is
  *inconclusive* when the interval contains the threshold.
* **Regret growth** (:func:`growth_verdict`): per-iteration increments of ``R_n`` between the
  points where it is measured; the first quarter of the run is left out (transients); ``rho`` =
  mean increment over the last
  quarter / mean increment over the second quarter, with its interval from a bootstrap
  stratified by quarter (and over seeds when several curves are given). Growth ``n^p`` gives
  ``rho = (1 - 0.75^p) / (0.5^p - 0.25^p)``: 1 for a line with any offset, 0.647 for sqrt(n), 0.415
  for log n. The verdict is *bounded* when the last quarter adds at most ``BOUNDED_SHARE`` of the
  final regret (upper end of its interval), *linear* when the interval of ``rho`` lies above
  ``LINEAR_RHO``, *sublinear* when it lies below, and *inconclusive* otherwise.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

LEVEL = 0.95
REPS = 10_000
# Growth n^p with p >= 0.9 reads as linear; 0.9 gives rho = 0.92.
LINEAR_RHO = float((1 - 0.75**0.9) / (0.5**0.9 - 0.25**0.9))
# Bounded: the last quarter of the run adds at most 2% of the final regret.
BOUNDED_SHARE = 0.02

HOLDS, FAILS, INCONCLUSIVE = "holds", "does not hold", "inconclusive"


def sample_std(x) -> float:
    """The sample standard deviation (ddof 1); NaN for fewer than two values."""
    x = np.asarray(x, np.float64).ravel()
    return float(np.std(x, ddof=1)) if x.size > 1 else float("nan")


def iqm(x, axis: int | None = None):
    """The interquartile mean: the mean of the middle 50% of the values (25% trimmed each side,
    fractional weights at the cut points, as rliable's and ``scipy.stats.trim_mean``'s convention
    on whole counts). ``axis``: one IQM per slice along it (an array), else of all values."""
    if axis is None:
        x = np.asarray(x, np.float64).ravel()
        return float(iqm(x[None], axis=-1)[0]) if x.size else float("nan")
    x = np.sort(np.moveaxis(np.asarray(x, np.float64), axis, -1), axis=-1)
    n = x.shape[-1]
    # weight of each order statistic in the [n/4, 3n/4] window (fractional at the edges)
    lo, hi = 0.25 * n, 0.75 * n
    edges = np.arange(n + 1, dtype=np.float64)
    weights = np.clip(np.minimum(edges[1:], hi) - np.maximum(edges[:-1], lo), 0.0, None)
    return np.sum(weights * x, axis=-1) / np.sum(weights)


def growth_ratio(p: float) -> float:
    """``rho`` of the growth ``n^p`` (the last quarter's increment over the second quarter's)."""
    if p == 0:
        return float(np.log(4 / 3) / np.log(2))  # the limit: log n
    return float((1 - 0.75**p) / (0.5**p - 0.25**p))


@dataclasses.dataclass(frozen=True)
class Interval:
    """A point estimate and its bootstrap interval."""

    estimate: float
    low: float
    high: float
    level: float = LEVEL

    def as_dict(self) -> dict:
        return {"estimate": self.estimate, "low": self.low, "high": self.high, "level": self.level}


def stratified_bootstrap(
    strata: Sequence[np.ndarray],
    statistic: Callable[[Sequence[np.ndarray]], np.ndarray],
    reps: int = REPS,
    level: float = LEVEL,
    seed: int = 0,
) -> Interval:
    """``statistic`` of the strata and its percentile interval: each stratum's rows (leading
    axis) resampled with replacement on its own, ``reps`` times. ``statistic`` is vectorised:
    it gets every stratum with a leading resample axis, ``[r, rows, ...]``, and returns ``[r]``."""
    strata = [np.asarray(s, np.float64) for s in strata]
    if not strata or any(len(s) == 0 for s in strata):
        raise ValueError("every stratum needs at least one row")
    rng = np.random.default_rng(seed)
    draws = np.asarray(statistic([s[rng.integers(0, len(s), (reps, len(s)))] for s in strata]), np.float64)
    tail = 100 * (1 - level) / 2
    # a ratio's draws may be infinite (a zero denominator); interpolating between order
    # statistics would then give inf - inf, so such draws take the nearest order statistic
    method = "linear" if np.all(np.isfinite(draws[~np.isnan(draws)])) else "nearest"
    low, high = np.nanpercentile(draws, [tail, 100 - tail], method=method)
    estimate = float(np.asarray(statistic([s[None] for s in strata]))[0])
    return Interval(estimate, float(low), float(high), level)


def _unit_means(x) -> np.ndarray:
    x = np.asarray(x, np.float64)
    return x.reshape(len(x), -1).mean(axis=1)


def mean_interval(x, reps: int = REPS, level: float = LEVEL, seed: int = 0) -> Interval:
    """The mean of ``x``'s units (leading axis; further axes averaged first) and its interval."""
    return stratified_bootstrap([_unit_means(x)], lambda s: s[0].mean(axis=1), reps, level, seed)


def paired_difference(a, b, reps: int = REPS, level: float = LEVEL, seed: int = 0) -> Interval:
    """The mean of ``a - b`` over paired units (same shape: ``[seeds]`` or ``[seeds, goals]``),
    resampling seeds (a seed's goals stay together)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired samples need one shape, got {a.shape} and {b.shape}")
    return mean_interval(a - b, reps, level, seed)


def paired_ratio(a, b, reps: int = REPS, level: float = LEVEL, seed: int = 0) -> Interval:
    """``mean(a) / mean(b)`` over paired seeds (``[seeds]`` or ``[seeds, goals]``), the seeds
    resampled together for both."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired samples need one shape, got {a.shape} and {b.shape}")
    pairs = np.stack([_unit_means(a), _unit_means(b)], axis=1)
    return stratified_bootstrap([pairs], lambda s: s[0][..., 0].mean(1) / s[0][..., 1].mean(1), reps, level, seed)


def claim_verdict(interval: Interval, threshold: float, greater: bool = True) -> str:
    """The verdict on "statistic > threshold" (``greater``) or "statistic < threshold"."""
    above = interval.low > threshold
    below = interval.high < threshold
    if greater:
        return HOLDS if above else FAILS if below else INCONCLUSIVE
    return HOLDS if below else FAILS if above else INCONCLUSIVE


def _quarter_increments(curve: np.ndarray, n: np.ndarray) -> list[np.ndarray]:
    """Per-iteration increments of ``curve`` (``R`` at iterations ``n``, increasing) in each
    quarter of the run: the increment between two points over the iterations between them,
    assigned to the quarter that holds the interval's end."""
    steps = np.diff(np.concatenate([[0], n]))
    increments = np.diff(np.concatenate([[0.0], curve])) / steps
    quarter = np.minimum(((n - 1) * 4) // n[-1], 3)
    return [increments[quarter == k] for k in range(4)]


@dataclasses.dataclass(frozen=True)
class Growth:
    """The growth verdict of regret curves and what it rests on."""

    verdict: str  # "linear" | "sublinear" | "bounded" | "inconclusive"
    rho: Interval  # last-quarter over second-quarter mean increment
    last_quarter_share: Interval  # last quarter's regret over the final regret
    average_regret: Interval  # R_N / N
    quarter_increments: list[float]  # mean per-iteration increment in each quarter

    def as_dict(self) -> dict:
        return {
            "verdict": self.verdict,
            "rho": self.rho.as_dict(),
            "last_quarter_share": self.last_quarter_share.as_dict(),
            "average_regret": self.average_regret.as_dict(),
            "quarter_increments": self.quarter_increments,
            "linear_rho": LINEAR_RHO,
            "bounded_share": BOUNDED_SHARE,
        }


def growth_verdict(curves, n=None, reps: int = REPS, level: float = LEVEL, seed: int = 0) -> Growth:
    """The growth verdict (module docstring) of regret curves ``[points]`` or ``[seeds, points]``
    at iterations ``n`` (default: every iteration ``1..points``); every quarter of the run needs
    at least one point."""
    curves = np.atleast_2d(np.asarray(curves, np.float64))
    n = np.arange(1, curves.shape[1] + 1) if n is None else np.asarray(n, np.int64)
    if n.shape != (curves.shape[1],) or np.any(np.diff(n) <= 0) or n[0] < 1:
        raise ValueError(f"n must be increasing iterations >= 1, one per curve point; got {n.tolist()}")
    quarters = [np.concatenate(q) for q in zip(*[_quarter_increments(c, n) for c in curves])]
    if any(len(q) == 0 for q in quarters):
        raise ValueError(f"a growth verdict needs a regret point in every quarter of the run; got n = {n.tolist()}")
    total = float(np.mean(curves[:, -1]))
    scale = max(abs(total), 1e-12)
    last_quarter_iterations = n[-1] - n[-1] * 3 // 4

    def rho(s):
        q2, q4 = s[1].mean(axis=1), s[3].mean(axis=1)
        safe = np.where(q2 > 0, q2, 1.0)
        return np.where(q2 > 0, q4 / safe, np.where(q4 > 0, np.inf, 0.0))

    def share(s):
        return s[3].mean(axis=1) * last_quarter_iterations / scale

    rho_iv = stratified_bootstrap(quarters, rho, reps, level, seed)
    share_iv = stratified_bootstrap(quarters, share, reps, level, seed)
    avg = mean_interval(curves[:, -1] / n[-1], reps, level, seed)
    if share_iv.high <= BOUNDED_SHARE:
        verdict = "bounded"
    elif rho_iv.low > LINEAR_RHO:
        verdict = "linear"
    elif rho_iv.high < LINEAR_RHO:
        verdict = "sublinear"
    else:
        verdict = "inconclusive"
    return Growth(verdict, rho_iv, share_iv, avg, [float(np.mean(q)) for q in quarters])
