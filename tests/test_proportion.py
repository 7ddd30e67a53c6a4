"""Wilson intervals against SciPy's."""

import pytest
from scipy.stats import binomtest, norm

from vmfcontact.metrics import wilson_interval


@pytest.mark.parametrize("k,n", [(0, 10), (3, 10), (197, 200), (40, 40), (1, 1)])
def test_wilson_interval_matches_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = wilson_interval(k, n, z=float(norm.ppf(0.975)))
    assert lo == pytest.approx(ci.low, abs=1e-12)
    assert hi == pytest.approx(ci.high, abs=1e-12)


def test_wilson_interval_rejects_bad_counts():
    with pytest.raises(ValueError):
        wilson_interval(5, 3)
    lo, hi = wilson_interval(0, 0)
    assert lo != lo
    assert hi != hi  # NaN when there is no trial


def test_percent_with_interval_prints_the_rate_and_its_interval():
    from vmfcontact.metrics import percent_with_interval

    lo, hi = binomtest(179, 219).proportion_ci(confidence_level=0.95, method="wilson")
    assert percent_with_interval(179, 219) == f"81.7 ({100 * lo:.0f}-{100 * hi:.0f})" == "81.7 (76-86)"
    assert percent_with_interval(0, 80) == "0.0 (0-5)" and percent_with_interval(0, 0) == "/"
