"""The step's formation phase: one species' bonds formed at the new gap (layer 4, under
`jaxad.step`).

The species' formation rate (`_formation_rate`: the free molecules of the contact disk under
the scene's depletion rule, the on-rate convention and the slip factor) is added to its
formation hazard; each time that passes the next pre-drawn event's Exp(1) gap, a vertical bond
forms at a sampled separation and angle (`jaxad.physics.formation`'s exact sampler) in the
first free slot (cumulative rank, never a sort). The events are decided per cell first
(`_formation_events`: a few scalars per possible formation), then written into the slots in one
pass: the k-th formation goes to the free slot of rank k, so each slot array is read and
written once per step however many formations the step allows (docs/results/performance.md).

The phase raises its own flag bits (`FLAG_FORMATION_DELAYED`, `FLAG_EVENTS_EXHAUSTED`,
`capacity_flag`), which `jaxad.step` combines into `CellState.flags`. Units: µm, s, pN.
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp

from .numerics import kahan_add, materialized, named_phase, running_count
from .physics import formation, kinetics
from .state import SPECIES, BondArrays, FormationClock

FLAG_FORMATION_DELAYED = 1 << 4
"""More formation events were due in one step than `max_formations_per_step`; the surplus
formed in the next step (no event is lost: its hazard carries over). A shift of one dt, the
scheme's own time resolution; informational (`jaxad.step.INFORMATIONAL_FLAGS`).
`jaxad.simulate` sizes the limit so that this is rare per step (Poisson tail below 1e-6); a
run of 10⁵–10⁶ steps can still meet it (docs/design/stability.md, "Runtime guards")."""
FLAG_EVENTS_EXHAUSTED = 1 << 5
"""A chunk used all `events_per_chunk` pre-drawn events; formation paused. The host repeats the
chunk with more."""

UNROLLED_FORMATIONS = 4
"""Up to this many formation decisions per step are unrolled; more run in a `lax.scan`."""

SELECTED_BY_RANK_UP_TO = 64
"""Up to this many placeable formations per step, `_by_rank` selects; beyond, it gathers.
Measured on this 2-core CPU (64 cells, 64 slots, CPU time per 500 steps): the gather costs
about 0.6 s whatever the count, the chain of selects 0.15 s + 3 ms per formation (0.25 s at
32, 0.36 s at 64), so the chain wins up to about 128; 64 keeps compile times short."""


def capacity_flag(species_name):
    """The flag bit (int) set when a formation of `species_name` found no free slot (counted,
    not dropped)."""
    return 1 << SPECIES.index(species_name)


def exponential_from_uniform(uniform):
    """Exp(1) variate −log(1 − u) for u uniform on [0, 1) (at most 16.6 in float32)."""
    return -jnp.log1p(-uniform)


class Formation(eqx.Module):
    """One species after the formation phase: its `bonds` (`BondArrays`) with the new bonds
    placed, its formation `clock` (`FormationClock`), the formations that found a slot
    (`formed`, int32) and those that did not (`overflowed`, int32), and the phase's `flags`
    (`FLAG_FORMATION_DELAYED`, `FLAG_EVENTS_EXHAUSTED`, the species' `capacity_flag`)."""

    bonds: BondArrays
    clock: FormationClock
    formed: jax.Array
    overflowed: jax.Array
    flags: jax.Array


class FormationEvents(eqx.Module):
    """The step's possible formations of one species: whether the k-th fired, k < K =
    `max_formations_per_step`, a prefix; and for the first n = min(K, capacity), the ones
    that can find a slot, the wall anchor (x, y) in µm relative to the centre, the breakage
    threshold Exp(1), and the formation clock's overshoot past it (the smoothed kinetics'
    starting progress). Each field is a tuple of K (or n) per-cell scalars where the
    decisions are unrolled (K ≤ `UNROLLED_FORMATIONS`), else a (K,) or (n,) array."""

    fire: tuple | jax.Array
    anchor_x: tuple | jax.Array
    anchor_y: tuple | jax.Array
    threshold: tuple | jax.Array
    overshoot: tuple | jax.Array


def _slip_factors(static, motion, species, on_rate, p):
    """The on rate's slip factor at this step's contact speed and at rest, for `species` whose
    limiting molecule's unstressed on rate is `on_rate` (1/s); both 1 without
    "slip_on_rate" (`jaxad.physics.kinetics.slip_on_rate_factor`)."""
    if not static.has("slip_on_rate"):
        one = jnp.ones((), motion.new_gap.dtype)
        return one, one
    return tuple(kinetics.slip_on_rate_factor(
        speed, p.slip_encounter_length_um, p.slip_diffusivity_um2_per_s,
        form=static.slip_form, max_enhancement=species.max_enhancement,
        rest_fraction=p.slip_rest_fraction, on_rate_per_s=on_rate,
    ) for speed in (motion.slip_speed_um_per_s, jnp.zeros_like(motion.slip_speed_um_per_s)))


@named_phase
def _formation_rate(static, name, bonds, motion, species, pieces, p):
    """Bonds of one species formed per second at the new gap (`jaxad.physics.formation`): the
    free molecules of the contact disk times the disk-averaged on rate, with the scene's
    depletion rule and on-rate convention and the slip factor. `bonds`: the species'
    `BondArrays` after breakage."""
    side = dict(static.species)[name]
    tip_radius = p.tip_radius_um
    on_rate = species.on_rate_per_limiting_molecule(side, static.on_rate)
    rate_integral = formation.formation_rate_integral(
        motion.new_gap, tip_radius, on_rate, species.reactive_compliance_um,
        p.spring_constant, p.rest_length_um, p.thermal_energy, pieces=pieces,
    )
    cutoff = formation.cutoff_separation(
        p.rest_length_um, species.reactive_compliance_um, p.spring_constant, p.thermal_energy)
    disk_radius_squared = formation.contact_disk_radius_squared(motion.new_gap, tip_radius,
                                                                cutoff)
    if static.depletion == "all_bonds":
        holding = jnp.sum(bonds.active)
    else:
        holding = formation.bonds_in_contact_disk(bonds.wall_anchor_x, bonds.wall_anchor_y,
                                                  bonds.active, disk_radius_squared)
    area = formation.contact_disk_area(motion.new_gap, tip_radius, cutoff)
    density = species.limiting_density_per_um2(side)
    unenhanced = formation.formation_rate(density, holding, rate_integral, area)
    slip_factor, rest_slip_factor = _slip_factors(static, motion, species, on_rate, p)
    if static.capture_limit == "swept_flux":
        rate = formation.swept_capture_rate(
            unenhanced * rest_slip_factor, unenhanced * slip_factor,
            formation.swept_flux(density, disk_radius_squared, motion.slip_speed_um_per_s))
    else:
        rate = unenhanced * slip_factor
    if static.depletion == "both_sides":
        # the excess side's molecules under the disk, held by bonds whose sphere anchors
        # (wall anchor + extension) lie over the disk, are not free either
        held = formation.bonds_in_contact_disk(bonds.wall_anchor_x + bonds.extension_x,
                                               bonds.wall_anchor_y + bonds.extension_y,
                                               bonds.active, disk_radius_squared)
        excess = species.excess_density_per_um2(side) * area
        rate = rate * jnp.maximum(excess - held, 0.0) / jnp.maximum(excess, 1e-30)
    return rate


@named_phase
def form_bonds(static, kinetics_mode, name, clock, bonds, motion, species, p):
    """Form one species' bonds in this step (module docstring).

    Arguments: `static` the `StaticConfig`; `kinetics_mode` the step's
    `jaxad.kinetics_modes.AbstractKinetics`; `name` the species; `clock` its
    `FormationClock` at the step's start; `bonds` its `BondArrays` after breakage; `motion`
    the step's `jaxad.step.Motion` (the new gap, the contact speed); `species` its
    `SpeciesParameters`; `p` the cell's `Parameters`.

    Returns a `Formation`."""
    dtype = motion.new_gap.dtype
    # the on rate's Gaussian pieces at the new gap, shared by rate and sampler
    pieces = materialized(formation.gaussian_pieces(
        motion.new_gap, species.reactive_compliance_um, p.spring_constant, p.rest_length_um,
        p.thermal_energy,
    ))
    increment = _formation_rate(static, name, bonds, motion, species, pieces, p) * static.dt_s
    hazard, compensation = kahan_add(clock.hazard, clock.hazard_compensation, increment)
    bonds = kinetics_mode.advance_progress(bonds, increment)
    ticked = dataclasses.replace(clock, hazard=hazard, hazard_compensation=compensation)
    new_clock, events = _formation_events(static, kinetics_mode, ticked, motion, species, p,
                                          pieces, bonds.active.shape[0])
    free = ~bonds.active
    fired = (new_clock.event_count - clock.event_count).astype(jnp.int32)  # a prefix
    formed = jnp.minimum(fired, jnp.sum(free, dtype=jnp.int32))
    overflowed = fired - formed
    rank = running_count(free) - 1
    assigned = free & (rank < fired)
    bonds = _place(bonds, assigned, _by_rank(events.anchor_x, rank),
                   _by_rank(events.anchor_y, rank), _by_rank(events.threshold, rank).astype(dtype))
    bonds = kinetics_mode.place_progress(bonds, assigned, _by_rank(events.overshoot, rank))
    supply = clock.events.shape[0]
    index = new_clock.event_count - clock.events_start
    next_gap = exponential_from_uniform(clock.events[jnp.minimum(index, supply - 1), 0])
    delayed = (index < supply) & kinetics_mode.fires(new_clock.hazard, next_gap)
    flags = (jnp.where(index >= supply, FLAG_EVENTS_EXHAUSTED, 0)
             | jnp.where(delayed, FLAG_FORMATION_DELAYED, 0)
             | jnp.where(overflowed > 0, capacity_flag(name), 0))
    return Formation(bonds, new_clock, formed, overflowed, flags)


def _by_rank(per_event, rank):
    """Per slot, the value of `per_event` (n scalars: a tuple or an (n,) array) of the event
    whose index is the slot's `rank` (C,) (the last event's where the rank is beyond it). For
    few events a chain of selects, which XLA fuses into one pass over the slots where a gather
    would not; for many, a gather."""
    if len(per_event) > SELECTED_BY_RANK_UP_TO:
        return per_event[jnp.clip(rank, 0, len(per_event) - 1)]
    chosen = jnp.broadcast_to(per_event[-1], rank.shape)
    for k in range(len(per_event) - 1):
        chosen = jnp.where(rank == k, per_event[k], chosen)
    return chosen


def _candidate_bonds(uniforms, motion, species, p, pieces):
    """Wall anchor (x, y) in µm and breakage threshold of the bonds that candidates with
    pre-drawn `uniforms` (5, …) would form at the new gap (`jaxad.physics.formation`'s
    exact sampler).

    The separation is `materialized`: XLA would otherwise recompute the normal quantile in
    each of the anchor's two kernels (docs/results/performance.md)."""
    separation = materialized(formation.sample_separation(
        uniforms[1], uniforms[2], motion.new_gap, species.reactive_compliance_um,
        p.spring_constant, p.rest_length_um, p.thermal_energy, pieces=pieces,
    ))
    anchor_x, anchor_y = formation.anchor_from_separation(
        separation, motion.new_gap, p.tip_radius_um, uniforms[3])
    return materialized((anchor_x, anchor_y, exponential_from_uniform(uniforms[4])))


@named_phase
def _formation_events(static, kinetics_mode, clock, motion, species, p, pieces, slots):
    """Decide the step's formations (per-cell work only). The k-th possible formation uses
    the pre-drawn event `event_count + k` (fired events are consecutive); it fires if the
    formation clock (`clock`, with this step's rate already integrated) has passed its Exp(1)
    gap, which is then subtracted (Kahan, in order). Returns (the `FormationClock` after the
    fired events, the `FormationEvents`); `slots` is the species' capacity.

    Up to `UNROLLED_FORMATIONS` candidates are handled one by one as per-cell scalars: batched,
    each is a (cells,) array that vectorizes, where a (cells, K) array with its short minor
    axis runs about 5× slower per element on XLA's CPU backend (docs/results/performance.md). More
    candidates are decided in a `lax.scan` and placed as (K,) arrays."""
    supply = clock.events.shape[0]
    count = static.max_formations_per_step
    placeable = min(count, slots)  # only the first C candidates can find a slot
    index = clock.event_count - clock.events_start + jnp.arange(count)
    uniforms = clock.events[jnp.minimum(index, supply - 1)].T  # (5, K)
    gaps = exponential_from_uniform(uniforms[0])
    available = index < supply

    def decide(carry, candidate):
        clock_hazard, clock_compensation, firing = carry
        gap_to_event, is_available = candidate
        # once one candidate does not fire, no later one does: the clock waits for it
        fire = firing & is_available & kinetics_mode.fires(clock_hazard, gap_to_event)
        clock_hazard, clock_compensation = kahan_add(
            clock_hazard, clock_compensation, jnp.where(fire, -gap_to_event, 0.0))
        return (clock_hazard, clock_compensation, fire), (fire, clock_hazard)

    carry = (clock.hazard, clock.hazard_compensation, jnp.ones((), bool))
    if count <= UNROLLED_FORMATIONS:
        decisions = []
        for k in range(count):
            carry, decision = decide(carry, (gaps[k], available[k]))
            decisions.append(decision)
        fire, overshoot = (tuple(parts) for parts in zip(*decisions, strict=True))
        bonds = zip(*(_candidate_bonds(uniforms[:, k], motion, species, p, pieces)
                      for k in range(placeable)), strict=True)
        fired = sum(f.astype(clock.event_count.dtype) for f in fire)
    else:
        carry, (fire, overshoot) = jax.lax.scan(decide, carry, (gaps, available))
        bonds = _candidate_bonds(uniforms[:, :placeable], motion, species, p, pieces)
        fired = jnp.sum(fire, dtype=clock.event_count.dtype)
    anchor_x, anchor_y, threshold = bonds
    events = FormationEvents(fire, anchor_x, anchor_y, threshold, overshoot[:placeable])
    new_clock = dataclasses.replace(clock, hazard=carry[0], hazard_compensation=carry[1],
                                    event_count=clock.event_count + fired)
    return new_clock, events


def _place(bonds, assigned, anchor_x, anchor_y, threshold):
    """`bonds` with new vertical bonds written into the slots where `assigned` is true
    (per-slot wall anchors in µm and thresholds already chosen): no extension, no hazard, age
    0, no tether."""
    tether_length = bonds.tether_length_um
    if tether_length is not None:  # a new bond starts without a tether
        tether_length = jnp.where(assigned, 0.0, tether_length)
    return dataclasses.replace(
        bonds,
        wall_anchor_x=jnp.where(assigned, anchor_x, bonds.wall_anchor_x),
        wall_anchor_y=jnp.where(assigned, anchor_y, bonds.wall_anchor_y),
        extension_x=jnp.where(assigned, 0.0, bonds.extension_x),
        extension_y=jnp.where(assigned, 0.0, bonds.extension_y),
        hazard=jnp.where(assigned, 0.0, bonds.hazard),
        hazard_compensation=jnp.where(assigned, 0.0, bonds.hazard_compensation),
        threshold=jnp.where(assigned, threshold, bonds.threshold),
        age_steps=jnp.where(assigned, 0, bonds.age_steps),
        active=bonds.active | assigned,
        tether_length_um=tether_length,
    )
