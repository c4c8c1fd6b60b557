"""Finite gradients where a square root meets 0 (docs/results/gradients.md, "The NaN gradient").

sqrt has an infinite derivative at 0; a masked slot or a discarded `where` branch passes it a
zero cotangent, and 0 × ∞ = NaN then reaches every parameter. Each case below gave NaN before
`jaxad.numerics.safe_sqrt`:

- a freed slot's stale anchor, which keeps moving with the sphere, drifts past the tip
  sphere's rim (`anchor_height` clamps ρ² to a_tip²): the NaN of dV/dk_f0 in the 1e5-step
  two-receptor run (the slot's values below are those of seed 6 at step 89 388);
- a new bond's separation clipped to the gap (`anchor_from_separation` at s = ε);
- the slip factor's contact speed |v| at exactly zero velocity (`jaxad.step._move`).
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxad import differentiable
from jaxad import simulate as simulate_module
from jaxad.numerics import safe_sqrt
from jaxad.physics import forces, formation
from jaxad.scene import example_scene_path, load_scene, parse_scene
from jaxad.step import make_step

# the freed integrin slot whose gradient was NaN (two-receptor scene, seed 6, step 89 388)
STALE_WALL_ANCHOR_UM = (-8.304661, -0.55094403)
STALE_EXTENSION_UM = (3.1681826, -0.079312824)
TIP_GAP_UM = 0.00019614413


def test_safe_sqrt_values_and_derivatives():
    x = np.array([0.0, 1e-30, 0.25, 4.0, -1.0], np.float32)
    assert np.array_equal(np.asarray(safe_sqrt(jnp.asarray(x))), np.sqrt(np.maximum(x, 0)))
    assert np.array_equal(safe_sqrt(x), np.sqrt(np.maximum(x, 0)))  # NumPy (the reference)
    derivative = jax.vmap(jax.grad(safe_sqrt))(jnp.asarray(x))
    assert np.all(np.isfinite(derivative))
    assert float(derivative[2]) == pytest.approx(1.0) and float(derivative[0]) == 0.0


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_freed_slot_beyond_the_rim_has_finite_load_gradient(precision, request):
    """The masked slot adds nothing to the load and stiffness, and nothing NaN to their
    gradient in the gap and the slot's own coordinates (it gave NaN before)."""
    if precision == "float64":
        request.getfixturevalue("float64")
    dtype = jnp.dtype(precision)
    tip_radius = load_scene(example_scene_path("two_receptor")).parameters().tip_radius_um

    def load_and_stiffness(gap, wall_x, extension_x):
        geometry = forces.bond_geometry(
            jnp.stack([wall_x, jnp.asarray(0.0, dtype)]),
            jnp.asarray([STALE_WALL_ANCHOR_UM[1], 0.0], dtype),
            jnp.stack([extension_x, jnp.asarray(0.0, dtype)]),
            jnp.asarray([STALE_EXTENSION_UM[1], 0.0], dtype), gap, tip_radius.astype(dtype))
        load, stiffness, _ = forces.bond_load_and_stiffness(
            geometry, jnp.array([False, True]), jnp.asarray(730.0, dtype),
            jnp.asarray(0.07, dtype))
        return jnp.sum(load) + jnp.sum(stiffness)

    anchor = np.add(STALE_WALL_ANCHOR_UM, STALE_EXTENSION_UM)
    assert np.sum(anchor**2) > float(tip_radius) ** 2  # beyond the rim
    arguments = [jnp.asarray(v, dtype) for v in
                 (TIP_GAP_UM, STALE_WALL_ANCHOR_UM[0], STALE_EXTENSION_UM[0])]
    gradient = jax.jit(jax.grad(load_and_stiffness, argnums=(0, 1, 2)))(*arguments)
    assert all(np.isfinite(float(g)) for g in gradient)
    assert float(gradient[0]) != 0.0  # the active slot's dependence on the gap is still there


def test_new_bond_at_the_gap_has_finite_anchor_gradient():
    """A separation clipped to the gap (height 0): the anchor sits under the tip, and the
    gradient is finite even when the event does not fire (a discarded branch)."""
    gap = jnp.float32(1e-4)

    def anchor_x(separation, fires):
        x, _ = formation.anchor_from_separation(separation, gap, jnp.float32(5.0), 0.3)
        return jnp.where(fires, x, 0.0)

    for fires in (True, False):
        assert np.isfinite(float(jax.grad(anchor_x)(gap, fires)))
    assert float(anchor_x(gap, True)) == 0.0


def test_slip_factor_at_rest_has_finite_gradient():
    """At zero shear and no gravity or repulsion the sphere does not move, so the contact
    speed is exactly 0; the formation hazard's gradient in the viscosity (reached through the
    displacement) is finite (NaN before)."""
    scene = parse_scene("[scene]\nkinetics = 'smoothed'\neffects = ['slip_on_rate']\n"
                        "[species.selectin]\n")
    static = dataclasses.replace(scene.static, events_per_chunk=4)
    base = eqx.tree_at(lambda p: p.shear_rate_per_s, scene.parameters(), jnp.float32(0.0))
    state = simulate_module.draw_events(static, simulate_module.initial_state(static, base),
                                         jnp.uint32(0))
    step = make_step(static)

    def formation_hazard(viscosity):
        parameters = eqx.tree_at(lambda p: p.viscosity, base, viscosity)
        return step(state, parameters, jnp.float32(1.0)).formation["selectin"].hazard

    value, gradient = jax.jit(jax.value_and_grad(formation_hazard))(base.viscosity)
    assert float(value) > 0.0 and np.isfinite(float(gradient))


def test_freed_slot_stays_put_and_its_tangent_with_it():
    """A freed slot keeps the anchors and extension its bond left, value and tangent, while the
    sphere rolls on (a hundred smoothed steps at G = 100 1/s). Moved with the sphere, a stale
    slot drifted tens of µm and its forward-mode tangent grew by −1.38× a step to float32's
    overflow: seed 44 of the gradient validation's 2-s runs gave a NaN gradient at step 30 448
    (test_two_second_selectin_gradient_is_finite)."""
    scene = parse_scene("[scene]\nkinetics = 'smoothed'\n[species.selectin]\n"
                        "wall_density_per_um2 = 0.0\n")
    static = dataclasses.replace(scene.static, events_per_chunk=4, capacity=4)
    base = scene.parameters()
    state = simulate_module.initial_state(static, base)
    stale = dataclasses.replace(
        state.bonds["selectin"],
        wall_anchor_x=state.bonds["selectin"].wall_anchor_x.at[0].set(STALE_WALL_ANCHOR_UM[0]),
        extension_x=state.bonds["selectin"].extension_x.at[0].set(STALE_EXTENSION_UM[0]))
    state = dataclasses.replace(state, bonds={"selectin": stale})
    hydrodynamic_velocity = base.hydrodynamic_velocity_um_per_s()

    def slot_and_distance(shear_rate):
        parameters = eqx.tree_at(lambda p: p.shear_rate_per_s, base, shear_rate)
        final, _ = simulate_module.advance_chunk(static, 100, state, parameters, jnp.uint32(0),
                                                 hydrodynamic_velocity)
        bonds = final.bonds["selectin"]
        return (bonds.wall_anchor_x[0], bonds.extension_x[0], final.distance_um)

    values, tangents = jax.jit(lambda g: jax.jvp(slot_and_distance, (g,), (jnp.ones_like(g),)))(
        base.shear_rate_per_s)
    assert float(values[2]) > 0.1 and float(tangents[2]) > 0.0  # the sphere rolled on
    assert float(values[0]) == np.float32(STALE_WALL_ANCHOR_UM[0])
    assert float(values[1]) == np.float32(STALE_EXTENSION_UM[0])
    assert float(tangents[0]) == 0.0 and float(tangents[1]) == 0.0


@pytest.mark.slow
def test_two_second_selectin_gradient_is_finite():
    """The gradient validation's scene (selectin 10 /µm², 2 s, T = 0.1), seed 44: its
    forward-mode d(V/V_H)/d ln k_f0 was NaN when freed slots moved with the sphere (about
    45 s)."""
    scene = parse_scene("[scene]\nduration_s = 2.0\n[species.selectin]\n"
                        "wall_density_per_um2 = 10.0\n")
    run_plan = differentiable.plan(scene, headroom=3.0)
    base = scene.parameters()

    def velocity(log_kf0):
        parameters = eqx.tree_at(lambda p: p.species["selectin"].unstressed_on_rate_per_s,
                                 base, jnp.exp(log_kf0))
        return differentiable.run_cells(run_plan, parameters, [44]).velocity_ratio[0]

    log_kf0 = jnp.log(base.species["selectin"].unstressed_on_rate_per_s)
    value, gradient = jax.jit(lambda v: jax.jvp(velocity, (v,), (jnp.ones_like(v),)))(log_kf0)
    assert np.isfinite(float(value)) and np.isfinite(float(gradient))


@pytest.mark.slow
def test_long_two_receptor_gradient_is_finite():
    """dV/dk_f0 of the two-receptor scene over 1e5 steps (1 s), seed 6: NaN before the fix
    (its freed integrin slot crosses the rim at step 89 388)."""
    scene = load_scene(example_scene_path("two_receptor")).replace(duration_s=1.0)
    run_plan = differentiable.plan(scene)
    base = scene.parameters()

    def velocity(kf0):
        parameters = eqx.tree_at(lambda p: p.species["selectin"].unstressed_on_rate_per_s,
                                 base, kf0)
        return differentiable.mean_velocity_ratio(scene, parameters, [6], run_plan=run_plan)

    value, gradient = jax.jit(jax.value_and_grad(velocity))(jnp.float32(84.0 * 1.01))
    assert np.isfinite(float(value)) and np.isfinite(float(gradient))
    assert float(gradient) != 0.0
