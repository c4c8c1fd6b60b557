"""Runs: a chunked `lax.scan` of the step, vmapped over cells, with host-side growth of the
bond capacity where it overflows (layer 5).

`simulate(scene)` runs the scene's one cell; `simulate(scene, parameters, seeds)` runs a batch
(every leaf of `parameters` with a leading batch axis, or scalars broadcast to `len(seeds)`)
as one compiled program. Chunks of `chunk_steps` steps are jitted once per (static config,
chunk length) and called from a host loop, which sums the chunk reducers in float64, checks
the error bitmask and, with `progress=True` (the CLI's default), reports progress on stderr for
runs longer than a few seconds (`jaxad.progress`).

Seeds. Cell i of a batch uses the integer `seeds[i]` (default `scene.seed + i`). Its key is
`jax.random.key(seed)`; species s (index in `jaxad.state.SPECIES`) draws from
`fold_in(key, s + 1)`, and its n-th formation event from `fold_in(species key, n)`: five
uniforms (the Exp(1) hazard gap before it, piece, position, angle, and the Exp(1) lifetime
hazard of the bond it makes). Breakage needs no other random number. So a cell's result depends
only on its seed and parameters: not on batch size, position in the batch, chunk length or
capacity (up to float rounding of sums over slots). The uniforms are drawn in float32 in both
precisions (`EVENT_UNIFORM_DTYPE`), so a float64 run of a seed sees the same events as the
float32 run and the two differ only by arithmetic: precision is compared per seed, paired.

Sizes. Before a run, `sized_for_steps` estimates the bonds each species holds (twice the
molecules of its full contact disk), bounds the formations per step and the pre-drawn events
per chunk (at most `EVENTS_PER_CHUNK_START_CAP` to start), and shrinks each species' capacity
to its estimate where that is below the scene's (fewer slots, less work per step); growth in
place enlarges the capacity of a species, or the event supply, where a cell needs more.

Overflow: growth in place. After every chunk the host reads the cells' bitmasks. When a cell
newly says that a formation found no free slot, or that the chunk's pre-drawn events ran out,
the chunk is repeated for the whole batch from the state it started from, with every cell's
bond arrays of the species that overflowed padded by empty slots (as many as the chunk's lost
formations say were missing, `missing_slots`, at least a third more, to a size of
`capacity_ladder`), or twice the events per chunk; the run then goes on at the larger sizes.
Nothing was lost before that chunk and slots are filled first-free, so the repeated run is the
run a larger capacity would have made from the start (up to float rounding of sums over
slots). Each growth costs one chunk and one compilation, where a rerun from t = 0 of the few
cells that overflowed would pay a small batch's per-step overhead for the whole run. At most
`MAX_GROWTHS` growths per run; `SimulationResult.reruns` counts the growths each cell
triggered, `.capacity` is the final size (of the species with the most slots), and `.overflow`
is true only where a loss could not be avoided.
"""

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.stats import poisson

from . import __version__
from . import step as step_module
from .checkpoint import Checkpoint, fingerprint
from .physics import formation, hydrodynamics, kinetics
from .progress import Callback, Progress
from .state import (
    EVENT_FIELDS,
    SPECIES,
    BondArrays,
    CellState,
    FormationClock,
    Reducers,
    SpeciesReducers,
)
from .validation import ParameterError, validate_parameters, validate_scene

MAX_GROWTHS = 16
MAX_CAPACITY = 1 << 14


def empty_reducers(static):
    """Zeroed reducers for one cell."""
    dtype = static.dtype
    zero_int = jnp.zeros((), jnp.int32)
    return Reducers(
        window_distance_um=jnp.zeros((), dtype),
        window_steps=zero_int,
        windows=zero_int,
        paused_windows=zero_int,
        pauses=zero_int,
        last_window_paused=jnp.zeros((), bool),
        velocity_histogram=jnp.zeros((static.histogram_bins,), jnp.int32),
        species={
            name: SpeciesReducers(
                bond_steps=zero_int, max_bonds=zero_int, formations=zero_int,
                breakages=zero_int, lifetime_sum_s=jnp.zeros((), dtype),
                overflowed_formations=zero_int,
            )
            for name in static.species_names
        },
    )


def _empty_bonds(static, name, slots):
    """`slots` inactive bond slots of species `name`, with the per-slot state the scene's
    kinetics and effects need."""
    return BondArrays.empty(slots, static.dtype, static.kinetics == "smoothed",
                            name in static.tether_species)


def initial_state(static, parameters):
    """A cell at its gravity–repulsion equilibrium gap with no bonds (docs/design/model.md)."""
    dtype = static.dtype
    zero = jnp.zeros((), dtype)
    return CellState(
        step_index=jnp.zeros((), jnp.int32),
        tip_gap_um=parameters.equilibrium_tip_gap_um().astype(dtype),
        distance_um=zero,
        distance_compensation=zero,
        bonds={name: _empty_bonds(static, name, slots)
               for name, slots in static.capacities.items()},
        formation={
            name: FormationClock(
                hazard=zero, hazard_compensation=zero,
                event_count=jnp.zeros((), jnp.int32), events_start=jnp.zeros((), jnp.int32),
                events=jnp.zeros((static.events_per_chunk, EVENT_FIELDS), dtype),
            )
            for name in static.species_names
        },
        flags=jnp.zeros((), jnp.int32),
        first_nonfinite_step=jnp.full((), -1, jnp.int32),
        reducers=empty_reducers(static),
    )


EVENT_UNIFORM_DTYPE = jnp.float32
"""Precision in which the event uniforms are drawn, whatever the scene's: float32 uniforms are
multiples of 2⁻²⁴ and exact in float64, so both precisions share a seed's events. The cost is
float64's resolution below 2⁻²⁴: an Exp(1) gap or lifetime from −log(1 − u) is at most
24 ln 2 = 16.6 (probability 6e-8 per event of a longer one)."""


def draw_events(static, state, seed):
    """Pre-draw the uniforms of the next `events_per_chunk` formation events of each species
    (drawn in `EVENT_UNIFORM_DTYPE`, held in the scene's precision)."""
    key = jax.random.key(seed)
    clocks = {}
    for name in static.species_names:
        species_key = jax.random.fold_in(key, SPECIES.index(name) + 1)
        clock = state.formation[name]
        numbers = clock.event_count + jnp.arange(static.events_per_chunk, dtype=jnp.int32)
        events = jax.vmap(
            lambda n, k=species_key: jax.random.uniform(
                jax.random.fold_in(k, n), (EVENT_FIELDS,), EVENT_UNIFORM_DTYPE
            )
        )(numbers).astype(static.dtype)
        clocks[name] = dataclasses.replace(clock, events_start=clock.event_count, events=events)
    return dataclasses.replace(state, formation=clocks)


def _open_window_kept(static, reducers):
    """Zeroed chunk reducers that keep the open pause window (its distance and steps) and
    whether the last closed window was paused, so that windows and pauses span chunk
    boundaries: otherwise each chunk would drop its last, partial window, a chunk shorter than
    a window would close none, and a pause across a boundary would count twice."""
    return dataclasses.replace(empty_reducers(static),
                               window_distance_um=reducers.window_distance_um,
                               window_steps=reducers.window_steps,
                               last_window_paused=reducers.last_window_paused)


def _record(state):
    """One trajectory sample: distance x (µm), tip gap (µm), bonds per species (the host adds
    the sample times)."""
    return {
        "distance_um": state.distance_um,
        "tip_gap_um": state.tip_gap_um,
        "bonds": {name: jnp.sum(bonds.active).astype(jnp.int32)
                  for name, bonds in state.bonds.items()},
    }


def _chunk(static, steps, state, parameters, seed, hydrodynamic_velocity):
    step = step_module.make_step(static)
    state = draw_events(static, state, seed)
    state = dataclasses.replace(state, reducers=_open_window_kept(static, state.reducers))
    advance = lambda s, _: (step(s, parameters, hydrodynamic_velocity), None)  # noqa: E731
    stride = static.trajectory_stride_steps
    if stride:
        def recorded(s, _):
            s, _ = jax.lax.scan(advance, s, None, length=stride)
            return s, _record(s)

        state, records = jax.lax.scan(recorded, state, None, length=steps // stride)
        if steps % stride:  # the run's last, partial interval: one more sample at its end
            state, _ = jax.lax.scan(advance, state, None, length=steps % stride)
            records = jax.tree_util.tree_map(
                lambda r, last: jnp.concatenate([r, last[None]]), records, _record(state))
        return state, records
    state, _ = jax.lax.scan(advance, state, None, length=steps)
    return state, None


_chunk_batched = jax.jit(
    jax.vmap(_chunk, in_axes=(None, None, 0, 0, 0, 0)), static_argnums=(0, 1)
)
_initial_batched = jax.jit(jax.vmap(initial_state, in_axes=(None, 0)), static_argnums=0)
_hydrodynamic_velocity = jax.jit(jax.vmap(lambda p: p.hydrodynamic_velocity_um_per_s()))


@dataclasses.dataclass
class SimulationResult:
    """Statistics of a batch of runs, as NumPy arrays with a leading batch axis.

    Velocities in µm/s, times in s. `velocity_histogram` counts pause windows by window
    velocity / V_H over `histogram_edges`. Per-species dicts: `mean_bonds`, `max_bonds`,
    `formations`, `breakages`, `mean_lifetime_s` (NaN where no bond broke). `flags` is the final
    error bitmask (`jaxad.step`), `overflow` whether a capacity problem remained, `reruns` how
    many times each cell made its batch grow its sizes (a chunk repeated, module docstring),
    `capacity` the final bond slots (of the species with the most), `final_static` the static
    config the batch ended with (its sizes: `.capacities` per species, formations per step,
    events per chunk), which `simulate(..., fixed_sizes=True)` can start from.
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
    reruns: np.ndarray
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


CAPACITY_HEADROOM = 2.0
"""Initial bond slots per species, as a multiple of the molecules of a full contact disk."""

SLIP_SPEED_MARGIN = 1.5
"""Sizing assumes contact slip speeds up to this multiple of a free sphere's slip speed."""


def _rate_bounds(static, parameters):
    """Host-side estimates for sizing: (fastest formation rate in 1/s, over species and cells;
    per species name, the molecules of the largest contact disk over cells).

    The rate is that of fresh contact at the equilibrium gap with the on-rate convention, times
    the slip factor at `SLIP_SPEED_MARGIN` × the free sphere's contact slip speed |U − aΩ|.
    The disk's molecules, ρ · 2π a_tip s_c at zero gap, bound the bonds that hold molecules of
    the disk at once; bonds whose wall anchors have left the disk can add to them, so this is an
    estimate, not a bound, and growth in place handles the rest.
    """
    rate, molecules = _rate_bounds_batched(static, parameters)
    molecules = np.asarray(molecules, np.float64)
    largest = {name: float(molecules[..., index].max())
               for index, name in enumerate(static.species_names)}
    return float(jnp.max(rate)), largest


def _cell_rate_bounds(static, p):
    """`_rate_bounds` of one cell (jitted and vmapped as `_rate_bounds_batched`): the fastest
    formation rate over species (1/s) and the contact disk's molecules per species (S,)."""
    use_slip = static.has("slip_on_rate")
    gap = p.equilibrium_tip_gap_um()
    slip_speed = jnp.zeros(())
    if use_slip:
        velocity, angular_velocity = hydrodynamics.free_motion(
            p.smooth_gap_um(gap), p.radius_um, p.viscosity, p.shear_rate_per_s)
        slip_speed = SLIP_SPEED_MARGIN * jnp.abs(velocity - p.radius_um * angular_velocity)
    rates, molecules = [jnp.zeros(())], []
    for name, side in static.species:
        species = p.species[name]
        density = species.limiting_density_per_um2(side)
        on_rate = species.on_rate_per_limiting_molecule(side, static.on_rate)
        slip_factor = rest_factor = jnp.ones(())
        if use_slip:
            slip_factor, rest_factor = (kinetics.slip_on_rate_factor(
                speed, p.slip_encounter_length_um, p.slip_diffusivity_um2_per_s,
                form=static.slip_form, max_enhancement=species.max_enhancement,
                rest_fraction=p.slip_rest_fraction, on_rate_per_s=on_rate)
                for speed in (slip_speed, jnp.zeros(())))
        fresh = density * formation.formation_rate_integral(
            gap, p.tip_radius_um, on_rate, species.reactive_compliance_um,
            p.spring_constant, p.rest_length_um, p.thermal_energy,
        )
        rate = jnp.maximum(slip_factor, rest_factor) * fresh
        cutoff = formation.cutoff_separation(p.rest_length_um,
                                             species.reactive_compliance_um,
                                             p.spring_constant, p.thermal_energy)
        if static.capture_limit == "swept_flux":  # at most the rate at rest plus the flux
            flux = formation.swept_flux(density, formation.contact_disk_radius_squared(
                gap, p.tip_radius_um, cutoff), slip_speed)
            rate = jnp.minimum(rate, rest_factor * fresh + flux)
        rates.append(jnp.maximum(rate, fresh))
        molecules.append(density * formation.contact_disk_area(0.0, p.tip_radius_um,
                                                               cutoff))
    return jnp.max(jnp.stack(rates)), jnp.stack(molecules) if molecules else jnp.zeros((0,))


_rate_bounds_batched = jax.jit(jax.vmap(_cell_rate_bounds, in_axes=(None, 0)), static_argnums=0)


EVEN_CHUNK_SHORTEST = 0.25
"""`even_chunk_steps` accepts an even chunk down to this fraction of the longest allowed."""


def even_chunk_steps(total_steps, chunk_steps, stride_steps=0):
    """The chunk length (steps) for a run of `total_steps`. The longest allowed is
    min(`chunk_steps`, `total_steps`) rounded down to a multiple of the trajectory stride
    `stride_steps` (0: no trajectory). The result is the longest multiple of the stride, from
    there down to `EVEN_CHUNK_SHORTEST` of it, that divides the run into equal chunks, or else
    the longest allowed, with a shorter last chunk. Each chunk length is a compiled program
    (seconds on a CPU), so an uneven last chunk would compile a second one: 10 s at dt 3e-5 s
    (the default until 2026-12-20) is 333 333 steps, run as 77 chunks of 4329 instead of 66 of
    5000 and one of 3333. Results do not depend on the chunk length (module docstring)."""
    stride = max(1, stride_steps)
    longest = min(chunk_steps, total_steps)
    longest = max(stride, longest // stride * stride)
    shortest = max(stride, math.ceil(EVEN_CHUNK_SHORTEST * longest))
    for length in range(longest, shortest - 1, -stride):
        if total_steps % length == 0:
            return length
    return longest


EVENTS_PER_CHUNK_START_CAP = 4096
"""Most pre-drawn formation events per chunk and species a run that can grow starts with. The
sizing rule takes the fastest rate, an empty contact disk's at 1.5× a free sphere's slip, which
a dense cell holds only until its disk fills: E7's densest cell (selectin and ICAM-1 100 /µm²,
γ_int 4 Å, k_f0,int 1000 1/s) was given 131 072 events per 5000-step chunk and formed at most
87 in one. Drawing and holding them (5 uniforms each, 2.6 MB per cell) cost 1.4–1.8× its
step time (benchmarks/dense_cell.py, docs/results/performance.md), with results bit-identical at
any supply. A run that needs more doubles its supply in place (one chunk repeated, module
docstring)."""


def sized_for_steps(static, parameters, total_steps, growable=True):
    """Choose chunk length, formations per step, event supply and capacity for a run.

    - chunk length: `even_chunk_steps`;
    - formations per step: the smallest k whose Poisson tail P(N > k) at the fastest rate is
      below 1e-6 per step;
    - events per chunk: 1.5 × the expected events + 6 standard deviations + 16, to a power of 2;
      with `growable` (a run that grows in place) at most `EVENTS_PER_CHUNK_START_CAP`;
    - capacity, per species: the scene's, or less where `CAPACITY_HEADROOM` × the molecules
      of the species' full contact disk (`_rate_bounds`) + the formations per step is lower,
      at least 8; growth in place enlarges it. A sparse species does not pay for a dense one's
      slots (each slot costs the same work per step, docs/results/performance.md).
    """
    chunk = even_chunk_steps(total_steps, static.chunk_steps, static.trajectory_stride_steps)
    rate, molecules = _rate_bounds(static, parameters)
    per_step = rate * static.dt_s
    formations = max(1, int(poisson.isf(1e-6, per_step))) if per_step > 0 else 1
    changes = dict(chunk_steps=chunk,
                   max_formations_per_step=max(static.max_formations_per_step, formations))
    if static.events_per_chunk == 0:
        expected = rate * chunk * static.dt_s
        wanted = 1.5 * expected + 6.0 * math.sqrt(expected) + 16
        changes["events_per_chunk"] = 1 << math.ceil(math.log2(wanted))
        if growable:
            changes["events_per_chunk"] = min(changes["events_per_chunk"],
                                              EVENTS_PER_CHUNK_START_CAP)
    capacities = {name: max(1, min(static.capacity_of(name), max(8, math.ceil(
        CAPACITY_HEADROOM * count) + changes["max_formations_per_step"])))
        for name, count in molecules.items()}
    return dataclasses.replace(static, **changes).with_capacities(capacities)


SPLIT_FROM_CELLS = 32
"""Batches of at least this many cells are cut into one slice per device."""


def _split(cells):
    """Devices to use and the (padded) cells per device.

    Small batches run on one device, padded to a power of two; large ones are cut into one
    slice per device, padded to a multiple of 8. Few distinct shapes mean few compilations
    (each costs seconds), at a padding cost below 2× for small and 8 cells per device for large
    batches.
    """
    devices = jax.devices()
    if cells < SPLIT_FROM_CELLS or len(devices) == 1:
        return devices[:1], 1 << (cells - 1).bit_length()
    per_device = -(-cells // len(devices))
    return devices, -(-per_device // 8) * 8


def _run(static, parameters, seeds, total_steps, progress, checkpoint=None):
    """Run a batch from `static`'s sizes, grown in place where a cell overflows
    (`_chunk_growing`); returns host-side sums and the final sizes.

    A large batch is cut into one equal slice per device (`jax.devices()`; on CPU one per
    core, see `jaxad/__init__.py`), padded by repeating the last cell (`_split`); every chunk is
    dispatched to all devices before any result is awaited, so the slices run concurrently.
    `checkpoint`: a `jaxad.checkpoint.Checkpoint` to resume from and to save to between
    chunks (every cell's state and the sums so far), or None.
    """
    cells = len(seeds)
    devices, per_device = _split(cells)
    padded = np.minimum(np.arange(per_device * len(devices)), cells - 1)
    identity = (checkpoint and fingerprint(
        static, seeds, total_steps, __version__,
        *[np.asarray(leaf) for leaf in jax.tree_util.tree_leaves(parameters)]))
    resumed = checkpoint and checkpoint.load(identity)
    if resumed:
        static, sums = resumed["static"], resumed["sums"]
        resumed_state = _with_events(static, resumed["state"])
        checkpoint.say(f"resuming from checkpoint {checkpoint.path} at step {sums['done']} "
                       f"of {total_steps}")
        checkpoint.resumed_share = sums["done"] / total_steps
    else:
        sums = _empty_sums(static, cells)
    slices = []
    for number, device in enumerate(devices):
        rows = padded[number * per_device:(number + 1) * per_device]
        part_parameters, part_seeds = jax.device_put(
            (_take(parameters, jnp.asarray(rows)), jnp.asarray(seeds[rows], jnp.uint32)), device)
        state = (jax.device_put(_host_rows(resumed_state, rows), device) if resumed
                 else _initial_batched(static, part_parameters))
        slices.append([state, part_parameters, part_seeds,
                       _hydrodynamic_velocity(part_parameters)])
    gather = lambda parts: np.concatenate([np.asarray(x) for x in parts])[:cells]  # noqa: E731
    gathered = lambda tree: jax.tree_util.tree_map(  # noqa: E731
        lambda *xs: gather(xs), *[jax.device_get(part) for part in tree])
    while sums["done"] < total_steps:
        steps = min(static.chunk_steps, total_steps - sums["done"])
        stride = static.trajectory_stride_steps
        if stride:
            sums["sample_steps"] += [sums["done"] + stride * (i + 1)
                                     for i in range(steps // stride)]
            if steps % stride:
                sums["sample_steps"].append(sums["done"] + steps)
        static, chunk_records, sums["flags"], repeats = _chunk_growing(
            static, steps, slices, gather, sums["flags"], sums["growths"],
            MAX_GROWTHS - sums["growth_count"])
        sums["growth_count"] += repeats
        _add_reducers(sums, gathered([part[0].reducers for part in slices]))
        if chunk_records[0] is not None:
            sums["records"].append(gathered(chunk_records))
        sums["done"] += steps
        if checkpoint and sums["done"] < total_steps and checkpoint.due():
            state = _without_events(gathered([part[0] for part in slices]))
            checkpoint.save(identity, dict(static=static, sums=sums, state=state))
        progress.update(sums["done"])
    final = gathered([part[0] for part in slices])
    totals = sums["totals"]
    totals["distance"] = (np.asarray(final.distance_um, np.float64)
                          - np.asarray(final.distance_compensation, np.float64))
    totals["flags"] = np.asarray(final.flags, np.int64)
    totals["first_nonfinite_step"] = np.asarray(final.first_nonfinite_step, np.int64)
    hydrodynamic_velocity = gather([part[3] for part in slices])
    return dict(
        static=static, seeds=seeds, steps=sums["done"], totals=totals,
        histogram=sums["histogram"], per_species=sums["per_species"], records=sums["records"],
        sample_steps=sums["sample_steps"], growths=sums["growths"],
        hydrodynamic_velocity=np.asarray(hydrodynamic_velocity, np.float64),
    )


def _without_events(state):
    """A host-side batch `state` for a checkpoint, its pre-drawn formation events left out:
    `draw_events` redraws them at the start of every chunk from the seed and event count, and
    they are 95% of the bytes (E9's densest chunk: 35 of 37 MB)."""
    return dataclasses.replace(state, formation={
        name: dataclasses.replace(clock, events=clock.events[:, :0])
        for name, clock in state.formation.items()})


def _with_events(static, state):
    """`_without_events`'s `state` with zeroed event arrays of `static`'s size, which the next
    chunk overwrites before it reads them."""
    return dataclasses.replace(state, formation={
        name: dataclasses.replace(clock, events=np.zeros(
            (len(clock.event_count), static.events_per_chunk, EVENT_FIELDS), static.dtype))
        for name, clock in state.formation.items()})


def _host_rows(tree, rows):
    """The rows `rows` of every leaf of a host-side (NumPy) `tree`."""
    return jax.tree_util.tree_map(lambda leaf: leaf[rows], tree)


def _empty_sums(static, cells):
    """The host-side state of a run before its first chunk (`_run`): float64 sums of the chunk
    reducers, trajectory records, growths, bitmasks and the steps done."""
    return dict(
        totals={key: np.zeros(cells) for key in ("windows", "paused", "pauses")},
        histogram=np.zeros((cells, static.histogram_bins)),
        per_species={name: {key: np.zeros(cells) for key in
                            ("bond_steps", "max_bonds", "formations", "breakages", "lifetime",
                             "overflowed")} for name in static.species_names},
        records=[], sample_steps=[], growths=np.zeros(cells, np.int64), growth_count=0,
        done=0, flags=np.zeros(cells, np.int64),
    )


def _add_reducers(sums, reducers):
    """Add one chunk's reducers (host arrays over cells) to the run's `sums` (`_empty_sums`)."""
    sums["totals"]["windows"] += reducers.windows
    sums["totals"]["paused"] += reducers.paused_windows
    sums["totals"]["pauses"] += reducers.pauses
    sums["histogram"] += reducers.velocity_histogram
    for name, species_sums in sums["per_species"].items():
        r = reducers.species[name]
        species_sums["bond_steps"] += r.bond_steps
        species_sums["max_bonds"] = np.maximum(species_sums["max_bonds"], r.max_bonds)
        species_sums["formations"] += r.formations
        species_sums["breakages"] += r.breakages
        species_sums["lifetime"] += r.lifetime_sum_s
        species_sums["overflowed"] += r.overflowed_formations


def _chunk_growing(static, steps, slices, gather, flags, growths, allowed):
    """Run one chunk of `steps` steps on every slice (`_run`), growing the sizes in place while
    a cell newly overflows, at most `allowed` times (module docstring, "Overflow").

    `slices` are updated to the chunk's end; `flags` (cells,) are the bitmasks at its start;
    `growths` (cells,) counts the growths each cell triggered (updated). Returns the static
    sizes the chunk ran with, its trajectory records per slice, the bitmasks at its end and the
    number of growths. The contact disks' molecules that cap a growth (`missing_slots`) are
    computed only when a cell overflows.
    """
    started = [part[0] for part in slices]
    repeats = 0
    while True:
        outcomes = [_chunk_batched(static, steps, state, *part[1:])
                    for state, part in zip(started, slices, strict=True)]
        ended = gather([np.asarray(jax.device_get(state.flags)) for state, _ in outcomes])
        ended = ended.astype(np.int64)
        new = np.nonzero((ended & ~flags) & step_module.undersized_flags(static))[0]
        if len(new) == 0 or repeats >= allowed:
            break
        reducers = jax.tree_util.tree_map(
            lambda *parts: gather([np.asarray(part) for part in parts]),
            *[jax.device_get(state.reducers.species) for state, _ in outcomes])
        disk_molecules = gather([np.asarray(_rate_bounds_batched(static, part[1])[1])
                                 for part in slices]).astype(np.float64)
        disk_molecules = dict(zip(static.species_names, disk_molecules.T, strict=True))
        grown = _grown(static, int(np.bitwise_or.reduce(ended[new])),
                       missing_slots(reducers, new, steps * static.dt_s, disk_molecules))
        if grown is None:
            break
        repeats += 1
        growths[new] += 1
        static = grown
        started = [_resized_batched(static, state) for state in started]
    for part, (state, _) in zip(slices, outcomes, strict=True):
        part[0] = state
    return static, [record for _, record in outcomes], ended, repeats


MISSING_SLOTS_HEADROOM = 2.0
"""Factor on the mean number of bonds that found no slot (`missing_slots`): the peak of a
fluctuating count lies above its mean."""


def missing_slots(species_reducers, cells, duration_s, disk_molecules):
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


def capacity_ladder(wanted):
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


def _resized(static, state):
    """One cell's `state` with its bond arrays padded by empty slots to `static.capacities` and
    room for `static.events_per_chunk` events (drawn afresh at the next chunk's start)."""
    def padded(name, bonds):
        extra = _empty_bonds(static, name, static.capacity_of(name) - bonds.active.shape[0])
        return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), bonds, extra)

    events = lambda clock: jnp.zeros((static.events_per_chunk, EVENT_FIELDS),  # noqa: E731
                                     clock.events.dtype)
    return dataclasses.replace(
        state,
        bonds={name: padded(name, bonds) for name, bonds in state.bonds.items()},
        formation={name: dataclasses.replace(clock, events=events(clock))
                   for name, clock in state.formation.items()},
    )


_resized_batched = jax.jit(jax.vmap(_resized, in_axes=(None, 0)), static_argnums=0)


def batch_parameters(parameters, cells):
    """Broadcast scalar leaves to a batch of `cells`."""
    def broadcast(leaf):
        leaf = jnp.asarray(leaf)
        return jnp.broadcast_to(leaf, (cells,) + leaf.shape[1:] if leaf.ndim else (cells,))
    return jax.tree_util.tree_map(broadcast, parameters)


def _batch_size(parameters):
    """The batch size of `parameters` (None when every leaf is a scalar)."""
    sizes = {}
    for path, leaf in jax.tree_util.tree_leaves_with_path(parameters):
        if jnp.ndim(leaf) > 0:
            sizes.setdefault(jnp.shape(leaf)[0], jax.tree_util.keystr(path))
    if len(sizes) > 1:
        described = ", ".join(f"parameters{path} has {size}" for size, path in sizes.items())
        raise ParameterError("parameter leaves have different batch sizes (" + described
                             + "); allowed: one size for every batched leaf, scalars elsewhere")
    return next(iter(sizes), None)


def _checked_seeds(seeds, scene, batch):
    """Seeds as int64, one per cell; `ParameterError` for anything else."""
    if seeds is None:
        return scene.seed + np.arange(batch or 1)
    array = np.atleast_1d(np.asarray(seeds))
    if array.ndim != 1 or array.size == 0:
        raise ParameterError(f"seeds must be a non-empty list of integers, got shape "
                             f"{array.shape}")
    if not np.issubdtype(array.dtype, np.integer):
        raise ParameterError(f"seeds must be integers in [0, 2**32), got dtype {array.dtype}")
    if batch is not None and batch != len(array):
        raise ParameterError(f"seeds has {len(array)} entries but parameters a batch of "
                             f"{batch}; allowed: one seed per cell")
    if np.any(array < 0) or np.any(array >= 2**32):
        raise ParameterError(f"seeds must be integers in [0, 2**32), got {array.min()} to "
                             f"{array.max()}")
    return array.astype(np.int64)


def _checked_parameters(scene, parameters):
    """`parameters` (default the scene's), validated against the scene's species."""
    if parameters is None:
        return scene.parameters()
    validate_parameters(parameters)
    missing = [name for name in scene.static.species_names if name not in parameters.species]
    if missing:
        raise ParameterError(f"parameters.species lacks {missing[0]!r}, which the scene "
                             f"simulates; allowed: a SpeciesParameters for each of "
                             f"{', '.join(scene.static.species_names) or 'no species'}")
    return parameters


@jax.jit
def _take(tree, index):
    """The rows `index` of every leaf of `tree` (one compiled gather, not one dispatch per
    leaf)."""
    return jax.tree_util.tree_map(lambda leaf: leaf[index], tree)


def simulate(scene, parameters=None, seeds=None, progress=False, fixed_sizes=False,
             checkpoint=None):
    """Run `scene` for `scene.duration_s` on one cell or a batch; returns `SimulationResult`.

    `parameters`: a `jaxad.state.Parameters` (default `scene.parameters()`), its leaves scalars
    or arrays with one leading batch axis. `seeds`: integers, one per cell (module docstring).
    `progress`: report progress on stderr (off by default in Python; `jaxad.progress`), or a
    callable `report(done_steps, total_steps)` called after every chunk of steps.
    A float64 scene runs inside `jax.enable_x64(True)`, which it leaves as it found it.
    `fixed_sizes`: start with `scene.static`'s sizes as given (from `sized_static` over a larger
    set of cells, so that several batches share one compiled program, as `jaxad.sweep` does)
    instead of sizing them for this batch; they still grow in place where a cell overflows.
    `checkpoint`: a file path (or a `jaxad.checkpoint.Checkpoint`) where a long run saves its
    state every `jaxad.checkpoint.CHECKPOINT_INTERVAL_S` of wall time; rerun with the same
    arguments after an interruption, it resumes from there and gives the uninterrupted result.
    The caller removes the file when it has kept the result (`Checkpoint.discard`).
    Bad input (a non-finite or out-of-range parameter, mismatched batch sizes, bad seeds, a
    scene changed in Python beyond a scene file's ranges) raises `ParameterError` before
    anything runs (`jaxad.validation`).
    """
    return _in_precision(scene, _simulate, scene, parameters, seeds, progress, fixed_sizes,
                         checkpoint)


def sized_static(scene, parameters):
    """The static config (capacity, formations per step, events per chunk, chunk length) that
    `simulate` would choose for the batch `parameters` (leaves with a leading batch axis)."""
    return _in_precision(scene, lambda: sized_for_steps(
        scene.static, _as_batch(scene, parameters, _batch_size(parameters) or 1),
        scene.total_steps))


def _in_precision(scene, function, *arguments):
    """`function(*arguments)`, inside `jax.enable_x64(True)` for a float64 scene (which leaves
    the flag as it found it)."""
    if scene.static.precision == "float64":
        with jax.enable_x64(True):
            return function(*arguments)
    return function(*arguments)


def _as_batch(scene, parameters, cells):
    """`parameters` in the scene's float type, scalar leaves broadcast to `cells`."""
    return batch_parameters(jax.tree_util.tree_map(
        lambda leaf: jnp.asarray(leaf, scene.static.dtype), parameters), cells)


def _simulate(scene, parameters, seeds, progress, fixed_sizes=False, checkpoint=None):
    validate_scene(scene)
    parameters = _checked_parameters(scene, parameters)
    batch = _batch_size(parameters)
    seeds = _checked_seeds(seeds, scene, batch)
    cells = len(seeds)
    parameters = _as_batch(scene, parameters, cells)
    total_steps = scene.total_steps
    started = time.perf_counter()
    progress_bar = (Callback(progress, total_steps) if callable(progress)
                    else Progress(total_steps, scene.static.dt_s, cells, progress))
    static = scene.static if fixed_sizes else sized_for_steps(scene.static, parameters, total_steps)
    if checkpoint is not None and not isinstance(checkpoint, Checkpoint):
        checkpoint = Checkpoint(checkpoint)
    outcome = _run(static, parameters, seeds, total_steps, progress_bar, checkpoint)
    progress_bar.close()
    return _result(scene, outcome, time.perf_counter() - started)


def _result(scene, outcome, wall_time_s):
    static, seeds, flags = outcome["static"], outcome["seeds"], outcome["totals"]["flags"]
    duration = outcome["steps"] * static.dt_s
    windows = outcome["totals"]["windows"]
    names = static.species_names
    per_species = outcome["per_species"]
    steps = outcome["steps"]
    trajectory = None
    if outcome["records"]:
        records = outcome["records"]
        trajectory = {
            "time_s": np.asarray(outcome["sample_steps"]) * static.dt_s,
            "distance_um": np.concatenate([r["distance_um"] for r in records], axis=1),
            "tip_gap_um": np.concatenate([r["tip_gap_um"] for r in records], axis=1),
        }
        for name in names:
            trajectory[f"bonds_{name}"] = np.concatenate([r["bonds"][name] for r in records],
                                                         axis=1)
    capacity_bits = sum(step_module.capacity_flag(name) for name in names)
    overflow = (flags & capacity_bits) != 0
    first_nonfinite = outcome["totals"]["first_nonfinite_step"]
    alarms = step_module.FLAG_NONFINITE | step_module.FLAG_GAP_GUARD
    valid = (first_nonfinite < 0) & ((flags & alarms) == 0) & ~overflow
    invalid_to_nan = lambda values: np.where(valid, values, np.nan)  # noqa: E731
    with np.errstate(invalid="ignore", divide="ignore"):
        lifetimes = {name: invalid_to_nan(per_species[name]["lifetime"]
                                          / per_species[name]["breakages"]) for name in names}
    return SimulationResult(
        scene=scene,
        seeds=seeds,
        mean_velocity_um_per_s=invalid_to_nan(outcome["totals"]["distance"] / duration),
        hydrodynamic_velocity_um_per_s=outcome["hydrodynamic_velocity"],
        paused_fraction=invalid_to_nan(outcome["totals"]["paused"] / np.maximum(windows, 1)),
        windows=windows,
        pauses=outcome["totals"]["pauses"],
        velocity_histogram=outcome["histogram"],
        histogram_edges=np.linspace(0.0, step_module.HISTOGRAM_UPPER_RATIO,
                                    static.histogram_bins + 1),
        mean_bonds={name: invalid_to_nan(per_species[name]["bond_steps"] / steps)
                    for name in names},
        max_bonds={name: per_species[name]["max_bonds"] for name in names},
        formations={name: per_species[name]["formations"] for name in names},
        breakages={name: per_species[name]["breakages"] for name in names},
        mean_lifetime_s=lifetimes,
        flags=flags,
        valid=valid,
        first_nonfinite_step=first_nonfinite,
        overflow=overflow,
        reruns=outcome["growths"],
        capacity=np.full(len(seeds), static.capacity),
        trajectory=trajectory,
        wall_time_s=wall_time_s,
        final_static=static,
    )
