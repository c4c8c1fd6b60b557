"""Classification and statistics of runs (layer 7).

States (docs/design/model.md, from the mean translational velocity V over the run and the free
hydrodynamic velocity V_H):
- `no_adhesion`: V > 0.5 V_H;
- `rolling`: 0.02 V_H < V ≤ 0.5 V_H;
- `firm_adhesion`: V ≤ 0.02 V_H;
- `invalid` (`INVALID`): V/V_H is NaN or infinite, i.e. the cell's run went non-finite or lost
  bonds to an unresolved overflow (`SimulationResult.valid`); it belongs to no state.

Paired comparisons (`paired_bias`, `t_half_width`, `bias_verdict`, `seeds_for_relative_ci`):
the bias of one numerical setting against a reference run on the same seeds. A seed draws the
same formation uniforms at every dt and precision (`jaxad.simulate`), so the per-seed
differences share their noise and their mean has far less variance than either run's mean.
"""

import math
import warnings
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

if TYPE_CHECKING:  # xarray is imported where it is used; simulate is a layer below
    import xarray as xr

    from .simulate import SimulationResult

NO_ADHESION_RATIO = 0.5
FIRM_ADHESION_RATIO = 0.02
STATES = ("no_adhesion", "rolling", "firm_adhesion")
INVALID = "invalid"
INVALID_CODE = -1
"""`state_codes` of an invalid cell (non-finite V/V_H), and `point_state` of a point whose
seeds are all invalid: it belongs to no state, so it is never counted as one."""


def classify(velocity_ratio: ArrayLike) -> str | np.ndarray:
    """State name(s) for V/V_H.

    Arguments: `velocity_ratio` V/V_H (dimensionless), a scalar or an array.
    Returns: a str for a scalar, an array of str otherwise: one of `STATES`, or `INVALID` for
    a NaN or infinite ratio."""
    ratio = np.asarray(velocity_ratio, np.float64)
    names = np.where(ratio > NO_ADHESION_RATIO, STATES[0],
                     np.where(ratio > FIRM_ADHESION_RATIO, STATES[1], STATES[2]))
    names = np.where(np.isfinite(ratio), names, INVALID)
    return str(names) if names.ndim == 0 else names


def standard_error(values: ArrayLike) -> np.ndarray:
    """Standard error of the mean along axis 0, s / √n with s the standard deviation (ddof 1).

    Arguments: `values` (n, …) in any unit; NaN entries (invalid cells,
    `SimulationResult.valid`) are left out, as by `valid_mean`.
    Returns: a (…) float64 array in the unit of `values`; NaN where fewer than 2 are valid."""
    values = np.asarray(values, np.float64)
    count = np.sum(~np.isnan(values), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        spread = np.sqrt(np.nansum((values - valid_mean(values)) ** 2, axis=0) / (count - 1))
        return np.where(count >= 2, spread / np.sqrt(count), np.nan)


def valid_mean(values: ArrayLike) -> np.ndarray:
    """Mean along axis 0 over the valid (non-NaN) entries.

    Arguments: `values` (n, …) in any unit.
    Returns: a (…) float64 array in the unit of `values`; NaN where no entry is valid."""
    values = np.asarray(values, np.float64)
    count = np.sum(~np.isnan(values), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.nansum(values, axis=0) / count, np.nan)


def _seed_mean(values):
    """`valid_mean` along the last axis (seeds): invalid (NaN) cells left out."""
    return valid_mean(np.moveaxis(values, -1, 0))


def _number(value):
    """A float for JSON, None where NaN or infinite (an invalid cell, or no bond broke)."""
    value = float(value)
    return value if np.isfinite(value) else None


def summary(result: "SimulationResult", index: int = 0) -> dict[str, object]:
    """The CLI's summary of one cell of a run, as a JSON-ready dict.

    Arguments: `result` a `jaxad.simulate.SimulationResult`; `index` the cell.
    Returns: the cell's statistics, keyed with their units (`mean_velocity_um_per_s`, …);
    those an invalid cell (`valid` false) does not have are None, and its state is `INVALID`.
    """
    ratio = float(result.velocity_ratio[index])
    return {
        "mean_velocity_um_per_s": _number(result.mean_velocity_um_per_s[index]),
        "hydrodynamic_velocity_um_per_s": _number(result.hydrodynamic_velocity_um_per_s[index]),
        "velocity_ratio": _number(ratio),
        "state": classify(ratio),
        "paused_fraction": _number(result.paused_fraction[index]),
        "mean_bonds": {name: _number(v[index]) for name, v in result.mean_bonds.items()},
        "max_bonds": {name: int(v[index]) for name, v in result.max_bonds.items()},
        "mean_bond_lifetime_s": {name: _number(v[index])
                                 for name, v in result.mean_lifetime_s.items()},
        "overflow": bool(result.overflow[index]),
        "capacity_growths": int(result.capacity_growths[index]),
        "capacity": int(result.capacity[index]),
        "flags": int(result.flags[index]),
        "valid": bool(result.valid[index]),
        "first_nonfinite_step": int(result.first_nonfinite_step[index]),
        "duration_s": result.scene.duration_s,
        "dt_s": result.scene.static.dt_s,
        "seed": int(result.seeds[index]),
        "wall_time_s": result.wall_time_s,
    }


# --- sweeps: labelled states, seed statistics, boundaries --------------------------------------

LOG_RATIO_FLOOR = 1e-4
"""V/V_H below this (a firmly adherent cell's recoil can even make V slightly negative) counts as
this value in log10(V/V_H); 200× below the firm-adhesion threshold, so no state changes."""
BAND_PERCENTILES = (15.87, 84.13)
"""Bootstrap percentiles of the bands: the central 68% (± one standard deviation if normal)."""


def state_codes(velocity_ratio: ArrayLike) -> np.ndarray:
    """States as int8 codes.

    Arguments: `velocity_ratio` V/V_H (dimensionless), any shape.
    Returns: an int8 array of its shape: the index in `STATES` (0 no adhesion, 1 rolling,
    2 firm), and `INVALID_CODE` (-1) where V/V_H is NaN or infinite."""
    ratio = np.asarray(velocity_ratio, np.float64)
    codes = np.where(ratio > NO_ADHESION_RATIO, 0, np.where(ratio > FIRM_ADHESION_RATIO, 1, 2))
    return np.where(np.isfinite(ratio), codes, INVALID_CODE).astype(np.int8)


def state_counts(codes: ArrayLike) -> dict[str, int]:
    """How many cells are in each state.

    Arguments: `codes` `state_codes`, any shape.
    Returns: {state name: count}, each of `STATES` in order, then `INVALID`, every name present
    even at count 0."""
    codes = np.asarray(codes).ravel()
    counts = {name: int(np.sum(codes == code)) for code, name in enumerate(STATES)}
    return counts | {INVALID: int(np.sum(codes == INVALID_CODE))}


def state_attrs(long_name: str) -> dict:
    """CF attributes of a state-code variable named `long_name`: its flag values
    (`INVALID_CODE`, then `STATES`' codes) and their meanings."""
    return {"long_name": long_name, "units": "1",
            "flag_values": np.arange(INVALID_CODE, len(STATES), dtype=np.int8),
            "flag_meanings": " ".join((INVALID, *STATES))}


def log_velocity_ratio(dataset: "xr.Dataset") -> "xr.DataArray":
    """log10(V/V_H) per cell, floored at `LOG_RATIO_FLOOR`.

    Arguments: `dataset` a sweep dataset with `velocity_ratio`.
    Returns: the DataArray (dimensionless), of `velocity_ratio`'s dimensions."""
    return np.log10(np.maximum(dataset["velocity_ratio"], LOG_RATIO_FLOOR))


def label_states(dataset: "xr.Dataset") -> "xr.Dataset":
    """A sweep dataset with states and seed statistics added.

    Arguments: `dataset` from `jaxad.sweep.assemble`.
    Returns: `label_grid`'s result, or for an adaptive sweep's (attr `sweep_mode` "adaptive")
    `jaxad.adaptive.label`'s."""
    if dataset.attrs.get("sweep_mode") == "adaptive":
        from .adaptive import label

        return label(dataset)
    return label_grid(dataset)


def label_grid(dataset: "xr.Dataset") -> "xr.Dataset":
    """A grid sweep's dataset with states and seed statistics added.

    Arguments: `dataset` from `jaxad.sweep.assemble` (a grid sweep's, with a `seed` dimension).
    Returns: a copy with these variables added:

    - `state` per cell (int8 codes, `flag_meanings` names them; `INVALID_CODE` for an invalid
      cell);
    - `state_fraction` (…, `state_code`): fraction of seeds in each of `STATES` at each point
      (they sum to 1 less the fraction of invalid seeds);
    - `log_velocity_ratio_mean` and `_standard_error`: seed mean of log10(V/V_H) and its
      standard error; `point_state`: the state of the geometric-mean V/V_H, 10^mean, the field
      whose level sets are the boundaries (`boundary`);
    - `velocity_ratio_mean`, `velocity_ratio_standard_error`, `paused_fraction_mean`,
      `paused_fraction_standard_error`: over seeds.

    Every seed statistic is over the valid seeds only (invalid cells are NaN); a point with no
    valid seed has NaN statistics and `point_state` `INVALID_CODE`.
    """
    import xarray as xr

    data = dataset.copy()
    codes = state_codes(data["velocity_ratio"].values)
    data["state"] = (data["velocity_ratio"].dims, codes, state_attrs("adhesive state"))
    fractions = np.stack([(codes == k).mean(axis=data["velocity_ratio"].get_axis_num("seed"))
                          for k in range(len(STATES))], axis=-1)
    point_dims = tuple(d for d in data["velocity_ratio"].dims if d != "seed")
    data["state_fraction"] = ((*point_dims, "state_code"), fractions,
                              {"units": "1", "long_name": "fraction of seeds in each state"})
    data = data.assign_coords(state_code=("state_code", np.arange(len(STATES), dtype=np.int8),
                                          state_attrs("adhesive state")))
    logs = log_velocity_ratio(data)
    statistics = {
        "log_velocity_ratio": (logs, "log10(V / V_H)"),
        "velocity_ratio": (data["velocity_ratio"], "V / V_H"),
        "paused_fraction": (data["paused_fraction"], "fraction of time paused"),
    }
    for name, (values, long_name) in statistics.items():
        by_seed = np.moveaxis(values.values, values.get_axis_num("seed"), 0)
        data[f"{name}_mean"] = xr.DataArray(valid_mean(by_seed), dims=point_dims).assign_attrs(
            units="1", long_name=f"{long_name}, mean over seeds")
        data[f"{name}_standard_error"] = xr.DataArray(
            standard_error(by_seed), dims=point_dims).assign_attrs(
            units="1", long_name=f"{long_name}, standard error of the mean over seeds")
    data["point_state"] = (point_dims, state_codes(10 ** data["log_velocity_ratio_mean"].values),
                           state_attrs("state of the geometric-mean V / V_H over seeds"))
    return data


def axis_positions(values: ArrayLike, log: bool) -> np.ndarray:
    """Positions of axis values for interpolation and plots.

    Arguments: `values` an axis's values (its unit); `log` whether the axis is logarithmic.
    Returns: float64 positions: log10 on a log axis, where a 0 is put one grid step (the mean
    log spacing, or one decade) left of the smallest positive value; the values themselves on a
    linear axis."""
    values = np.asarray(values, np.float64)
    if not log:
        return values
    positive = np.log10(values[values > 0])
    step = np.mean(np.diff(positive)) if len(positive) > 1 else 1.0
    return np.where(values > 0, np.log10(np.where(values > 0, values, 1.0)),
                    positive.min() - step)


def crossings(field: np.ndarray, positions: np.ndarray, level: float) -> np.ndarray:
    """First crossing of a level along the last axis of a field, linear in the positions. A NaN
    point (no valid seed) is a gap: no crossing is placed next to it, since on which side it
    lies is unknown.

    Arguments: `field` (…, n); `positions` (n,) the axis positions (`axis_positions`); `level`
    in the field's unit.
    Returns: (…) positions of the crossings; NaN where the field does not cross."""
    above = field > level
    finite = np.isfinite(field)
    change = (above[..., :-1] != above[..., 1:]) & finite[..., :-1] & finite[..., 1:]
    first = np.argmax(change, axis=-1)
    found = change.any(axis=-1)
    low = np.take_along_axis(field, first[..., None], -1)[..., 0]
    high = np.take_along_axis(field, (first + 1)[..., None], -1)[..., 0]
    fraction = np.where(high != low, (level - low) / np.where(high != low, high - low, 1), 0.5)
    position = positions[first] + fraction * (positions[first + 1] - positions[first])
    return np.where(found, position, np.nan)


def boundary(dataset: "xr.Dataset", level: float, x: str, y: str, resamples: int = 400,
             seed: int = 0) -> "xr.Dataset":
    """A state boundary: where the seed-mean log10(V/V_H) crosses log10(`level`) along axis `y`,
    for each value of axis `x`, with a bootstrap band over seeds.

    `dataset` has exactly the dimensions `x`, `y`, `seed` (select the others first); an
    adaptive sweep's (attr `sweep_mode` "adaptive") goes to `jaxad.adaptive.boundary`. The field
    is interpolated linearly in axis positions (`axis_positions`: log10 on log axes, a 0 at the
    left edge). Seeds are resampled jointly at all points (they are common random numbers).
    Means over seeds leave invalid (NaN) cells out, as `label_states` does.

    Arguments: `dataset` a sweep dataset; `level` the V/V_H of the boundary (e.g.
    `FIRM_ADHESION_RATIO`); `x`, `y` the names of the axes across and along which it is found;
    `resamples` bootstrap resamples of the seeds; `seed` the bootstrap's random seed.
    Returns: an `xarray.Dataset` over `x` with `position` (the crossing's axis position),
    `value` (in the axis's units; 10^position on a log axis, so a crossing between 0 and the
    first positive value lands below that value), `lower`/`upper` (the band, as values, at
    `BAND_PERCENTILES`; NaN where under half the resamples cross) and `crossing_fraction`.
    """
    if dataset.attrs.get("sweep_mode") == "adaptive":
        from .adaptive import boundary as adaptive_boundary

        return adaptive_boundary(dataset, level, x, y, resamples, seed)
    logs = log_velocity_ratio(dataset).transpose(x, y, "seed").values
    log_axis = dataset[y].attrs.get("spacing") == "log"
    positions = axis_positions(dataset[y].values, log_axis)
    target = np.log10(level)
    estimate = crossings(_seed_mean(logs), positions, target)
    generator = np.random.default_rng(seed)
    picks = generator.integers(0, logs.shape[-1], size=(resamples, logs.shape[-1]))
    resampled = crossings(_seed_mean(logs[..., picks]).transpose(2, 0, 1), positions, target)
    crossed = np.isfinite(resampled).mean(axis=0)
    with np.errstate(all="ignore"):
        band = np.nanpercentile(np.where(crossed >= 0.5, resampled, 0.0), BAND_PERCENTILES,
                                axis=0) if resamples else np.full((2, len(estimate)), np.nan)
    band = np.where(crossed >= 0.5, band, np.nan)
    return boundary_dataset(dataset, level, x, y, estimate, band, crossed)


def boundary_dataset(dataset: "xr.Dataset", level: float, x: str, y: str, estimate: np.ndarray,
                     band: np.ndarray, crossed: np.ndarray) -> "xr.Dataset":
    """`boundary`'s result from the crossings.

    Arguments: `dataset`, `level`, `x`, `y` as `boundary`'s; `estimate` the crossings' axis
    positions over `x`; `band` (2, len(x)) the band's lower and upper positions; `crossed` the
    fraction of resamples that cross, over `x`.
    Returns: the `xarray.Dataset` `boundary` describes."""
    import xarray as xr

    log_axis = dataset[y].attrs.get("spacing") == "log"
    to_value = (lambda p: 10.0**p) if log_axis else (lambda p: p)  # noqa: E731
    attrs = {"units": dataset[y].attrs.get("units", ""), "level_velocity_ratio": level}
    return xr.Dataset(
        {"position": (x, estimate, {"long_name": f"axis position of the crossing along {y}"}),
         "value": (x, to_value(estimate), {**attrs, "long_name": f"{y} at V/V_H = {level:g}"}),
         "lower": (x, to_value(band[0]), {**attrs, "long_name": "band lower edge"}),
         "upper": (x, to_value(band[1]), {**attrs, "long_name": "band upper edge"}),
         "crossing_fraction": (x, crossed, {"units": "1",
                                            "long_name": "bootstrap resamples that cross"})},
        coords={x: dataset[x]}, attrs={"level_velocity_ratio": level, "along": y})


def seed_band(values: "xr.DataArray", resamples: int = 1000, seed: int = 0) -> "xr.Dataset":
    """Mean over seeds of a DataArray with its bootstrap band.

    Arguments: `values` a DataArray with a `seed` dimension (any unit); `resamples` bootstrap
    resamples; `seed` the bootstrap's random seed.
    Returns: an `xarray.Dataset` with `mean`, `standard_error`, `lower`, `upper`
    (`BAND_PERCENTILES` of resampled means), each over the valid (non-NaN) seeds, in the unit
    of `values` (its attrs)."""
    import xarray as xr

    array = np.moveaxis(values.values, values.get_axis_num("seed"), -1).astype(np.float64)
    dims = tuple(d for d in values.dims if d != "seed")
    picks = np.random.default_rng(seed).integers(0, array.shape[-1],
                                                 size=(resamples, array.shape[-1]))
    means = _seed_mean(array[..., picks])
    with warnings.catch_warnings():  # a point with no valid seed: NaN band, no warning
        warnings.simplefilter("ignore", RuntimeWarning)
        lower, upper = np.nanpercentile(means, BAND_PERCENTILES, axis=-1)
    error = standard_error(np.moveaxis(array, -1, 0))
    attrs = dict(values.attrs)
    return xr.Dataset({"mean": (dims, _seed_mean(array), attrs),
                       "standard_error": (dims, error, attrs),
                       "lower": (dims, lower, attrs), "upper": (dims, upper, attrs)},
                      coords={d: values[d] for d in dims if d in values.coords})


def mean_pause_s(dataset: "xr.Dataset") -> "xr.DataArray":
    """Mean duration of a pause per cell of a sweep dataset: paused windows × the window
    (`attrs["pause_window_s"]`) over the number of pauses
    (`jaxad.simulate.SimulationResult.mean_pause_s`).

    Arguments: `dataset` with `pauses`, `paused_fraction` and `pause_windows`.
    Returns: the mean in s per cell; NaN where a cell never paused."""
    pauses = dataset["pauses"]
    paused_time = (dataset["paused_fraction"] * dataset["pause_windows"]
                   * dataset.attrs["pause_window_s"])
    return (paused_time / pauses.where(pauses > 0)).assign_attrs(
        units="s", long_name="mean duration of a pause")


def velocity_distribution(dataset: "xr.Dataset") -> "xr.DataArray":
    """Probability density of the window velocity / V_H over seeds (pooled), per point.

    Arguments: `dataset` a sweep dataset with `velocity_histogram`.
    Returns: the histogram summed over `seed` and normalised to unit area (density per unit
    V/V_H); NaN at a point with no counts."""
    counts = dataset["velocity_histogram"].sum("seed")
    width = dataset["velocity_ratio_bin"].attrs["bin_width"]
    total = counts.sum("velocity_ratio_bin")
    return (counts / (total.where(total > 0) * width)).assign_attrs(
        units="1", long_name="probability density of window V / V_H")


# --- paired comparisons: a setting against a reference on the same seeds ----------------------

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
