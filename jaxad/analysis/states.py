"""States of a run and the statistics they are made of: the thresholds and state codes, the
valid-seed mean and standard error, log10(V/V_H) floored, axis positions and first crossings,
and one cell's summary.

States (docs/design/model.md, from the mean translational velocity V over the run and the free
hydrodynamic velocity V_H):
- `no_adhesion`: V > 0.5 V_H;
- `rolling`: 0.02 V_H < V ≤ 0.5 V_H;
- `firm_adhesion`: V ≤ 0.02 V_H;
- `invalid` (`INVALID`): V/V_H is NaN or infinite, i.e. the cell's run went non-finite or lost
  bonds to an unresolved overflow (`SimulationResult.valid`); it belongs to no state.
"""

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:  # xarray is imported where it is used; simulate is a layer below
    import xarray as xr

    from ..simulate import SimulationResult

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
