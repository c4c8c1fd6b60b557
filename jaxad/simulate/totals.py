"""The host-side state of a run between chunks: float64 sums of the chunk reducers, trajectory
records, growths, bitmasks and the steps done (`RunTotals`), and what a finished run hands to
its result (`RunOutcome`). A checkpoint saves a `RunTotals` (`jaxad.checkpoint`).
"""

import dataclasses

import numpy as np

from ..scene import StaticConfig
from ..state import Reducers


@dataclasses.dataclass(frozen=True)
class SpeciesTotals:
    """One species' sums over a run's chunks, (cells,) float64 each: bond-steps, the most bonds
    at once, formations, breakages, the summed lifetime (s) of the bonds that broke, and the
    formations lost to a full capacity."""

    bond_steps: np.ndarray
    max_bonds: np.ndarray
    formations: np.ndarray
    breakages: np.ndarray
    lifetime_s: np.ndarray
    overflowed_formations: np.ndarray

    @classmethod
    def zeros(cls, cells: int) -> "SpeciesTotals":
        return cls(*(np.zeros(cells) for _ in dataclasses.fields(cls)))


@dataclasses.dataclass(frozen=True)
class RunTotals:
    """The host-side state of a run after `done_steps` steps (`jaxad.simulate`'s loop).

    `windows`, `paused_windows`, `pauses` (cells,) and `histogram` (cells, bins): float64 sums
    of the pause-window reducers; `species`: `SpeciesTotals` by name; `records`: each chunk's
    `TrajectorySample` (host arrays), `sample_steps` the step of each sample; `flags` (cells,)
    int64: the bitmasks at the last chunk's end; `capacity_growths` (cells,) int64: the growths
    each cell triggered; `growths`: the growths of the run (at most `MAX_GROWTHS`)."""

    windows: np.ndarray
    paused_windows: np.ndarray
    pauses: np.ndarray
    histogram: np.ndarray
    species: dict[str, SpeciesTotals]
    flags: np.ndarray
    capacity_growths: np.ndarray
    growths: int = 0
    done_steps: int = 0
    records: tuple = ()
    sample_steps: tuple = ()

    @classmethod
    def zeros(cls, static: StaticConfig, cells: int) -> "RunTotals":
        """The state of a run of `cells` cells before its first chunk."""
        return cls(windows=np.zeros(cells), paused_windows=np.zeros(cells),
                   pauses=np.zeros(cells), histogram=np.zeros((cells, static.histogram_bins)),
                   species={name: SpeciesTotals.zeros(cells) for name in static.species_names},
                   flags=np.zeros(cells, np.int64),
                   capacity_growths=np.zeros(cells, np.int64))

    def after_chunk(self, steps: int, stride: int, reducers: Reducers, flags: np.ndarray,
                    triggered: np.ndarray, growths: int, records=None) -> "RunTotals":
        """The state after one more chunk of `steps` steps: its `reducers` (host arrays over
        cells) added, its end `flags`, the growths it `triggered` per cell and its `growths`,
        and its trajectory `records` (None without) sampled every `stride` steps (0: none)."""
        samples = ()
        if stride:
            samples = tuple(self.done_steps + stride * (i + 1) for i in range(steps // stride))
            if steps % stride:
                samples += (self.done_steps + steps,)
        return RunTotals(
            windows=self.windows + reducers.windows,
            paused_windows=self.paused_windows + reducers.paused_windows,
            pauses=self.pauses + reducers.pauses,
            histogram=self.histogram + reducers.velocity_histogram,
            species={name: _species_added(totals, reducers.species[name])
                     for name, totals in self.species.items()},
            flags=flags, capacity_growths=self.capacity_growths + triggered,
            growths=self.growths + growths, done_steps=self.done_steps + steps,
            records=self.records + ((records,) if records is not None else ()),
            sample_steps=self.sample_steps + samples)


def _species_added(totals, reducers):
    """`totals` (`SpeciesTotals`) with one chunk's `SpeciesReducers` (host arrays) added."""
    return SpeciesTotals(
        bond_steps=totals.bond_steps + reducers.bond_steps,
        max_bonds=np.maximum(totals.max_bonds, reducers.max_bonds),
        formations=totals.formations + reducers.formations,
        breakages=totals.breakages + reducers.breakages,
        lifetime_s=totals.lifetime_s + reducers.lifetime_sum_s,
        overflowed_formations=totals.overflowed_formations + reducers.overflowed_formations)


@dataclasses.dataclass(frozen=True)
class RunOutcome:
    """A finished run: the sizes it ended with (`static`), its `seeds`, its `totals`, and per
    cell the distance travelled (µm, compensated sum), the final bitmask and first non-finite
    step (int64), and V_H (µm/s), float64."""

    static: StaticConfig
    seeds: np.ndarray
    totals: RunTotals
    distance_um: np.ndarray
    flags: np.ndarray
    first_nonfinite_step: np.ndarray
    hydrodynamic_velocity_um_per_s: np.ndarray


@dataclasses.dataclass(frozen=True)
class Resumable:
    """What a checkpoint holds of a running batch: its sizes (`static`), `totals` so far and
    every cell's `state` on the host, the pre-drawn events left out."""

    static: StaticConfig
    totals: RunTotals
    state: object
