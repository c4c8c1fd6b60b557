"""A run's result: `SimulationResult`, the per-cell statistics of a batch as NumPy arrays,
made from the host-side totals of the run (`make_result`).
"""

import dataclasses

import numpy as np

from .. import step as step_module
from .totals import RunOutcome


@dataclasses.dataclass
class SimulationResult:
    """Statistics of a batch of runs, as NumPy arrays with a leading batch axis.

    Velocities in µm/s, times in s. `velocity_histogram` counts pause windows by window
    velocity / V_H over `histogram_edges`. Per-species dicts: `mean_bonds`, `max_bonds`,
    `formations`, `breakages`, `mean_lifetime_s` (NaN where no bond broke). `flags` is the final
    error bitmask (`jaxad.step`), `overflow` whether a capacity problem remained,
    `capacity_growths` how many times each cell made its batch grow its sizes (a chunk
    repeated, `jaxad.simulate`, "Overflow"), `capacity` the final bond slots of the species
    with the most (the largest over species; `final_static.capacities` has each),
    `final_static` the static config the batch ended with (its sizes: `.capacities` per
    species, formations per step, events per chunk), which `simulate(..., fixed_sizes=True)`
    can start from.
    `first_nonfinite_step` is the (0-based) step whose result was first NaN or infinite, −1 if
    none. `valid` is false where a cell went non-finite, needed the gap guard (a step beyond
    the integrator's stability, `jaxad.step.FLAG_GAP_GUARD`) or kept an overflow: its float
    statistics (velocity, paused fraction, mean bonds, lifetimes) are NaN, so that no average
    takes it in silently, and `jaxad.analysis` classifies it as "invalid".
    `trajectory` (if recorded) maps "time_s", "distance_um", "tip_gap_um" and "bonds_NAME" to
    (batch, samples) arrays. `windows` counts the closed pause windows, `pauses` the runs of
    consecutive paused windows (`mean_pause_s`).
    """

    scene: object
    seeds: np.ndarray
    mean_velocity_um_per_s: np.ndarray
    hydrodynamic_velocity_um_per_s: np.ndarray
    paused_fraction: np.ndarray
    windows: np.ndarray
    pauses: np.ndarray
    velocity_histogram: np.ndarray
    histogram_edges: np.ndarray
    mean_bonds: dict
    max_bonds: dict
    formations: dict
    breakages: dict
    mean_lifetime_s: dict
    flags: np.ndarray
    valid: np.ndarray
    first_nonfinite_step: np.ndarray
    overflow: np.ndarray
    capacity_growths: np.ndarray
    capacity: np.ndarray
    trajectory: dict | None
    wall_time_s: float
    final_static: object = None

    @property
    def velocity_ratio(self):
        """V / V_H, dimensionless."""
        return self.mean_velocity_um_per_s / self.hydrodynamic_velocity_um_per_s

    @property
    def mean_pause_s(self):
        """Mean duration (s) of a pause, a run of consecutive paused windows: the paused time
        over the number of pauses (NaN for a cell that never paused; a pause cut by the run's
        end counts whole, so long pauses read short in short runs)."""
        window_s = self.final_static.pause_window_steps * self.final_static.dt_s
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.pauses > 0, self.paused_fraction * self.windows * window_s
                            / np.maximum(self.pauses, 1), np.nan)

    @property
    def batch_size(self):
        return len(self.seeds)


def make_result(scene, outcome: RunOutcome, wall_time_s: float) -> SimulationResult:
    """The `SimulationResult` of a finished run of `scene` (`outcome`) that took `wall_time_s`
    (s): sums turned into means, invalid cells' float statistics NaN."""
    static, totals, flags = outcome.static, outcome.totals, outcome.flags
    steps = totals.done_steps
    duration = steps * static.dt_s
    windows = totals.windows
    names = static.species_names
    species = totals.species
    overflow = (flags & sum(step_module.capacity_flag(name) for name in names)) != 0
    first_nonfinite = outcome.first_nonfinite_step
    alarms = step_module.FLAG_NONFINITE | step_module.FLAG_GAP_GUARD
    valid = (first_nonfinite < 0) & ((flags & alarms) == 0) & ~overflow
    invalid_to_nan = lambda values: np.where(valid, values, np.nan)  # noqa: E731
    with np.errstate(invalid="ignore", divide="ignore"):
        lifetimes = {name: invalid_to_nan(species[name].lifetime_s / species[name].breakages)
                     for name in names}
    return SimulationResult(
        scene=scene,
        seeds=outcome.seeds,
        mean_velocity_um_per_s=invalid_to_nan(outcome.distance_um / duration),
        hydrodynamic_velocity_um_per_s=outcome.hydrodynamic_velocity_um_per_s,
        paused_fraction=invalid_to_nan(totals.paused_windows / np.maximum(windows, 1)),
        windows=windows,
        pauses=totals.pauses,
        velocity_histogram=totals.histogram,
        histogram_edges=np.linspace(0.0, step_module.HISTOGRAM_UPPER_RATIO,
                                    static.histogram_bins + 1),
        mean_bonds={name: invalid_to_nan(species[name].bond_steps / steps) for name in names},
        max_bonds={name: species[name].max_bonds for name in names},
        formations={name: species[name].formations for name in names},
        breakages={name: species[name].breakages for name in names},
        mean_lifetime_s=lifetimes,
        flags=flags,
        valid=valid,
        first_nonfinite_step=first_nonfinite,
        overflow=overflow,
        capacity_growths=totals.capacity_growths,
        capacity=np.full(len(outcome.seeds), static.capacity),
        trajectory=_trajectory(static, totals),
        wall_time_s=wall_time_s,
        final_static=static,
    )


def _trajectory(static, totals):
    """The recorded samples over the run (`SimulationResult.trajectory`), or None."""
    if not totals.records:
        return None
    records = totals.records
    trajectory = {
        "time_s": np.asarray(totals.sample_steps) * static.dt_s,
        "distance_um": np.concatenate([r.distance_um for r in records], axis=1),
        "tip_gap_um": np.concatenate([r.tip_gap_um for r in records], axis=1),
    }
    for name in static.species_names:
        trajectory[f"bonds_{name}"] = np.concatenate([r.bonds[name] for r in records],
                                                     axis=1)
    return trajectory
