"""Property-based tests (hypothesis) over random valid scenes inside the stability envelope
(docs/design/stability.md; issue 9, item 2).

Every example runs 200 implicit steps (2 ms) of a two-species cell with one fixed static
configuration (so that one compiled program serves all examples) and random physical values
within the envelope. After every step:
- the whole state is finite;
- the tip gap is positive (the sphere never passes into the wall);
- every bond's length is bounded: λ + 50 F_s/σ + 5 nm, F_s the shear force on the held sphere
  and σ the species' force-law stiffness
  (a bond holding the sphere alone carries (a F_s + T_s)/|p_x| ≈ 15 F_s at its anchor
  |p_x| ≈ 0.45 µm behind the contact point, docs/design/model.md; 50 leaves room for anchors
  closer in);
- every formation that found no slot is counted and flagged (overflow is never silent), the
  bond count changes exactly by formations − breakages, and a chunk that runs out of pre-drawn
  events is flagged;
- the bonds dissipate, never inject, energy in the implicit step: D = −Δq·K_bonds·Δq ≥ 0, with
  K_bonds the bonds' 6×6 stiffness and Δq the step's displacement (pN·µm); and the step's
  total F·Δq = Δq·(R − dt K)Δq / dt ≥ 0 (the system matrix stays positive definite).

Overflow reruns are host-side: tests/test_hard_cases.py (overflow storm) and
tests/test_stability.py show them. `-m hard` runs the same properties on more examples.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxad import simulate as simulate_module
from jaxad.physics import forces, hydrodynamics
from jaxad.scene import parse_scene
from jaxad.step import FLAG_EVENTS_EXHAUSTED, FLAG_NONFINITE, capacity_flag, make_step
from jaxad.units import ANGSTROM

STEPS = 200
SPECIES = ("selectin", "integrin")
SCENE = parse_scene("""
[scene]
dt_s = 1e-5
effects = ["gravity", "repulsion", "slip_on_rate"]
[species.selectin]
[species.integrin]
""")
STATIC = dataclasses.replace(SCENE.static, capacity=12, max_formations_per_step=4,
                             events_per_chunk=1024, chunk_steps=STEPS)

valid_cells = st.fixed_dictionaries({
    "shear_rate_per_s": st.floats(10.0, 2000.0),
    "seed": st.integers(0, 2**31 - 1),
    **{f"{name}_{field}": strategy for name in SPECIES for field, strategy in {
        "density": st.floats(0.0, 200.0),
        "off_rate": st.floats(0.01, 100.0),
        "compliance_angstrom": st.floats(0.0, 4.0),
        "on_rate": st.floats(0.0, 1e4),
    }.items()},
})


def parameters_of(cell):
    base = SCENE.parameters()
    dtype = STATIC.dtype
    species = {
        name: dataclasses.replace(
            base.species[name],
            wall_density_per_um2=jnp.asarray(cell[f"{name}_density"], dtype),
            unstressed_off_rate_per_s=jnp.asarray(cell[f"{name}_off_rate"], dtype),
            reactive_compliance_um=jnp.asarray(cell[f"{name}_compliance_angstrom"] * ANGSTROM,
                                               dtype),
            unstressed_on_rate_per_s=jnp.asarray(cell[f"{name}_on_rate"], dtype))
        for name in SPECIES
    }
    return dataclasses.replace(base, species=species,
                               shear_rate_per_s=jnp.asarray(cell["shear_rate_per_s"], dtype))


def measure(state, parameters):
    """Bond lengths, the dissipation terms and the shear force at `state` (the step's own
    assembly, recomputed from the physics layer)."""
    p = parameters
    gap = state.tip_gap_um
    resistance, shear_load = hydrodynamics.sphere_wall_resistance(
        p.smooth_gap_um(gap), p.radius_um, p.viscosity, p.shear_rate_per_s)
    load, bond_stiffness = shear_load, jnp.zeros((6, 6), gap.dtype)
    lengths = {}
    for name in SPECIES:
        bonds = state.bonds[name]
        geometry = forces.bond_geometry(bonds.wall_anchor_x, bonds.wall_anchor_y,
                                        bonds.extension_x, bonds.extension_y, gap,
                                        p.tip_radius_um)
        bond_load, stiffness, _ = forces.bond_load_and_stiffness(
            geometry, bonds.active, p.species[name].bond_spring_constant, p.rest_length_um)
        load, bond_stiffness = load + bond_load, bond_stiffness + stiffness
        lengths[name] = jnp.where(bonds.active, geometry.length, 0.0)
    load = load.at[2].add(forces.repulsion_force(gap, p.repulsion_force_scale_pn_um,
                                                 p.repulsion_decay_per_um) - p.weight_pn)
    total_stiffness = bond_stiffness.at[2, 2].add(forces.repulsion_stiffness(
        gap, p.repulsion_force_scale_pn_um, p.repulsion_decay_per_um))
    dt = STATIC.dt_s
    displacement = jnp.linalg.solve(resistance - dt * total_stiffness, dt * load)
    return {
        "lengths": lengths,
        "bond_dissipation": -displacement @ bond_stiffness @ displacement,
        "bond_dissipation_scale": jnp.abs(displacement) @ jnp.abs(bond_stiffness)
        @ jnp.abs(displacement),
        "work": load @ displacement,
        "work_scale": jnp.abs(load) @ jnp.abs(displacement),
        "shear_force": jnp.abs(shear_load[0]),
    }


@jax.jit
def trajectory(parameters, seed):
    step = make_step(STATIC)
    state = simulate_module.draw_events(
        STATIC, simulate_module.initial_state(STATIC, parameters), seed)
    velocity = parameters.hydrodynamic_velocity_um_per_s()

    def body(current, _):
        measured = measure(current, parameters)
        following = step(current, parameters, velocity)
        counts = {name: jnp.sum(following.bonds[name].active) for name in SPECIES}
        return following, (measured, counts, following.tip_gap_um, following.flags,
                           following.first_nonfinite_step, following.reducers.species)

    return jax.lax.scan(body, state, None, length=STEPS)


def check_cell(cell):
    parameters = parameters_of(cell)
    final, (measured, counts, gaps, flags, first_nonfinite, reducers) = jax.device_get(
        trajectory(parameters, jnp.uint32(cell["seed"])))
    for leaf in jax.tree_util.tree_leaves(final):
        assert np.all(np.isfinite(np.asarray(leaf, np.float64)))
    assert int(final.first_nonfinite_step) == -1 and not int(final.flags) & FLAG_NONFINITE
    assert np.all(gaps > 0)
    rest = float(parameters.rest_length_um)
    for name in SPECIES:
        sigma = float(parameters.species[name].bond_spring_constant)
        bound = rest + 50.0 * measured["shear_force"] / sigma + 5e-3
        assert np.all(measured["lengths"][name] <= bound[:, None]), name
        # overflow: counted and flagged, never silent; counts change by formed − broken
        overflowed = reducers[name].overflowed_formations
        lost = np.diff(np.concatenate([[0], overflowed]))
        if np.any(lost > 0):
            assert int(final.flags) & capacity_flag(name)
            assert np.all(flags[lost > 0] & capacity_flag(name))
        else:
            assert not int(final.flags) & capacity_flag(name)
        formed = np.diff(np.concatenate([[0], reducers[name].formations]))
        broken = np.diff(np.concatenate([[0], reducers[name].breakages]))
        assert np.all(np.diff(np.concatenate([[0], counts[name]])) == formed - broken)
        assert np.all(counts[name] <= STATIC.capacity)
    # float32 round-off of the quadratic forms: 1e-5 of their scale
    assert np.all(measured["bond_dissipation"] >= -1e-5 * measured["bond_dissipation_scale"])
    assert np.all(measured["work"] >= -1e-5 * measured["work_scale"])
    # a chunk that ran out of pre-drawn events says so (the host reruns it with more)
    exhausted = any(int(final.formation[name].event_count - final.formation[name].events_start)
                    >= STATIC.events_per_chunk for name in SPECIES)
    assert bool(int(final.flags) & FLAG_EVENTS_EXHAUSTED) == exhausted


PROPERTY_SETTINGS = dict(deadline=None, derandomize=True, database=None,
                         suppress_health_check=[HealthCheck.too_slow])


@settings(max_examples=5, **PROPERTY_SETTINGS)
@given(valid_cells)
def test_random_valid_cells_keep_the_invariants(cell):
    check_cell(cell)


@pytest.mark.hard
@pytest.mark.slow
@settings(max_examples=500, **{**PROPERTY_SETTINGS, "derandomize": False})
@given(valid_cells)
def test_random_valid_cells_keep_the_invariants_many(cell):
    check_cell(cell)
