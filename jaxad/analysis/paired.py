"""Paired comparisons: the bias of one numerical setting against a reference run on the same
seeds, with Student-t intervals, a verdict against a threshold and the seeds a relative
interval needs.

A seed draws the same formation uniforms at every dt and precision (`jaxad.simulate`), so the
per-seed differences share their noise and their mean has far less variance than either run's
mean.
"""

import math

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

CONFIDENCE = 0.95
"""Two-sided confidence level of `t_half_width` and of `paired_bias`'s intervals."""

NORMAL_QUANTILE_95 = 1.96
"""The standard normal's 97.5% quantile (rounded), by which `seeds_for_relative_ci` plans."""


def t_half_width(values: ArrayLike) -> float:
    """Half-width of the `CONFIDENCE` (95%) interval of the mean of `values`, by Student's t.

    Arguments: `values`, array-like of any shape, in any unit; NaN and infinite entries (invalid
    cells) are left out, the rest flattened.
    Returns: t_{0.975, n−1} · s / √n (a float in the unit of `values`) over the n finite
    values, s their standard deviation (ddof 1); NaN when fewer than 2 are finite."""
    values = np.asarray(values, np.float64)
    values = values[np.isfinite(values)]
    if len(values) < 2:
        return math.nan
    return float(stats.t.ppf(0.5 + CONFIDENCE / 2, len(values) - 1) * values.std(ddof=1)
                 / math.sqrt(len(values)))


def paired_bias(setting_values: ArrayLike, reference_values: ArrayLike) -> dict[str, float]:
    """Bias of a setting against the reference from per-seed pairs (module docstring).

    Arguments: `setting_values` (n,) per-seed values of the setting, `reference_values` (m,),
    m ≥ n, of the reference on the same seeds in the same order (its first n pair with the
    setting's: a setting may run fewer seeds). Any unit, the same for both; a pair with a NaN
    or infinite member (an invalid cell) is left out.
    Returns: a dict of `bias` (the mean of setting − reference over the pairs; NaN without a
    pair), `ci` (its `t_half_width`), `unpaired_ci` (the half-width two independent means
    would give, √(ci_setting² + ci_reference²) over each side's finite values, all m of the
    reference's), `pairs` (the pairs used), and `relative_bias` and `relative_ci` (bias and
    ci over |the mean of all finite reference values|; NaN where that mean is 0 or not
    finite)."""
    setting_values = np.asarray(setting_values, np.float64)
    reference_values = np.asarray(reference_values, np.float64)
    paired_reference = reference_values[:len(setting_values)]
    both = np.isfinite(setting_values) & np.isfinite(paired_reference)
    differences = setting_values[both] - paired_reference[both]
    scale = float(np.nanmean(reference_values))
    bias = float(differences.mean()) if both.any() else math.nan
    ci = t_half_width(differences)
    unpaired = math.sqrt(t_half_width(setting_values) ** 2 + t_half_width(reference_values) ** 2)
    relative = scale != 0 and math.isfinite(scale)
    return dict(bias=bias, ci=ci, unpaired_ci=unpaired, pairs=int(both.sum()),
                relative_bias=bias / scale if relative else math.nan,
                relative_ci=ci / abs(scale) if relative else math.nan)


def bias_verdict(bias: dict[str, float] | None, threshold: float) -> str:
    """Whether a relative bias lies within ±`threshold` (e.g. 0.02 for 2%), given its CI.

    Arguments: `bias`, a dict with `relative_bias` and `relative_ci` (as `paired_bias` returns),
    or None (no valid comparison); `threshold`, dimensionless.
    Returns: "yes" when the whole CI, |bias| + ci, lies within the threshold; "unresolved"
    when the CI is wider than the threshold and holds zero (more seeds could still show it
    within); "no" otherwise, and for None or a NaN bias."""
    if bias is None or not math.isfinite(bias["relative_bias"]):
        return "no"
    size, ci = abs(bias["relative_bias"]), bias["relative_ci"]
    if size + ci <= threshold:
        return "yes"
    if ci > threshold and size <= ci:
        return "unresolved"
    return "no"


def seeds_for_relative_ci(seed_sd: float, mean: float, half_width: float) -> int | None:
    """Seeds for a 95% CI of the mean of half-width `half_width` × |`mean`|, by the normal
    approximation: ⌈(1.96 σ / (w |μ|))²⌉, at least 2.

    Arguments: `seed_sd` σ, the per-seed standard deviation, and `mean` μ, in one unit;
    `half_width` w, relative (0.02 for ±2%).
    Returns: an int, or None where σ is not finite or μ is 0."""
    if not (math.isfinite(seed_sd) and mean):
        return None
    return max(2, math.ceil((NORMAL_QUANTILE_95 * seed_sd / (half_width * abs(mean))) ** 2))
