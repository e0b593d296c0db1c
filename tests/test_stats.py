"""Clopper–Pearson intervals checked against their definition (binomial tail sums)."""

from __future__ import annotations

import math

import pytest

from fjr_mj.errors import ParameterError
from fjr_mj.stats import clopper_pearson


def _binom_cdf(k: int, n: int, p: float) -> float:
    """P(X <= k) for X ~ Binomial(n, p), summed term by term (no scipy)."""
    return sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(k + 1))


@pytest.mark.parametrize(("k", "n"), [(0, 8), (8, 8), (3, 10), (1, 200), (199, 200), (50, 100)])
def test_bounds_put_alpha_over_two_in_each_tail(k, n):
    ci = clopper_pearson(k, n, confidence=0.95)
    # The defining equations, evaluated by an independent tail sum. 1e-9: the beta quantile
    # is solved to ~1e-12 in p; the tail sum's rounding is ~n * 1e-16.
    if k > 0:
        assert 1 - _binom_cdf(k - 1, n, ci.low) == pytest.approx(0.025, abs=1e-9)
    else:
        assert ci.low == 0.0
    if k < n:
        assert _binom_cdf(k, n, ci.high) == pytest.approx(0.025, abs=1e-9)
    else:
        assert ci.high == 1.0
    assert ci.low <= k / n <= ci.high


def test_zero_in_n_has_the_closed_form_upper_bound():
    # k = 0: (1 - high)^n = alpha/2, so high = 1 - 0.025^(1/n): 8 samples bound below 36.9 %.
    for n in (8, 200):
        assert clopper_pearson(0, n).high == pytest.approx(1 - 0.025 ** (1 / n), rel=1e-10)
    assert clopper_pearson(8, 8).text() == "8/8 (95 % CI 63–100 %)"


@pytest.mark.parametrize(("k", "n", "c"), [(1, 0, 0.95), (-1, 5, 0.95), (6, 5, 0.95),
                                           (1, 5, 1.0), (True, 5, 0.95)])
def test_bad_arguments_are_refused(k, n, c):
    with pytest.raises(ParameterError, match="clopper_pearson"):
        clopper_pearson(k, n, confidence=c)
