"""The compiled program of a run: a cell's initial state, its pre-drawn events, and one chunk of
steps (`advance_chunk`, the scan of `jaxad.simulate.scan`), vmapped over cells and jitted once
per (static config, chunk length) (`jaxad.simulate`, "Seeds"); the differentiable run calls
`advance_chunk` for its whole run (`jaxad.simulate`, "One scan").
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp

from .. import step as step_module
from ..scene import StaticConfig
from ..state import (
    EVENT_FIELDS,
    SPECIES,
    BondArrays,
    CellState,
    FormationClock,
    Reducers,
    SpeciesReducers,
)
from .scan import NO_GRADIENTS, Adjoint, scan_steps


def empty_reducers(static: StaticConfig) -> Reducers:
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


def empty_bonds(static: StaticConfig, name: str, slots: int) -> BondArrays:
    """`slots` inactive bond slots of species `name`, with the per-slot state the scene's
    kinetics and effects need."""
    return BondArrays.empty(slots, static.dtype, static.kinetics == "smoothed",
                            name in static.tether_species)


def initial_state(static: StaticConfig, parameters) -> CellState:
    """A cell at its gravity–repulsion equilibrium gap with no bonds (docs/design/model.md).
    `parameters`: the cell's `jaxad.state.Parameters`."""
    dtype = static.dtype
    zero = jnp.zeros((), dtype)
    return CellState(
        step_index=jnp.zeros((), jnp.int32),
        tip_gap_um=parameters.equilibrium_tip_gap_um().astype(dtype),
        distance_um=zero,
        distance_compensation=zero,
        bonds={name: empty_bonds(static, name, slots)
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


def draw_events(static: StaticConfig, state: CellState, seed) -> CellState:
    """Pre-draw the uniforms of the next `events_per_chunk` formation events of each species
    (drawn in `EVENT_UNIFORM_DTYPE`, held in the scene's precision) for the cell of integer
    `seed`; returns `state` with them."""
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


def open_window_kept(static: StaticConfig, reducers: Reducers) -> Reducers:
    """Zeroed chunk reducers that keep the open pause window (its distance and steps) and
    whether the last closed window was paused, so that windows and pauses span chunk
    boundaries: otherwise each chunk would drop its last, partial window, a chunk shorter than
    a window would close none, and a pause across a boundary would count twice."""
    return dataclasses.replace(empty_reducers(static),
                               window_distance_um=reducers.window_distance_um,
                               window_steps=reducers.window_steps,
                               last_window_paused=reducers.last_window_paused)


class TrajectorySample(eqx.Module):
    """One trajectory sample of a cell (the host adds the sample times), or of a batch with a
    leading axis: `bonds` the bonds held per species name (int32), `distance_um` the distance x
    (µm), `tip_gap_um` the tip gap (µm). The fields are in the order of their leaves in the
    compiled chunk's outputs."""

    bonds: dict
    distance_um: jax.Array
    tip_gap_um: jax.Array


def trajectory_sample(state: CellState) -> TrajectorySample:
    """The `TrajectorySample` of `state`."""
    return TrajectorySample(
        bonds={name: jnp.sum(bonds.active).astype(jnp.int32)
               for name, bonds in state.bonds.items()},
        distance_um=state.distance_um, tip_gap_um=state.tip_gap_um)


def advance_chunk(static: StaticConfig, steps: int, state: CellState, parameters, seed,
                  hydrodynamic_velocity, adjoint: Adjoint = NO_GRADIENTS,
                  every: int | None = None, record=None):
    """One cell `steps` steps on (`scan_steps` of `jaxad.step.make_step`), its events drawn
    afresh for `seed` and its chunk reducers zeroed (`open_window_kept`); the one entry point
    of the exact run's chunks and of the differentiable run.

    Arguments: `hydrodynamic_velocity` V_H (µm/s); `adjoint` `NoGradients()` or
    `CheckpointedGradients()` (`jaxad.simulate.scan`); `every`, `record`: sample
    `record(state)` every `every` steps
    (default the trajectory: `static.trajectory_stride_steps`, `trajectory_sample`).

    Returns: (state, samples or None)."""
    step = step_module.make_step(static)  # the kinetics mode: static's kind, parameters' T
    state = draw_events(static, state, seed)
    state = dataclasses.replace(state, reducers=open_window_kept(static, state.reducers))
    every = static.trajectory_stride_steps if every is None else every
    return scan_steps(lambda s: step(s, parameters, hydrodynamic_velocity), state, steps,
                      every, trajectory_sample if record is None else record, adjoint)


advance_chunk_batched = jax.jit(
    jax.vmap(advance_chunk, in_axes=(None, None, 0, 0, 0, 0)), static_argnums=(0, 1)
)
"""`advance_chunk` over a batch of cells, jitted (static config and steps static)."""
initial_state_batched = jax.jit(jax.vmap(initial_state, in_axes=(None, 0)), static_argnums=0)
"""`initial_state` over a batch of cells, jitted."""
hydrodynamic_velocity_batched = jax.jit(jax.vmap(lambda p: p.hydrodynamic_velocity_um_per_s()))
"""V_H (µm/s) of a batch of `Parameters`, jitted."""


def resized(static: StaticConfig, state: CellState) -> CellState:
    """One cell's `state` with its bond arrays padded by empty slots to `static.capacities` and
    room for `static.events_per_chunk` events (drawn afresh at the next chunk's start)."""
    def padded(name, bonds):
        extra = empty_bonds(static, name, static.capacity_of(name) - bonds.active.shape[0])
        return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), bonds, extra)

    events = lambda clock: jnp.zeros((static.events_per_chunk, EVENT_FIELDS),  # noqa: E731
                                     clock.events.dtype)
    return dataclasses.replace(
        state,
        bonds={name: padded(name, bonds) for name, bonds in state.bonds.items()},
        formation={name: dataclasses.replace(clock, events=events(clock))
                   for name, clock in state.formation.items()},
    )


resized_batched = jax.jit(jax.vmap(resized, in_axes=(None, 0)), static_argnums=0)
"""`resized` over a batch of cells, jitted."""
