"""Confidence intervals for the few-episode rates of the closed loop.

Closed-loop episodes are expensive, so a rate rests on 9–54 of them; every rate reported beside its 95 % interval:
- a share of episodes (success, pedestrian contact, crossing on red): the Wilson score interval, which stays
  inside [0, 1] and is not degenerate at 0 or n successes (scipy's `binomtest(...).proportion_ci("wilson")`);
- events per unit of exposure (pedestrian contacts per km walked): the exact Poisson interval (Garwood),
  from the χ² quantiles of the count.
"""

from __future__ import annotations

from scipy import stats

LEVEL = 0.95


def share_interval(k: int, n: int, level: float = LEVEL) -> tuple[float, float] | None:
    """Wilson interval of a share of k in n (None when n = 0)."""
    if n <= 0:
        return None
    if not 0 <= k <= n:
        raise ValueError(f"share_interval: need 0 ≤ k ≤ n, got k={k}, n={n}")
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=level, method="wilson")
    return float(ci.low), float(ci.high)


def rate_interval(k: int, exposure: float, level: float = LEVEL) -> tuple[float, float] | None:
    """Exact Poisson interval of a rate of k events over `exposure` units (None when the exposure is 0)."""
    if not exposure > 0:
        return None
    if k < 0:
        raise ValueError(f"rate_interval: need k ≥ 0, got {k}")
    alpha = 1.0 - level
    lo = 0.0 if k == 0 else stats.chi2.ppf(alpha / 2, 2 * k) / 2
    hi = stats.chi2.ppf(1 - alpha / 2, 2 * k + 2) / 2
    return float(lo / exposure), float(hi / exposure)
