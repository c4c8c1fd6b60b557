"""The paired comparisons of `jaxad.analysis` (a setting against a reference on the same seeds),
each against an independent computation: scipy.stats' t interval and paired t test, and the
normal-approximation seed count checked by its defining inequality."""

import math

import numpy as np
import pytest
from scipy import stats

from jaxad import analysis


def test_t_half_width_is_scipys_t_interval_over_the_finite_values():
    generator = np.random.default_rng(1)
    values = 3.0 + 0.5 * generator.standard_normal(17)
    low, high = stats.t.interval(0.95, len(values) - 1, loc=values.mean(),
                                 scale=stats.sem(values))
    assert analysis.t_half_width(values) == pytest.approx((high - low) / 2, rel=1e-12)
    # invalid cells (NaN, infinite) are left out, the rest counted as they are
    with_invalid = np.concatenate([values, [np.nan, np.inf]]).reshape(19, 1)
    assert analysis.t_half_width(with_invalid) == pytest.approx((high - low) / 2, rel=1e-12)
    assert math.isnan(analysis.t_half_width([1.0, np.nan]))
    assert math.isnan(analysis.t_half_width([]))


def test_paired_bias_is_scipys_paired_t_test_and_uses_the_shared_noise():
    """64 reference seeds with a 30% spread; the setting on the first 32, 2% above each with a
    small noise of its own: the paired CI is scipy's ttest_rel interval over those 32 pairs,
    and far narrower than the unpaired one (the sum of the two t intervals in quadrature)."""
    generator = np.random.default_rng(0)
    reference = 1.0 + 0.3 * generator.standard_normal(64)
    setting = reference[:32] + 0.02 + 0.005 * generator.standard_normal(32)
    bias = analysis.paired_bias(setting, reference)
    test = stats.ttest_rel(setting, reference[:32])
    low, high = test.confidence_interval(0.95)
    assert bias["pairs"] == 32
    assert bias["bias"] == pytest.approx(np.mean(setting - reference[:32]), rel=1e-12)
    assert bias["bias"] == pytest.approx((low + high) / 2, rel=1e-12)
    assert bias["ci"] == pytest.approx((high - low) / 2, rel=1e-10)
    assert abs(bias["bias"] - 0.02) < bias["ci"] < 0.01

    def half(values):
        return stats.t.ppf(0.975, len(values) - 1) * stats.sem(values)

    assert bias["unpaired_ci"] == pytest.approx(math.hypot(half(setting), half(reference)),
                                                rel=1e-12)
    assert bias["unpaired_ci"] > 10 * bias["ci"]
    assert bias["relative_bias"] == pytest.approx(bias["bias"] / reference.mean(), rel=1e-12)
    assert bias["relative_ci"] == pytest.approx(bias["ci"] / reference.mean(), rel=1e-12)
    # an invalid (NaN) cell drops out of the pairs, and of nothing else
    setting[3] = np.nan
    dropped = analysis.paired_bias(setting, reference)
    keep = np.isfinite(setting)
    assert dropped["pairs"] == 31
    assert dropped["bias"] == pytest.approx(np.mean((setting - reference[:32])[keep]),
                                            rel=1e-12)


def test_paired_bias_without_pairs_or_scale_is_nan_not_an_error():
    nothing = analysis.paired_bias([np.nan, np.nan], [1.0, 2.0])
    assert nothing["pairs"] == 0 and math.isnan(nothing["bias"]) and math.isnan(nothing["ci"])
    zero = analysis.paired_bias([0.1, 0.2, 0.3], [0.0, 0.0, 0.0])
    assert zero["bias"] == pytest.approx(0.2) and math.isnan(zero["relative_bias"])


def test_bias_verdict_distinguishes_confirmed_unresolved_and_biased():
    assert analysis.bias_verdict(dict(relative_bias=0.005, relative_ci=0.004), 0.01) == "yes"
    assert analysis.bias_verdict(dict(relative_bias=-0.005, relative_ci=0.005), 0.01) == "yes"
    assert analysis.bias_verdict(dict(relative_bias=0.005, relative_ci=0.03),
                                 0.01) == "unresolved"
    assert analysis.bias_verdict(dict(relative_bias=0.05, relative_ci=0.01), 0.02) == "no"
    assert analysis.bias_verdict(dict(relative_bias=math.nan, relative_ci=0.0), 0.02) == "no"
    assert analysis.bias_verdict(None, 0.02) == "no"


@pytest.mark.parametrize("seed_sd, mean, width", [(0.1, 1.0, 0.02), (0.3, -2.0, 0.01),
                                                  (0.05, 0.4, 0.05)])
def test_seeds_for_a_relative_ci_is_the_fewest_whose_normal_ci_is_narrow_enough(
        seed_sd, mean, width):
    """n seeds give a normal 95% half-width 1.96 σ/√n within w|μ|; n − 1 would not."""
    seeds = analysis.seeds_for_relative_ci(seed_sd, mean, width)

    def half_width(n):
        return 1.96 * seed_sd / math.sqrt(n)

    assert half_width(seeds) <= width * abs(mean) * (1 + 1e-12)
    assert seeds == 2 or half_width(seeds - 1) > width * abs(mean)
    # the square law: half the width takes four times the seeds (up to the rounding up)
    assert 4 * (seeds - 1) < analysis.seeds_for_relative_ci(seed_sd, mean, width / 2) <= 4 * seeds


def test_seeds_for_a_relative_ci_needs_a_spread_and_a_mean():
    assert analysis.seeds_for_relative_ci(0.1, 0.0, 0.02) is None
    assert analysis.seeds_for_relative_ci(math.nan, 1.0, 0.02) is None
    assert analysis.seeds_for_relative_ci(1e-6, 1.0, 0.02) == 2
