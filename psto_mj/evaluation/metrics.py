"""Evaluation metrics of pursuit episodes: success rate with a Wilson interval, capture time, outcomes.

Pure functions on lists of episode results (anything with ``outcome`` and ``steps``, such as
:class:`psto_mj.policies.rollout.EpisodeResult`), so they are easy to test and reuse in training logs.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

Z_95 = 1.959963984540054
"""Two-sided 95 % standard-normal quantile."""


class Episode(Protocol):
    """What aggregation needs of an episode."""

    outcome: str
    steps: int


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion, as fractions in [0, 1].

    Unlike the normal (Wald) interval it stays inside [0, 1] and is not degenerate at
    0/n or n/n, which are common here (heuristics at high speed, PSTO at low speed).
    ``trials == 0`` gives ``(nan, nan)``.
    """
    if trials < 0 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes}/{trials}")
    if trials == 0:
        return math.nan, math.nan
    p = successes / trials
    z2 = z * z
    denom = 1.0 + z2 / trials
    centre = (p + z2 / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials * trials)) / denom
    # At 0/n and n/n the bound is exactly 0 or 1; the float expression misses it by a rounding error.
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == trials else min(1.0, centre + half)
    return lo, hi


@dataclass(frozen=True)
class ConditionMetrics:
    """Aggregate of the episodes of one controller in one condition."""

    episodes: int
    captures: int
    success_rate: float
    """Fraction of episodes ending in capture (nan without episodes)."""
    sr_ci_low: float
    sr_ci_high: float
    capture_time_mean: float
    """Policy steps to capture, over successful episodes only (nan without any)."""
    capture_time_std: float
    """Sample standard deviation (ddof 1) of the capture time; nan with fewer than two captures."""
    collisions: int
    escapes: int
    timeouts: int
    errors: int


def aggregate(results: Iterable[Episode], z: float = Z_95) -> ConditionMetrics:
    """Metrics of a list of episodes of one condition (see :class:`ConditionMetrics`)."""
    results = list(results)
    n = len(results)
    times = [float(r.steps) for r in results if r.outcome == "capture"]
    k = len(times)
    lo, hi = wilson_interval(k, n, z)
    mean = sum(times) / k if k else math.nan
    std = math.sqrt(sum((t - mean) ** 2 for t in times) / (k - 1)) if k > 1 else math.nan
    count = {o: sum(r.outcome == o for r in results) for o in ("collision", "escape", "timeout", "error")}
    return ConditionMetrics(
        episodes=n,
        captures=k,
        success_rate=k / n if n else math.nan,
        sr_ci_low=lo,
        sr_ci_high=hi,
        capture_time_mean=mean,
        capture_time_std=std,
        collisions=count["collision"],
        escapes=count["escape"],
        timeouts=count["timeout"],
        errors=count["error"],
    )
