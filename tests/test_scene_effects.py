"""Scenes compile only what they enable (docs/design/overview.md, "Scenes"), shown on the jaxpr and
compiled program."""

import dataclasses
import functools

import jax
import jax.extend.core as jax_core
import jax.numpy as jnp

from jaxad import simulate as simulate_module
from jaxad.scene import parse_scene
from jaxad.step import make_step

CAPACITY = 37  # a size no other array has, so slot arrays can be counted by shape


def build(species_tables, effects='["gravity", "repulsion"]', extra=""):
    scene = parse_scene(f"""
[scene]
dt_s = 1e-5
effects = {effects}
capacity = {CAPACITY}
chunk_steps = 100
trajectory_interval_s = 1e-4
{extra}
{species_tables}
""")
    static = dataclasses.replace(scene.static, events_per_chunk=16)
    parameters = scene.parameters()
    state = simulate_module.initial_state(static, parameters)
    return scene, static, parameters, state


def step_jaxpr(static, parameters, state):
    return jax.make_jaxpr(make_step(static))(state, parameters, jnp.float32(300.0))


def slot_arrays(jaxpr):
    return [v for v in jaxpr.jaxpr.invars if v.aval.shape == (CAPACITY,)]


def count_equations(jaxpr):
    total = 0
    for equation in jaxpr.eqns:
        total += 1
        for sub in jax_core.jaxprs_in_params(equation.params):
            total += count_equations(sub)
    return total


def used_variables(jaxpr):
    used = set()
    for equation in jaxpr.eqns:
        used.update(v for v in equation.invars if isinstance(v, jax_core.Var))
    used.update(v for v in jaxpr.outvars if isinstance(v, jax_core.Var))
    return used


def test_selectin_only_scene_has_no_integrin_arrays():
    _, one_static, one_parameters, one_state = build("[species.selectin]")
    _, two_static, two_parameters, two_state = build("[species.selectin]\n[species.integrin]")
    assert set(one_state.bonds) == {"selectin"} and set(one_parameters.species) == {"selectin"}
    one = step_jaxpr(one_static, one_parameters, one_state)
    two = step_jaxpr(two_static, two_parameters, two_state)
    # BondArrays holds 9 slot arrays per species (active, 4 anchor coordinates, hazard,
    # compensation, threshold, age): 9 with selectin alone, 18 with both.
    assert len(slot_arrays(one)) == 9
    assert len(slot_arrays(two)) == 18
    # and no equation of the selectin-only step works on a second species' slots
    one_count, two_count = count_equations(one.jaxpr), count_equations(two.jaxpr)
    species_cost = two_count - one_count
    assert species_cost > 0.3 * one_count  # the species block is a large share of the step


def test_disabled_effects_read_no_parameter():
    """With gravity and repulsion off, the step never reads their parameters (MJX-style)."""
    _, static, parameters, state = build("[species.selectin]", effects="[]")
    jaxpr = step_jaxpr(static, parameters, state)
    flat_parameters = jax.tree_util.tree_flatten_with_path((state, parameters, 0.0))[0]
    used = used_variables(jaxpr.jaxpr)
    names = {jax.tree_util.keystr(path): var
             for (path, _), var in zip(flat_parameters, jaxpr.jaxpr.invars, strict=True)}
    for field in ("weight_pn", "repulsion_force_scale_pn_um", "repulsion_decay_per_um",
                  "slip_encounter_length_um", "slip_diffusivity_um2_per_s"):
        key = next(k for k in names if k.endswith(f".{field}"))
        assert names[key] not in used, field
    _, static, parameters, state = build("[species.selectin]",
                                         effects='["gravity", "repulsion", "slip_on_rate"]')
    jaxpr = step_jaxpr(static, parameters, state)
    used = used_variables(jaxpr.jaxpr)
    flat = jax.tree_util.tree_flatten_with_path((state, parameters, 0.0))[0]
    names = {jax.tree_util.keystr(path): var
             for (path, _), var in zip(flat, jaxpr.jaxpr.invars, strict=True)}
    for field in ("weight_pn", "repulsion_decay_per_um", "slip_diffusivity_um2_per_s"):
        key = next(k for k in names if k.endswith(f".{field}"))
        assert names[key] in used, field


def chunk_program(static, parameters, state, steps=100):
    chunk = functools.partial(simulate_module.advance_chunk, static, steps)
    arguments = (state, parameters, jnp.uint32(0), jnp.float32(300.0))
    return jax.make_jaxpr(chunk)(*arguments), jax.jit(chunk).lower(*arguments).compile()


def test_trajectory_is_allocated_only_when_asked():
    outputs = {}
    for recorded in (False, True):
        effects = ('["gravity", "repulsion", "trajectory"]' if recorded
                   else '["gravity", "repulsion"]')
        _, static, parameters, state = build("[species.selectin]", effects=effects)
        jaxpr, compiled = chunk_program(static, parameters, state)
        samples = 100 // static.trajectory_stride_steps if recorded else 0
        shaped = [v for v in jaxpr.jaxpr.outvars if v.aval.shape[:1] == (samples,)]
        state_leaves = len(jax.tree_util.tree_leaves(state))
        if recorded:
            assert samples == 10
            # distance, gap and bonds per sample, beyond the state
            assert len(jaxpr.jaxpr.outvars) == state_leaves + 3
            assert len(shaped) == 3
        else:
            assert len(jaxpr.jaxpr.outvars) == state_leaves
        memory = compiled.memory_analysis()
        outputs[recorded] = None if memory is None else memory.output_size_in_bytes
    if outputs[False] is not None:
        # the recorded program's outputs grow by the 3 × 10 float32/int32 samples (plus the
        # output tuple's 8-byte buffer pointers); the other allocates nothing for them
        assert outputs[True] - outputs[False] == 3 * 10 * 4 + 3 * 8
