"""Growth in place (`jaxad.simulate`, "Overflow"): after a chunk in which a cell newly
overflowed its bond slots or pre-drawn events, the chunk is repeated for the whole batch at
larger sizes, from the state it started from.
"""

import dataclasses

import jax
import numpy as np

from .. import step as step_module
from ..scene import StaticConfig
from .chunk import advance_chunk_batched, resized_batched
from .devices import DeviceBatch
from .sizing import rate_bounds_batched

MAX_GROWTHS = 16
"""Most growths of the sizes in one run; past them an overflow stays (`overflow`)."""
MAX_CAPACITY = 1 << 14
"""Most bond slots of one species."""


@dataclasses.dataclass(frozen=True)
class GrownChunk:
    """One chunk run on every slice, grown in place where needed (`advance_growing`):
    `static`, the sizes it ran with; `batch`, the slices at its end; `records`, each slice's
    trajectory records (None without a trajectory); `flags` (cells,) int64, the bitmasks at
    its end; `triggered` (cells,) int64, the growths each cell triggered in it; `growths`, how
    many times it grew."""

    static: StaticConfig
    batch: DeviceBatch
    records: list
    flags: np.ndarray
    triggered: np.ndarray
    growths: int


def advance_growing(static: StaticConfig, steps: int, batch: DeviceBatch, flags: np.ndarray,
                    allowed: int) -> GrownChunk:
    """Run one chunk of `steps` steps on every slice of `batch`, growing the sizes in place
    while a cell newly overflows, at most `allowed` times (`jaxad.simulate`, "Overflow").
    `flags` (cells,) are the bitmasks at the chunk's start. The contact disks' molecules that
    cap a growth (`missing_slots`) are computed only when a cell overflows."""
    started = batch.states
    triggered = np.zeros(batch.cells, np.int64)
    growths = 0
    while True:
        outcomes = [advance_chunk_batched(static, steps, state, part.parameters, part.seeds,
                                          part.hydrodynamic_velocity)
                    for state, part in zip(started, batch.slices, strict=True)]
        ended = batch.gather([np.asarray(jax.device_get(state.flags)) for state, _ in outcomes])
        ended = ended.astype(np.int64)
        new = np.nonzero((ended & ~flags) & step_module.undersized_flags(static))[0]
        if len(new) == 0 or growths >= allowed:
            break
        grown = _grown(static, int(np.bitwise_or.reduce(ended[new])),
                       _missing_after(static, steps, batch, outcomes, new))
        if grown is None:
            break
        growths += 1
        triggered[new] += 1
        static = grown
        started = [resized_batched(static, state) for state in started]
    return GrownChunk(static=static, batch=batch.with_states([state for state, _ in outcomes]),
                      records=[record for _, record in outcomes], flags=ended,
                      triggered=triggered, growths=growths)


def _missing_after(static, steps, batch, outcomes, cells):
    """`missing_slots` of the overflowing `cells` after a chunk of `steps` steps whose
    per-slice (state, records) are `outcomes`."""
    reducers = jax.tree_util.tree_map(
        lambda *parts: batch.gather([np.asarray(part) for part in parts]),
        *[jax.device_get(state.reducers.species) for state, _ in outcomes])
    disk_molecules = batch.gather([np.asarray(rate_bounds_batched(static, part.parameters)[1])
                                   for part in batch.slices]).astype(np.float64)
    disk_molecules = dict(zip(static.species_names, disk_molecules.T, strict=True))
    return missing_slots(reducers, cells, steps * static.dt_s, disk_molecules)


MISSING_SLOTS_HEADROOM = 2.0
"""Factor on the mean number of bonds that found no slot (`missing_slots`): the peak of a
fluctuating count lies above its mean."""


def missing_slots(species_reducers, cells, duration_s: float,
                  disk_molecules: dict) -> dict[str, int]:
    """Slots the overflowing `cells` lacked in a chunk `duration_s` long, per species name (the
    largest over `cells`), from its reducers (`SpeciesReducers` of (cells,) arrays by species)
    and the contact disks' molecules (by species, (cells,) arrays).

    A formation that finds no slot is lost, so the count of lost formations is a flux, not a
    number of bonds: a cell with fast turnover loses thousands while lacking a few hundred
    slots. By Little's law the bonds missing at a time average (lost formations per second) ×
    (mean lifetime of the bonds that broke in the chunk; the chunk's duration when none broke);
    this is that mean × `MISSING_SLOTS_HEADROOM` + 1, never more than the formations lost.
    Little's law overshoots where the contact disk barely renews (a firm cell creeping a few
    µm with bonds that live seconds loses formations at the rate of its disk's free molecules,
    where slots would let those molecules bind at once), so the estimate is also capped at
    `MISSING_SLOTS_HEADROOM` × the cell's `disk_molecules`; a cell still short grows again."""
    wanted = {}
    for name, sums in species_reducers.items():
        lost = sums.overflowed_formations[cells].astype(np.float64)
        broke = sums.breakages[cells]
        lifetime = np.where(broke > 0, sums.lifetime_sum_s[cells] / np.maximum(broke, 1),
                            duration_s)
        mean_missing = lost / duration_s * lifetime
        need = np.minimum(lost, np.ceil(MISSING_SLOTS_HEADROOM * mean_missing) + 1)
        need = np.minimum(need, np.ceil(MISSING_SLOTS_HEADROOM * disk_molecules[name][cells]))
        wanted[name] = int(need.max())
    return wanted


def capacity_ladder(wanted: int) -> int:
    """The smallest bond capacity of the form 2^k or 3 · 2^(k−1) that holds `wanted` slots,
    capped at `MAX_CAPACITY`: neighbouring sizes differ by 1.33–1.5×, so a grown run holds at
    most 1.5× the slots it asked for (where powers of two alone could hold 2×), and few distinct
    sizes mean few compilations (each size compiles once per batch shape)."""
    power = 1 << max(wanted - 1, 1).bit_length()  # the power of two at or above `wanted`
    return min(3 * power // 4 if 3 * power // 4 >= wanted else power, MAX_CAPACITY)


def _grown(static, bits, missing):
    """Static sizes grown where `bits` say they were too small, or None when they cannot grow:
    the capacity of each species that overflowed by its `missing` slots (`missing_slots`), at
    least a third, to `capacity_ladder`'s size (the others keep theirs); the event supply
    doubled."""
    capacities = static.capacities
    for name, capacity in capacities.items():  # reassigns values only, never keys
        if bits & step_module.capacity_flag(name):
            if capacity >= MAX_CAPACITY:
                return None
            capacities[name] = capacity_ladder(capacity + max(missing[name],
                                                              -(-capacity // 3)))
    changes = {}
    if bits & step_module.FLAG_EVENTS_EXHAUSTED:
        changes["events_per_chunk"] = 2 * static.events_per_chunk
    return dataclasses.replace(static, **changes).with_capacities(capacities)
