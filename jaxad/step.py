"""The pure time step, composed from the scene's effects (layer 4).

`make_step(static)` returns `step(state, parameters, hydrodynamic_velocity) -> state` for one
cell; `jaxad.simulate` scans and vmaps it. Only the terms the scene enables are traced: with no
integrin in the scene no integrin array exists, without "repulsion" no repulsion term is
computed, and so on (MJX-style static switches; tests/test_scene_effects.py checks the jaxpr).

One step of length dt, in order:
1. forces and 6×6 stiffness of the current bonds (each species with its own force-law
   stiffness), repulsion and gravity, and the sphere–wall resistance at the current gap
   (`_mechanics`);
2. the displacement Δq = (Δx, Δy, Δz, Δθ) from the integrator (`jaxad.integrators`:
   `Explicit`, `Implicit` or `Pade`);
3. the move: the gap (`moved_gap` of the integrator: in ln ε for the implicit step, guarded
   for the explicit one), the compensated distance, the wall anchors
   shifted by −Δx, −Δy and the sphere anchors turned by Δθ, and the on rate's slip factor from
   the contact point's velocity ("slip_on_rate"; `_move`);
4. breakage: each bond adds k_r(F) dt, F its tension in step 1, to its compensated hazard and
   breaks when the hazard passes its Exp(1) threshold (docs/design/algorithms.md, item 2;
   `_break_bonds`);
5. formation at the new gap: the species' formation rate (`_formation_rate`: the free molecules
   of the contact disk under the scene's depletion rule, the on-rate convention and the slip
   factor) is added to its formation hazard; each time that passes the next event's Exp(1)
   gap, a vertical bond forms at a sampled separation and angle in the first free slot
   (cumulative rank, never a sort; `_form_bonds`);
6. reducers: window velocity, pause, histogram, bond counts, lifetimes.

The error bitmask `state.flags` records what must never be silent (jax-md's overflow idiom);
`state.first_nonfinite_step` records when a cell first went NaN or infinite
(docs/design/stability.md).
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp

from .integrators import INTEGRATORS, balance_gap
from .kinetics_modes import kinetics_for
from .numerics import (
    kahan_add,
    materialized,
    running_count,
    safe_sqrt,
)
from .pauses import pause_indicator, window_velocity_um_per_s
from .physics import forces, formation, hydrodynamics, kinetics
from .state import SPECIES

FLAG_FORMATION_DELAYED = 1 << 4
"""More formation events were due in one step than `max_formations_per_step`; the surplus
formed in the next step (no event is lost: its hazard carries over). A shift of one dt, the
scheme's own time resolution; informational. `jaxad.simulate` sizes the limit so that this is
rare (per-step Poisson tail below 1e-6)."""
FLAG_EVENTS_EXHAUSTED = 1 << 5
"""A chunk used all `events_per_chunk` pre-drawn events; formation paused. The host repeats the
chunk with more."""
FLAG_NONFINITE = 1 << 6
"""The displacement was NaN or infinite (the cell was frozen for that step), or the state
became so; `CellState.first_nonfinite_step` says when first. The cell's results are invalid."""
FLAG_GAP_GUARD = 1 << 7
"""The step's change of the tip gap was limited: explicit Euler would have closed more than
`GAP_GUARD_FRACTION` of it (dt beyond explicit stability), or the implicit step's change of
ln ε exceeded `MAX_LOG_GAP_CHANGE` (never seen in valid scenes, docs/design/stability.md)."""

MAX_HAZARD_INCREMENT = 1e6
"""Cap on k_r dt in one step: enough to break any bond, finite so that no Inf or NaN appears."""

MAX_BELL_EXPONENT = 80.0
"""Cap on γ|F|/kT, below float32's exp overflow at 88."""

UNROLLED_FORMATIONS = 4
"""Up to this many formation decisions per step are unrolled; more run in a `lax.scan`."""

HISTOGRAM_UPPER_RATIO = 1.25
"""Upper edge of the window-velocity histogram in units of V_H (lower edge 0)."""


def _phase(function):
    """Run `function` under a `jax.named_scope` of its name, so that profiles attribute the
    compiled step's kernels to its phases (benchmarks/step_profile.py); no effect on the
    computation."""
    @functools.wraps(function)
    def scoped(*arguments, **keywords):
        with jax.named_scope(function.__name__.lstrip("_")):
            return function(*arguments, **keywords)
    return scoped


def capacity_flag(species_name):
    """Bit set when a formation of `species_name` found no free slot (counted, not dropped)."""
    return 1 << SPECIES.index(species_name)


def undersized_flags(static):
    """Flags that say the static sizes were too small (capacity or pre-drawn events): the host
    repeats the chunk with larger ones (`jaxad.simulate`)."""
    bits = FLAG_EVENTS_EXHAUSTED
    for name in static.species_names:
        bits |= capacity_flag(name)
    return bits


def exponential_from_uniform(uniform):
    """Exp(1) variate −log(1 − u) for u uniform on [0, 1) (at most 16.6 in float32)."""
    return -jnp.log1p(-uniform)


def _turn(vectors, rotation):
    """x, y change of vectors p (component tuple) turned by the small rotation vector θ (3,):
    Rodrigues' formula to second order, θ × p + ½ θ × (θ × p). The height follows from
    |p| = a_tip, which restores the length exactly (`jaxad.physics.forces.anchor_height`)."""
    theta = (rotation[0], rotation[1], rotation[2])
    first = forces.cross(theta, vectors)
    second = forces.cross(theta, first)
    return first[0] + 0.5 * second[0], first[1] + 0.5 * second[1]


class Motion(eqx.Module):
    """The sphere's move in one step: `shift` (Δx, Δy) and `rotation` Δθ (3,) in µm and rad,
    the new tip gap (µm), and the contact point's speed over the wall (µm/s), which sets the
    on rate's slip factor (`_slip_factors`)."""

    shift: jax.Array
    rotation: jax.Array
    new_gap: jax.Array
    slip_speed_um_per_s: jax.Array


@_phase
def _mechanics(static, kinetics_rule, state, p):
    """Resistance (6, 6), load (6,), stiffness (6, 6) and, per species, (anchors, tensions) at
    the current gap: bond springs with each species' force-law stiffness (times each slot's
    weight under smoothed kinetics), gravity and repulsion as enabled."""
    dtype = state.tip_gap_um.dtype
    gap = state.tip_gap_um
    resistance, shear_load = hydrodynamics.sphere_wall_resistance(
        p.smooth_gap_um(gap), p.radius_um, p.viscosity, p.shear_rate_per_s)
    load = shear_load.astype(dtype)
    stiffness = jnp.zeros((6, 6), dtype)
    geometry = {}
    for name in static.species_names:
        bonds = state.bonds[name]
        bond_geometry = forces.bond_geometry(
            bonds.wall_anchor_x, bonds.wall_anchor_y, bonds.extension_x, bonds.extension_y,
            gap, p.tip_radius_um,
        )
        spring_constant = p.species[name].bond_spring_constant
        rest_length = p.rest_length_um
        if bonds.tether_length_um is not None:  # an extruded tether lengthens the bond
            rest_length = rest_length + bonds.tether_length_um
        weight = kinetics_rule.slot_weight(bonds)
        if weight is not None:
            spring_constant = spring_constant * weight
        bond_load, bond_stiffness, tension = forces.bond_load_and_stiffness(
            bond_geometry, bonds.active, spring_constant, rest_length
        )
        if weight is not None:  # the bond breaks under its own tension, not its weighted one
            tension = jnp.where(bonds.active, forces.bond_tension(
                bond_geometry.length, p.species[name].bond_spring_constant, rest_length),
                0.0)
        load = load + bond_load
        stiffness = stiffness + bond_stiffness
        geometry[name] = (bond_geometry.anchor, tension)
    if static.has("gravity"):
        load = load.at[2].add(-p.weight_pn)
    if static.has("repulsion"):
        load = load.at[2].add(
            forces.repulsion_force(gap, p.repulsion_force_scale_pn_um, p.repulsion_decay_per_um))
        stiffness = stiffness.at[2, 2].add(
            forces.repulsion_stiffness(gap, p.repulsion_force_scale_pn_um,
                                       p.repulsion_decay_per_um))
    return resistance, load, stiffness, geometry


@_phase
def _move(static, integrator, state, p, resistance, load, stiffness):
    """The integrator's displacement, guarded (non-finite frozen; the gap moved by the
    integrator's `moved_gap`), as a `Motion`, with the new compensated distance and flags."""
    gap = state.tip_gap_um
    dt = static.dt_s
    displacement = integrator.displacement(resistance, stiffness, load, dt)
    finite = jnp.all(jnp.isfinite(displacement))
    displacement = jnp.where(finite, displacement, 0.0)
    flags = state.flags | jnp.where(finite, 0, FLAG_NONFINITE)
    new_gap, guarded = integrator.moved_gap(gap, displacement[2], _gap_floor(static, state, p,
                                                                              load))
    flags = flags | jnp.where(guarded, FLAG_GAP_GUARD, 0)
    shift, rotation = displacement[:2], displacement[3:]
    distance = kahan_add(state.distance_um, state.distance_compensation, shift[0])
    contact_velocity = shift + p.radius_um * jnp.stack([-rotation[1], rotation[0]])
    slip_speed = safe_sqrt(jnp.sum(contact_velocity**2)) / dt  # finite derivative at rest
    return Motion(shift, rotation, new_gap, slip_speed), distance, flags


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


class Breakage(eqx.Module):
    """One species' bonds after breakage, before formation: the moved slots as a tuple in
    `_place`'s order, which slots broke, the summed age (s) of the broken bonds, the slots'
    formation progress (smoothed kinetics; None in the exact mode) and their tether lengths
    (µm; None without "tether_extraction")."""

    values: tuple
    broken: jax.Array
    broken_lifetime_s: jax.Array
    progress: jax.Array | None = None
    tether_length_um: jax.Array | None = None


@_phase
def _break_bonds(static, kinetics_rule, bonds, anchors, tension, motion, species, p):
    """Move one species' anchors with the sphere, then break bonds by integrated hazard.

    The sphere anchor moves by Δxy + Δθ × p relative to the wall, the wall anchor by −Δxy
    relative to the centre. Each active bond adds k_r(F) dt (Bell, at its tension F of this
    step's start) to its compensated hazard and breaks when that passes its Exp(1) threshold
    (docs/design/algorithms.md, item 2)."""
    dtype = motion.new_gap.dtype
    turn_x, turn_y = _turn(anchors, motion.rotation)
    shift = motion.shift
    formed = kinetics_rule.formation_weight(bonds)
    if formed is not None:  # smoothed: the stretch (and below, the hazard) accrue as it forms
        shift = (formed * shift[0], formed * shift[1])
        turn_x, turn_y = formed * turn_x, formed * turn_y
    extension = (bonds.extension_x + shift[0] + turn_x, bonds.extension_y + shift[1] + turn_y)
    wall_anchor = (bonds.wall_anchor_x - shift[0], bonds.wall_anchor_y - shift[1])
    off_rate = kinetics.bell_off_rate(
        species.unstressed_off_rate_per_s, species.reactive_compliance_um, tension,
        p.thermal_energy, max_exponent=MAX_BELL_EXPONENT,
    )
    increment = jnp.minimum(off_rate * static.dt_s, MAX_HAZARD_INCREMENT)
    if formed is not None:
        increment = formed * increment
    increment = jnp.where(bonds.active, increment, 0.0)
    hazard, hazard_compensation = kahan_add(bonds.hazard, bonds.hazard_compensation, increment)
    broken = bonds.active & kinetics_rule.breaks(hazard, bonds.threshold)
    active = bonds.active & ~broken
    age = bonds.age_steps + 1
    # summed before any new bond reuses a just-freed slot in this step
    broken_lifetime_s = static.dt_s * jnp.sum(jnp.where(broken, age, 0)).astype(dtype)
    values = (*wall_anchor, *extension, hazard, hazard_compensation, bonds.threshold, age,
              active)
    tether_length = bonds.tether_length_um
    if tether_length is not None:
        tether_length = forces.tether_extension(
            tether_length, tension, species.bond_spring_constant, p.tether_crossover_force_pn,
            p.tether_viscosity_pn_s_per_um, static.dt_s)
    return Breakage(values, broken, broken_lifetime_s, bonds.formation_progress, tether_length)


@_phase
def _formation_rate(static, name, values, motion, species, pieces, p):
    """Bonds of one species formed per second at the new gap (`jaxad.physics.formation`): the
    free molecules of the contact disk times the disk-averaged on rate, with the scene's
    depletion rule and on-rate convention and the slip factor."""
    side = dict(static.species)[name]
    tip_radius = p.tip_radius_um
    wall_x, wall_y, extension_x, extension_y, *_, active = values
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
        holding = jnp.sum(active)
    else:
        holding = formation.bonds_in_contact_disk(wall_x, wall_y, active, disk_radius_squared)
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
        held = formation.bonds_in_contact_disk(wall_x + extension_x, wall_y + extension_y,
                                               active, disk_radius_squared)
        excess = species.excess_density_per_um2(side) * area
        rate = rate * jnp.maximum(excess - held, 0.0) / jnp.maximum(excess, 1e-30)
    return rate


@_phase
def _form_bonds(static, kinetics_rule, name, clock, breakage, motion, species, p, flags):
    """Form one species' bonds: the formation hazard integrates the rate; each time it passes
    the next pre-drawn event's Exp(1) gap, a vertical bond forms at a sampled separation and
    angle in the first free slot (cumulative rank, never a sort). Returns the new slot values,
    the slots' (formation progress, tether length) (each None where the scene has no such
    state), the new clock, formations that found a slot and those that did not, and the
    flags.

    The events are decided per cell first (`_formation_events`: a few scalars per possible
    formation), then written into the slots in one pass: the k-th formation goes to the free
    slot of rank k. Each slot array is read and written once per step, however many formations
    the step allows (docs/results/performance.md)."""
    dtype = motion.new_gap.dtype
    # the on rate's Gaussian pieces at the new gap, shared by rate and sampler
    pieces = materialized(formation.gaussian_pieces(
        motion.new_gap, species.reactive_compliance_um, p.spring_constant, p.rest_length_um,
        p.thermal_energy,
    ))
    rate = _formation_rate(static, name, breakage.values, motion, species, pieces, p)
    clock_hazard, clock_compensation = kahan_add(
        clock.hazard, clock.hazard_compensation, rate * static.dt_s)
    free = ~breakage.values[-1]
    progress = breakage.progress
    if progress is not None:
        progress = kinetics_rule.advance_progress(progress, ~free, rate * static.dt_s)
    (clock_hazard, clock_compensation, event_count), events = _formation_events(
        static, kinetics_rule, clock, (clock_hazard, clock_compensation), motion, species, p,
        pieces, free.shape[0])
    fired = (event_count - clock.event_count).astype(jnp.int32)  # the fired events: a prefix
    free_slots = jnp.sum(free, dtype=jnp.int32)
    formed = jnp.minimum(fired, free_slots)
    overflowed = fired - formed
    rank = running_count(free) - 1
    assigned = free & (rank < fired)
    values = _place(breakage.values, assigned, _by_rank(events.anchor_x, rank),
                    _by_rank(events.anchor_y, rank), _by_rank(events.threshold, rank).astype(dtype))
    if progress is not None:
        progress = kinetics_rule.place_progress(progress, assigned,
                                                _by_rank(events.overshoot, rank))
    tether_length = breakage.tether_length_um
    if tether_length is not None:  # a new bond starts without a tether
        tether_length = jnp.where(assigned, 0.0, tether_length)
    supply = clock.events.shape[0]
    index = event_count - clock.events_start
    flags = flags | jnp.where(index >= supply, FLAG_EVENTS_EXHAUSTED, 0)
    next_gap = exponential_from_uniform(clock.events[jnp.minimum(index, supply - 1), 0])
    delayed = (index < supply) & kinetics_rule.fires(clock_hazard, next_gap)
    flags = flags | jnp.where(delayed, FLAG_FORMATION_DELAYED, 0)
    flags = flags | jnp.where(overflowed > 0, capacity_flag(name), 0)
    new_clock = type(clock)(
        hazard=clock_hazard, hazard_compensation=clock_compensation,
        event_count=event_count, events_start=clock.events_start, events=clock.events,
    )
    return values, (progress, tether_length), new_clock, formed, overflowed, flags


SELECTED_BY_RANK_UP_TO = 64
"""Up to this many placeable formations per step, `_by_rank` selects; beyond, it gathers.
Measured on this 2-core CPU (64 cells, 64 slots, CPU time per 500 steps): the gather costs
about 0.6 s whatever the count, the chain of selects 0.15 s + 3 ms per formation (0.25 s at
32, 0.36 s at 64), so the chain wins up to about 128; 64 keeps compile times short."""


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


@_phase
def _formation_events(static, kinetics_rule, clock, clock_state, motion, species, p, pieces,
                      slots):
    """Decide the step's formations (per-cell work only). The k-th possible formation uses
    the pre-drawn event `event_count + k` (fired events are consecutive); it fires if the
    formation clock has passed its Exp(1) gap, which is then subtracted (Kahan, in order).
    Returns the final (clock hazard, compensation, event count) and the `FormationEvents`;
    `slots` is the species' capacity.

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
        fire = firing & is_available & kinetics_rule.fires(clock_hazard, gap_to_event)
        clock_hazard, clock_compensation = kahan_add(
            clock_hazard, clock_compensation, jnp.where(fire, -gap_to_event, 0.0))
        return (clock_hazard, clock_compensation, fire), (fire, clock_hazard)

    carry = (*clock_state, jnp.ones((), bool))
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
    return (*carry[:2], clock.event_count + fired), events


@_phase
def _species_reducers(reducer, active, breakage, formed, overflowed):
    """One species' chunk sums after this step (`jaxad.state.SpeciesReducers`)."""
    count = jnp.sum(active).astype(jnp.int32)
    return type(reducer)(
        bond_steps=reducer.bond_steps + count,
        max_bonds=jnp.maximum(reducer.max_bonds, count),
        formations=reducer.formations + formed,
        breakages=reducer.breakages + jnp.sum(breakage.broken).astype(jnp.int32),
        lifetime_sum_s=reducer.lifetime_sum_s + breakage.broken_lifetime_s,
        overflowed_formations=reducer.overflowed_formations + overflowed,
    )


@_phase
def _motion_reducers(static, reducers, shift_x, hydrodynamic_velocity, species_reducers):
    """Pause windows and the window-velocity histogram after this step's move `shift_x` (µm)."""
    window_steps, bins = static.pause_window_steps, static.histogram_bins
    window_distance = reducers.window_distance_um + shift_x
    window_count = reducers.window_steps + 1
    closed = window_count >= window_steps
    window_velocity = window_velocity_um_per_s(window_distance, window_steps * static.dt_s)
    ratio = window_velocity / hydrodynamic_velocity
    bin_index = jnp.clip(jnp.floor(ratio / HISTOGRAM_UPPER_RATIO * bins), 0, bins - 1)
    histogram = reducers.velocity_histogram + jnp.where(
        closed & (jnp.arange(bins) == bin_index.astype(jnp.int32)), 1, 0
    ).astype(reducers.velocity_histogram.dtype)
    paused = closed & pause_indicator(window_velocity, static.pause_threshold_um_per_s)
    return type(reducers)(
        window_distance_um=jnp.where(closed, 0.0, window_distance),
        window_steps=jnp.where(closed, 0, window_count),
        windows=reducers.windows + closed,
        paused_windows=reducers.paused_windows + paused,
        pauses=reducers.pauses + (paused & ~reducers.last_window_paused),
        last_window_paused=jnp.where(closed, paused, reducers.last_window_paused),
        velocity_histogram=histogram,
        species=species_reducers,
    )


def make_step(static, kinetics_strategy=None):
    """Compose the step for `static` (a `jaxad.scene.StaticConfig`); module docstring.

    `kinetics_strategy`: `ExactKinetics()` or `SmoothedKinetics(temperature)`; by default the
    scene's choice (`kinetics_for`)."""
    integrator = INTEGRATORS[static.integrator]
    kinetics_rule = kinetics_for(static) if kinetics_strategy is None else kinetics_strategy

    def step(state, parameters, hydrodynamic_velocity):
        p = parameters
        resistance, load, stiffness, geometry = _mechanics(static, kinetics_rule, state, p)
        motion, (distance, distance_compensation), flags = _move(
            static, integrator, state, p, resistance, load, stiffness)
        new_bonds, new_clocks, species_reducers = {}, {}, {}
        for name in static.species_names:
            bonds, species = state.bonds[name], p.species[name]
            breakage = _break_bonds(static, kinetics_rule, bonds, *geometry[name], motion,
                                    species, p)
            values, (progress, tether_length), new_clocks[name], formed, overflowed, flags = \
                _form_bonds(static, kinetics_rule, name, state.formation[name], breakage,
                            motion, species, p, flags)
            wall_x, wall_y, extension_x, extension_y, hazard, hazard_compensation, threshold, \
                age, active = values
            new_bonds[name] = type(bonds)(
                active=active, wall_anchor_x=wall_x, wall_anchor_y=wall_y,
                extension_x=extension_x, extension_y=extension_y,
                hazard=hazard, hazard_compensation=hazard_compensation, threshold=threshold,
                age_steps=age, formation_progress=progress, tether_length_um=tether_length,
            )
            species_reducers[name] = _species_reducers(
                state.reducers.species[name], active, breakage, formed, overflowed)
        finite = state_is_finite(motion.new_gap, distance, new_bonds) & (
            (flags & FLAG_NONFINITE) == 0)
        return type(state)(
            step_index=state.step_index + 1,
            tip_gap_um=motion.new_gap,
            distance_um=distance,
            distance_compensation=distance_compensation,
            bonds=new_bonds,
            formation=new_clocks,
            flags=flags | jnp.where(finite, 0, FLAG_NONFINITE),
            first_nonfinite_step=first_nonfinite_step(state, finite),
            reducers=_motion_reducers(static, state.reducers, motion.shift[0],
                                      hydrodynamic_velocity, species_reducers),
        )

    return step


def _gap_floor(static, state, p, load):
    """The gap below which the repulsion would outweigh this step's downward load of bonds and
    gravity (`load` without the repulsion): no step may cross it. 0 without repulsion."""
    gap = state.tip_gap_um
    if not static.has("repulsion"):
        return jnp.zeros((), gap.dtype)
    repulsion = forces.repulsion_force(gap, p.repulsion_force_scale_pn_um,
                                       p.repulsion_decay_per_um)
    return balance_gap(gap, repulsion - load[2], p)


@_phase
def state_is_finite(tip_gap_um, distance_um, bonds):
    """Whether the continuous state of a cell is finite: gap, distance, and every slot's
    extension and hazard (one O(capacity) reduction per species and step, no host callback).

    The slot values are checked through their sum, which is NaN or infinite if any of them is
    (or if the sum overflowed, which at extensions of µm and hazards ≤ `MAX_HAZARD_INCREMENT`
    per step would itself be a fault worth flagging)."""
    parts = [jnp.isfinite(tip_gap_um + distance_um)]
    for arrays in bonds.values():
        parts.append(jnp.all(jnp.isfinite(
            arrays.extension_x + arrays.extension_y + arrays.hazard)))
    return jnp.all(jnp.stack(parts))


def first_nonfinite_step(state, finite):
    """The step index to record: `state.step_index` the first time `finite` is false (−1 kept
    until then; once set it never changes)."""
    recorded = state.first_nonfinite_step
    return jnp.where((recorded < 0) & ~finite, state.step_index, recorded)


def _place(values, assigned, anchor_x, anchor_y, threshold):
    """Write new vertical bonds into the slots where `assigned` is true (per-slot anchors and
    thresholds already chosen)."""
    wall_x, wall_y, extension_x, extension_y, hazard, compensation, thresholds, age, active = values
    return (
        jnp.where(assigned, anchor_x, wall_x),
        jnp.where(assigned, anchor_y, wall_y),
        jnp.where(assigned, 0.0, extension_x),
        jnp.where(assigned, 0.0, extension_y),
        jnp.where(assigned, 0.0, hazard),
        jnp.where(assigned, 0.0, compensation),
        jnp.where(assigned, threshold, thresholds),
        jnp.where(assigned, 0, age),
        active | assigned,
    )
