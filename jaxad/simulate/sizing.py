"""Sizing a run before it starts (`jaxad.simulate`, "Sizes"): the chunk length, formations per
step, pre-drawn events per chunk and bond slots per species, from host-side bounds on the
formation rate and the contact disk's molecules. A run that grows in place starts from
`sized_for_steps`; a run that cannot grow (`jaxad.differentiable`) takes `fixed_for_steps`, the
same sizes with headroom, to powers of two.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from scipy.stats import poisson

from ..physics import formation, hydrodynamics, kinetics
from ..scene import StaticConfig

CAPACITY_HEADROOM = 2.0
"""Initial bond slots per species, as a multiple of the molecules of a full contact disk."""

SLIP_SPEED_MARGIN = 1.5
"""Sizing assumes contact slip speeds up to this multiple of a free sphere's slip speed."""


def rate_bounds(static: StaticConfig, parameters) -> tuple[float, dict[str, float]]:
    """Host-side estimates for sizing: (fastest formation rate in 1/s, over species and cells;
    per species name, the molecules of the largest contact disk over cells).

    The rate is that of fresh contact at the equilibrium gap with the on-rate convention, times
    the slip factor at `SLIP_SPEED_MARGIN` × the free sphere's contact slip speed |U − aΩ|.
    The disk's molecules, ρ · 2π a_tip s_c at zero gap, bound the bonds that hold molecules of
    the disk at once; bonds whose wall anchors have left the disk can add to them, so this is an
    estimate, not a bound, and growth in place handles the rest.
    """
    rate, molecules = rate_bounds_batched(static, parameters)
    molecules = np.asarray(molecules, np.float64)
    largest = {name: float(molecules[..., index].max())
               for index, name in enumerate(static.species_names)}
    return float(jnp.max(rate)), largest


def _cell_rate_bounds(static, p):
    """`rate_bounds` of one cell (jitted and vmapped as `rate_bounds_batched`): the fastest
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


rate_bounds_batched = jax.jit(jax.vmap(_cell_rate_bounds, in_axes=(None, 0)), static_argnums=0)
"""`_cell_rate_bounds` over a batch of cells, jitted."""


EVEN_CHUNK_SHORTEST = 0.25
"""`even_chunk_steps` accepts an even chunk down to this fraction of the longest allowed."""


def even_chunk_steps(total_steps: int, chunk_steps: int, stride_steps: int = 0) -> int:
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
step time (docs/results/performance.md, "Dense, fast-binding cells"), with results
bit-identical at any supply. A run that needs more doubles its supply in place (one chunk
repeated, `jaxad.simulate`, "Overflow")."""


def sized_for_steps(static: StaticConfig, parameters, total_steps: int,
                    growable: bool = True) -> StaticConfig:
    """Choose chunk length, formations per step, event supply and capacity for a run.

    - chunk length: `even_chunk_steps`;
    - formations per step: the smallest k whose Poisson tail P(N > k) at the fastest rate is
      below 1e-6 per step;
    - events per chunk: 1.5 × the expected events + 6 standard deviations + 16, to a power of 2;
      with `growable` (a run that grows in place) at most `EVENTS_PER_CHUNK_START_CAP`;
    - capacity, per species: the scene's, or less where `CAPACITY_HEADROOM` × the molecules
      of the species' full contact disk (`rate_bounds`) + the formations per step is lower,
      at least 8; growth in place enlarges it. A sparse species does not pay for a dense one's
      slots (each slot costs the same work per step, docs/results/performance.md).
    """
    chunk = even_chunk_steps(total_steps, static.chunk_steps, static.trajectory_stride_steps)
    rate, molecules = rate_bounds(static, parameters)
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



FIXED_HEADROOM = 2.0
"""Default factor of `fixed_for_steps` on the capacity and the event supply."""


def fixed_for_steps(static: StaticConfig, parameters, total_steps: int,
                    headroom: float = FIXED_HEADROOM) -> StaticConfig:
    """Sizes for a run of `total_steps` that cannot grow in place (`jaxad.differentiable`).

    Arguments: `static` the scene's config; `parameters` (leaves with a leading batch axis) the
    cells to size for (the most demanding of them sets the sizes); `headroom` the factor on the
    sizes `sized_for_steps` chooses without the start cap on the event supply, so that
    parameters moved by a fit still fit.

    Returns: `static` with those sizes: the event supply and each species' capacity times
    `headroom` (a capacity never below `sized_for_steps`'), rounded up to a power of two."""
    sized = sized_for_steps(static, parameters, total_steps, growable=False)
    events = 1 << int(np.ceil(np.log2(headroom * sized.events_per_chunk)))
    return dataclasses.replace(sized, events_per_chunk=events).with_capacities(
        {name: 1 << (max(slots, int(np.ceil(headroom * slots))) - 1).bit_length()
         for name, slots in sized.capacities.items()})
