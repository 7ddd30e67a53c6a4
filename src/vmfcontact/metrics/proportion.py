"""Confidence intervals of success rates (binomial proportions)."""

from __future__ import annotations

import math

__all__ = ["wilson_interval", "percent_with_interval"]


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval ``(low, high)`` of ``successes / trials`` (z = 1.96: 95%); NaNs when
    trials = 0.
    """
    if trials < 0 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes} / {trials}")
    if trials == 0:
        return float("nan"), float("nan")
    p, d = successes / trials, 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / d
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / d
    return max(0.0, centre - half), min(1.0, centre + half)


def percent_with_interval(successes: int, trials: int) -> str:
    """``successes / trials`` in percent with its 95% Wilson interval, as the results tables print it:
    ``"87.5 (80-92)"``; ``"/"`` when trials = 0."""
    if trials == 0:
        return "/"
    lo, hi = wilson_interval(successes, trials)
    return f"{100 * successes / trials:.1f} ({100 * lo:.0f}-{100 * hi:.0f})"
