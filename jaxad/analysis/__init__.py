"""Classification and statistics of runs (layer 6): states, seed statistics, boundaries with
bands, and paired comparisons.

`label_states` and `boundary` take either sweep's dataset: a grid's (`jaxad.sweep.assemble`)
goes to `label_grid` and `grid_boundary`, an adaptive sweep's (attr `sweep_mode` "adaptive")
to `jaxad.analysis.lattice`'s `label` and `boundary`.

Modules: `states` (the state thresholds and codes, valid-seed means, log10(V/V_H), axis
positions and crossings, one cell's summary), `grid` (a grid sweep's labels, boundaries, seed
bands, pauses and velocity distributions), `paired` (a setting against a reference on the same
seeds), `refine` (the adaptive map's decisions, pure NumPy), `partial_lattice` (the field and
boundaries of a partly run lattice, pure NumPy) and `lattice` (an adaptive sweep's labels,
boundaries and comparison with the full grid). Every public name of `states`, `grid`
and `paired` is importable from here; `lattice`'s are `jaxad.adaptive`'s.
"""

from typing import TYPE_CHECKING

from . import lattice
from .grid import (
    boundary_dataset,
    grid_boundary,
    label_grid,
    mean_pause_s,
    seed_band,
    velocity_distribution,
)
from .paired import (
    CONFIDENCE,
    NORMAL_QUANTILE_95,
    bias_verdict,
    paired_bias,
    seeds_for_relative_ci,
    t_half_width,
)
from .states import (
    BAND_PERCENTILES,
    FIRM_ADHESION_RATIO,
    INVALID,
    INVALID_CODE,
    LOG_RATIO_FLOOR,
    NO_ADHESION_RATIO,
    STATES,
    axis_positions,
    classify,
    crossings,
    log_velocity_ratio,
    standard_error,
    state_attrs,
    state_codes,
    state_counts,
    summary,
    valid_mean,
)

if TYPE_CHECKING:  # xarray is imported where it is used
    import xarray as xr

__all__ = [
    "BAND_PERCENTILES", "CONFIDENCE", "FIRM_ADHESION_RATIO", "INVALID", "INVALID_CODE",
    "LOG_RATIO_FLOOR", "NORMAL_QUANTILE_95", "NO_ADHESION_RATIO", "STATES", "axis_positions",
    "bias_verdict", "boundary", "boundary_dataset", "classify", "crossings", "grid_boundary",
    "label_grid", "label_states", "log_velocity_ratio", "mean_pause_s", "paired_bias",
    "seed_band", "seeds_for_relative_ci", "standard_error", "state_attrs", "state_codes",
    "state_counts", "summary", "t_half_width", "valid_mean", "velocity_distribution",
]


def _adaptive(dataset: "xr.Dataset") -> bool:
    """Whether `dataset` is an adaptive sweep's (attr `sweep_mode` "adaptive")."""
    return dataset.attrs.get("sweep_mode") == "adaptive"


def label_states(dataset: "xr.Dataset") -> "xr.Dataset":
    """A sweep dataset with states and seed statistics added.

    Arguments: `dataset` from `jaxad.sweep.assemble`.
    Returns: `label_grid`'s result, or for an adaptive sweep's (attr `sweep_mode` "adaptive")
    `jaxad.adaptive.label`'s."""
    return lattice.label(dataset) if _adaptive(dataset) else label_grid(dataset)


def boundary(dataset: "xr.Dataset", level: float, x: str, y: str, resamples: int = 400,
             seed: int = 0) -> "xr.Dataset":
    """A state boundary: where the seed-mean log10(V/V_H) crosses log10(`level`) along axis `y`,
    for each value of axis `x`, with a bootstrap band over seeds.

    Arguments: `dataset` a sweep dataset with exactly the dimensions `x`, `y`, `seed` (select
    the others first); `level` the V/V_H of the boundary (e.g. `FIRM_ADHESION_RATIO`); `x`, `y`
    the names of the axes across and along which it is found; `resamples` bootstrap resamples
    of the seeds; `seed` the bootstrap's random seed.
    Returns: `grid_boundary`'s result (which says how it is found and what it holds), or for an
    adaptive sweep's dataset (attr `sweep_mode` "adaptive") `jaxad.adaptive.boundary`'s, laid
    out alike."""
    find = lattice.boundary if _adaptive(dataset) else grid_boundary
    return find(dataset, level, x, y, resamples, seed)
