"""The pure time step, composed from the scene's effects (layer 4).

`make_step(static)` returns `step(state, parameters, hydrodynamic_velocity) -> state` for one
cell; `jaxad.simulate` scans and vmaps it. Only the terms the scene enables are traced: with no
integrin in the scene no integrin array exists, without "repulsion" no repulsion term is
computed, and so on (MJX-style static switches; tests/test_scene_effects.py checks the jaxpr).

One step of length dt, in phases (each under a `jax.named_scope` of its name, so that profiles
attribute kernels to them: benchmarks/step_profile.py):
1. `_mechanics`: forces and 6×6 stiffness of the current bonds (each species with its own
   force-law stiffness, weighted by the kinetics mode), repulsion and gravity, and the
   sphere–wall resistance at the current gap, as a `Mechanics`;
2. `_move`: the displacement Δq = (Δx, Δy, Δz, Δθ) from the integrator
   (`jaxad.integrators`), the gap moved by the integrator's `moved_gap` (in ln ε for the
   implicit steps, guarded for the explicit one), the compensated distance and the contact
   point's speed for the on rate's slip factor, as a `Motion`;
3. `_break_bonds`, per species: the wall anchors shifted by −Δx, −Δy and the sphere anchors
   turned by Δθ; each bond adds k_r(F) dt, F its tension in phase 1, to its compensated hazard
   and breaks when the hazard passes its Exp(1) threshold (docs/design/algorithms.md, item 2),
   as a `Breakage`;
4. `jaxad.formation_phase.form_bonds`, per species: formation at the new gap into free slots,
   as a `jaxad.formation_phase.Formation`;
5. reducers: window velocity, pause, histogram, bond counts, lifetimes.

The phases pass the species' `BondArrays` and small records (`Mechanics`, `Motion`,
`Breakage`, `Formation`); the kinetics mode (`jaxad.kinetics_modes`) and the integrator are
strategy objects the phases ask. Each phase that can raise an error bit returns its own bits
(`Motion.flags`, `Formation.flags`) and `step` combines them with the state's: the bitmask
`CellState.flags` records what must never be silent (jax-md's overflow idiom);
`CellState.first_nonfinite_step` records when a cell first went NaN or infinite
(docs/design/stability.md).
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp

from .formation_phase import (  # noqa: F401  (FLAG_FORMATION_DELAYED: re-exported, a flag bit)
    FLAG_EVENTS_EXHAUSTED,
    FLAG_FORMATION_DELAYED,
    capacity_flag,
    form_bonds,
)
from .integrators import INTEGRATORS, balance_gap
from .kinetics_modes import kinetics_for
from .numerics import kahan_add, named_phase, safe_sqrt
from .pauses import pause_indicator, window_velocity_um_per_s
from .physics import forces, hydrodynamics, kinetics
from .state import BondArrays

FLAG_NONFINITE = 1 << 6
"""The displacement was NaN or infinite (the cell was frozen for that step), or the state
became so; `CellState.first_nonfinite_step` says when first. The cell's results are invalid."""
FLAG_GAP_GUARD = 1 << 7
"""The step's change of the tip gap was limited: explicit Euler would have closed more than
`GAP_GUARD_FRACTION` of it (dt beyond explicit stability), or the implicit step's change of
ln ε exceeded `MAX_LOG_GAP_CHANGE` (never seen in valid scenes, docs/design/stability.md)."""

INFORMATIONAL_FLAGS = FLAG_FORMATION_DELAYED
"""The flag bits that mark no error: a cell with only these set ran as the model says and its
results are valid. `FLAG_FORMATION_DELAYED` shifts one formation by one dt and loses no event
(docs/design/stability.md, "Runtime guards")."""


def error_flags(flags):
    """The bits of `flags` (an int array of `CellState.flags`) that say something went wrong:
    all but `INFORMATIONAL_FLAGS`."""
    return flags & ~INFORMATIONAL_FLAGS


MAX_HAZARD_INCREMENT = 1e6
"""Cap on k_r dt in one step: enough to break any bond, finite so that no Inf or NaN appears."""

MAX_BELL_EXPONENT = 80.0
"""Cap on γ|F|/kT, below float32's exp overflow at 88."""

HISTOGRAM_UPPER_RATIO = 1.25
"""Upper edge of the window-velocity histogram in units of V_H (lower edge 0)."""


def undersized_flags(static):
    """The flag bits (int) that say the static sizes of `static` (a `StaticConfig`) were too
    small (capacity or pre-drawn events): the host repeats the chunk with larger ones
    (`jaxad.simulate`)."""
    bits = FLAG_EVENTS_EXHAUSTED
    for name in static.species_names:
        bits |= capacity_flag(name)
    return bits


def _turn(vectors, rotation):
    """x, y change of vectors p (component tuple) turned by the small rotation vector θ (3,):
    Rodrigues' formula to second order, θ × p + ½ θ × (θ × p). The height follows from
    |p| = a_tip, which restores the length exactly (`jaxad.physics.forces.anchor_height`)."""
    theta = (rotation[0], rotation[1], rotation[2])
    first = forces.cross(theta, vectors)
    second = forces.cross(theta, first)
    return first[0] + 0.5 * second[0], first[1] + 0.5 * second[1]


class SpeciesForces(eqx.Module):
    """One species' bonds at the step's start: the sphere anchors p (component tuple of (C,)
    arrays, µm from the centre) and each bond's own tension (C,) in pN (0 in empty slots),
    under which it breaks."""

    anchors: tuple
    tension: jax.Array


class Mechanics(eqx.Module):
    """The sphere's mechanics at the step's start: the sphere–wall `resistance` (6, 6), the
    `load` (6,) of shear, bonds, gravity and repulsion (pN, pN·µm), its `stiffness` ∂F/∂q
    (6, 6), and per species name its `SpeciesForces`."""

    resistance: jax.Array
    load: jax.Array
    stiffness: jax.Array
    species: dict


class Motion(eqx.Module):
    """The sphere's move in one step: `shift` (Δx, Δy) and `rotation` Δθ (3,) in µm and rad,
    the new tip gap (µm), the contact point's speed over the wall (µm/s), which sets the on
    rate's slip factor, the new compensated distance (`distance_um`, `distance_compensation`,
    µm), and the move's flag bits (`FLAG_NONFINITE`, `FLAG_GAP_GUARD`)."""

    shift: jax.Array
    rotation: jax.Array
    new_gap: jax.Array
    slip_speed_um_per_s: jax.Array
    distance_um: jax.Array
    distance_compensation: jax.Array
    flags: jax.Array


class Breakage(eqx.Module):
    """One species after breakage, before formation: its `bonds` (`BondArrays`) moved with the
    sphere, with their hazards, ages and tethers advanced and the broken ones inactive;
    `broken` (C,), which slots broke; `broken_lifetime_s`, the summed age (s) of the broken
    bonds."""

    bonds: BondArrays
    broken: jax.Array
    broken_lifetime_s: jax.Array


@named_phase
def _mechanics(static, kinetics_mode, state, p):
    """The `Mechanics` at the current gap: bond springs with each species' force-law stiffness
    (as the kinetics mode weights them, `AbstractKinetics.bond_forces`), gravity and repulsion
    as enabled."""
    dtype = state.tip_gap_um.dtype
    gap = state.tip_gap_um
    resistance, shear_load = hydrodynamics.sphere_wall_resistance(
        p.smooth_gap_um(gap), p.radius_um, p.viscosity, p.shear_rate_per_s)
    load = shear_load.astype(dtype)
    stiffness = jnp.zeros((6, 6), dtype)
    species = {}
    for name in static.species_names:
        bonds = state.bonds[name]
        geometry = forces.bond_geometry(
            bonds.wall_anchor_x, bonds.wall_anchor_y, bonds.extension_x, bonds.extension_y,
            gap, p.tip_radius_um,
        )
        rest_length = p.rest_length_um
        if bonds.tether_length_um is not None:  # an extruded tether lengthens the bond
            rest_length = rest_length + bonds.tether_length_um
        bond_load, bond_stiffness, tension = kinetics_mode.bond_forces(
            bonds, geometry, p.species[name].bond_spring_constant, rest_length)
        load = load + bond_load
        stiffness = stiffness + bond_stiffness
        species[name] = SpeciesForces(geometry.anchor, tension)
    if static.has("gravity"):
        load = load.at[2].add(-p.weight_pn)
    if static.has("repulsion"):
        load = load.at[2].add(
            forces.repulsion_force(gap, p.repulsion_force_scale_pn_um, p.repulsion_decay_per_um))
        stiffness = stiffness.at[2, 2].add(
            forces.repulsion_stiffness(gap, p.repulsion_force_scale_pn_um,
                                       p.repulsion_decay_per_um))
    return Mechanics(resistance, load, stiffness, species)


@named_phase
def _move(static, integrator, state, p, mechanics):
    """The integrator's displacement under `mechanics`, guarded (non-finite frozen; the gap
    moved by the integrator's `moved_gap`), as a `Motion` with its flag bits."""
    gap = state.tip_gap_um
    dt = static.dt_s
    displacement = integrator.displacement(mechanics.resistance, mechanics.stiffness,
                                           mechanics.load, dt)
    finite = jnp.all(jnp.isfinite(displacement))
    displacement = jnp.where(finite, displacement, 0.0)
    new_gap, guarded = integrator.moved_gap(gap, displacement[2],
                                            _gap_floor(static, state, p, mechanics.load))
    flags = jnp.where(finite, 0, FLAG_NONFINITE) | jnp.where(guarded, FLAG_GAP_GUARD, 0)
    shift, rotation = displacement[:2], displacement[3:]
    distance, compensation = kahan_add(state.distance_um, state.distance_compensation, shift[0])
    contact_velocity = shift + p.radius_um * jnp.stack([-rotation[1], rotation[0]])
    slip_speed = safe_sqrt(jnp.sum(contact_velocity**2)) / dt  # finite derivative at rest
    return Motion(shift, rotation, new_gap, slip_speed, distance, compensation, flags)


@named_phase
def _break_bonds(static, kinetics_mode, bonds, bond_forces, motion, species, p):
    """Move one species' `bonds` with the sphere, then break them by integrated hazard; a
    `Breakage`.

    The sphere anchor moves by Δxy + Δθ × p relative to the wall, the wall anchor by −Δxy
    relative to the centre. Each active bond adds k_r(F) dt (Bell, at its tension F of this
    step's start, `bond_forces`) to its compensated hazard and breaks when that passes its
    Exp(1) threshold (docs/design/algorithms.md, item 2). The kinetics mode says how much of
    the move and hazard each slot accrues (`AbstractKinetics.accrued`)."""
    dtype = motion.new_gap.dtype
    tension = bond_forces.tension
    turn_x, turn_y = _turn(bond_forces.anchors, motion.rotation)
    off_rate = kinetics.bell_off_rate(
        species.unstressed_off_rate_per_s, species.reactive_compliance_um, tension,
        p.thermal_energy, max_exponent=MAX_BELL_EXPONENT,
    )
    increment = jnp.minimum(off_rate * static.dt_s, MAX_HAZARD_INCREMENT)
    shift_x, shift_y, turn_x, turn_y, increment = kinetics_mode.accrued(
        bonds, (motion.shift[0], motion.shift[1], turn_x, turn_y, increment))
    increment = jnp.where(bonds.active, increment, 0.0)
    hazard, hazard_compensation = kahan_add(bonds.hazard, bonds.hazard_compensation, increment)
    broken = bonds.active & kinetics_mode.breaks(hazard, bonds.threshold)
    age = bonds.age_steps + 1
    # summed before any new bond reuses a just-freed slot in this step
    broken_lifetime_s = static.dt_s * jnp.sum(jnp.where(broken, age, 0)).astype(dtype)
    tether_length = bonds.tether_length_um
    if tether_length is not None:
        tether_length = forces.tether_extension(
            tether_length, tension, species.bond_spring_constant, p.tether_crossover_force_pn,
            p.tether_viscosity_pn_s_per_um, static.dt_s)
    # a free slot stays where its bond left it: moving it on would let its stale anchors drift
    # without bound, and their tangents with them (docs/results/gradients.md, "Gradient
    # validation": "A NaN this study found")
    carried = lambda value, change: jnp.where(bonds.active, value + change, value)  # noqa: E731
    moved = dataclasses.replace(
        bonds,
        wall_anchor_x=carried(bonds.wall_anchor_x, -shift_x),
        wall_anchor_y=carried(bonds.wall_anchor_y, -shift_y),
        extension_x=carried(bonds.extension_x, shift_x + turn_x),
        extension_y=carried(bonds.extension_y, shift_y + turn_y),
        hazard=hazard, hazard_compensation=hazard_compensation, age_steps=age,
        active=bonds.active & ~broken, tether_length_um=tether_length,
    )
    return Breakage(moved, broken, broken_lifetime_s)


@named_phase
def _species_reducers(reducer, breakage, formation):
    """One species' chunk sums after this step's `Breakage` and `Formation`
    (`jaxad.state.SpeciesReducers`)."""
    count = jnp.sum(formation.bonds.active).astype(jnp.int32)
    return type(reducer)(
        bond_steps=reducer.bond_steps + count,
        max_bonds=jnp.maximum(reducer.max_bonds, count),
        formations=reducer.formations + formation.formed,
        breakages=reducer.breakages + jnp.sum(breakage.broken).astype(jnp.int32),
        lifetime_sum_s=reducer.lifetime_sum_s + breakage.broken_lifetime_s,
        overflowed_formations=reducer.overflowed_formations + formation.overflowed,
    )


@named_phase
def _motion_reducers(static, reducers, shift_x, hydrodynamic_velocity, pause_threshold_um_per_s,
                     species_reducers):
    """Pause windows and the window-velocity histogram after this step's move `shift_x` (µm):
    a window closed slower than `pause_threshold_um_per_s` (µm/s) is paused."""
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
    paused = closed & pause_indicator(window_velocity, pause_threshold_um_per_s)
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


def make_step(static):
    """Compose the step for `static` (a `jaxad.scene.StaticConfig`); module docstring.

    Returns `step(state, parameters, hydrodynamic_velocity) -> state`: a `CellState`, its
    `Parameters` and V_H (µm/s) to the next `CellState`. The integrator is the scene's
    (`static.integrator`, `jaxad.integrators.INTEGRATORS`); the kinetics mode is
    `kinetics_for(static, parameters)`: its kind is compiled, its temperature is a runtime
    leaf of `parameters`, as is the pause threshold, so changing either compiles nothing."""
    integrator = INTEGRATORS[static.integrator]

    def step(state, parameters, hydrodynamic_velocity):
        p = parameters
        kinetics_mode = kinetics_for(static, p)
        mechanics = _mechanics(static, kinetics_mode, state, p)
        motion = _move(static, integrator, state, p, mechanics)
        flags = state.flags | motion.flags
        bonds, clocks, species_reducers = {}, {}, {}
        for name in static.species_names:
            species = p.species[name]
            breakage = _break_bonds(static, kinetics_mode, state.bonds[name],
                                    mechanics.species[name], motion, species, p)
            formation = form_bonds(static, kinetics_mode, name, state.formation[name],
                                   breakage.bonds, motion, species, p)
            bonds[name], clocks[name] = formation.bonds, formation.clock
            flags = flags | formation.flags
            species_reducers[name] = _species_reducers(state.reducers.species[name], breakage,
                                                       formation)
        finite = state_is_finite(motion.new_gap, motion.distance_um, bonds) & (
            (flags & FLAG_NONFINITE) == 0)
        return type(state)(
            step_index=state.step_index + 1,
            tip_gap_um=motion.new_gap,
            distance_um=motion.distance_um,
            distance_compensation=motion.distance_compensation,
            bonds=bonds,
            formation=clocks,
            flags=flags | jnp.where(finite, 0, FLAG_NONFINITE),
            first_nonfinite_step=first_nonfinite_step(state, finite),
            reducers=_motion_reducers(static, state.reducers, motion.shift[0],
                                      hydrodynamic_velocity, p.pause_threshold_um_per_s,
                                      species_reducers),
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


@named_phase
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
