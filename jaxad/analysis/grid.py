"""A grid sweep's dataset labelled: states and seed statistics per point (`label_grid`), the
boundaries between states with bootstrap bands (`grid_boundary`), a seed mean with its band,
pause durations and velocity distributions.
"""

import warnings
from typing import TYPE_CHECKING

import numpy as np

from .states import (
    BAND_PERCENTILES,
    STATES,
    axis_positions,
    crossings,
    log_velocity_ratio,
    standard_error,
    state_attrs,
    state_codes,
    valid_mean,
)

if TYPE_CHECKING:  # xarray is imported where it is used
    import xarray as xr


def _seed_mean(values):
    """`valid_mean` along the last axis (seeds): invalid (NaN) cells left out."""
    return valid_mean(np.moveaxis(values, -1, 0))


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


def grid_boundary(dataset: "xr.Dataset", level: float, x: str, y: str, resamples: int = 400,
             seed: int = 0) -> "xr.Dataset":
    """A state boundary: where the seed-mean log10(V/V_H) crosses log10(`level`) along axis `y`,
    for each value of axis `x`, with a bootstrap band over seeds.

    `dataset` has exactly the dimensions `x`, `y`, `seed` (select the others first). The field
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
