"""The confidence intervals against their formulas worked by hand."""

import math

import pytest

from citywalker.stats import rate_interval, share_interval

Z = 1.959963984540054  # the 97.5 % normal quantile


def wilson(k, n):
    centre, half = (k + Z**2 / 2) / (n + Z**2), Z * math.sqrt(k * (n - k) / n + Z**2 / 4) / (n + Z**2)
    return centre - half, centre + half


@pytest.mark.parametrize("k,n", [(0, 10), (3, 9), (9, 9), (17, 18), (27, 54)])
def test_share_interval_is_wilsons(k, n):
    lo, hi = share_interval(k, n)
    assert (lo, hi) == pytest.approx(wilson(k, n), abs=1e-9)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    assert share_interval(0, 10)[1] == pytest.approx(Z**2 / (10 + Z**2))  # 0.2775: none in 10 is not "0 %"
    assert share_interval(0, 0) is None


def test_rate_interval_is_the_exact_poisson_one():
    # 0 events: the upper bound solves P(0; μ) = 2.5 %, μ = −ln 0.025; 1 event: −ln 0.975 and the 97.5 % χ²₄ / 2
    assert rate_interval(0, 1.0) == pytest.approx((0.0, -math.log(0.025)))
    lo, hi = rate_interval(1, 2.0)
    assert lo == pytest.approx(-math.log(0.975) / 2) and hi == pytest.approx(5.5716 / 2, abs=1e-4)
    assert rate_interval(3, 0.0) is None
    with pytest.raises(ValueError):
        share_interval(5, 4)
