"""Smoothed kinetics (`jaxad.kinetics_modes.SmoothedKinetics`) and differentiable runs
(`jaxad.differentiable`):

- the exact step traces no smoothing (no sigmoid, no per-slot formation progress), so its
  compiled program is the one before smoothing existed (tests/test_determinism.py and
  tests/test_reference.py pin its numbers);
- as the temperature goes to 0 the smoothed forward approaches the exact one for the same seeds;
- gradients of V/V_H and of the smoothed paused fraction reach k_f0, k_r0, γ and the density,
  with the physical signs where they are unambiguous, and are finite at the envelope's edges
  ("gradients at the edges", issue 9 item 4).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxad import differentiable
from jaxad.kinetics_modes import ExactKinetics, SmoothedKinetics, kinetics_for
from jaxad.scene import example_scene_path, load_scene, parse_scene
from jaxad.simulate import initial_state, simulate
from jaxad.step import make_step

SEEDS = np.arange(4)


def _selectin_scene(duration_s, settings="", **species):
    values = dict(wall_density_per_um2=10.0, **species)
    table = "\n".join(f"{key} = {value!r}" for key, value in values.items())
    return parse_scene(f"[scene]\nduration_s = {duration_s}\n{settings}\n"
                       f"[species.selectin]\n{table}\n")


def _primitives(static):
    parameters = load_scene(example_scene_path("two_receptor")).parameters()
    state = initial_state(static, parameters)
    jaxpr = jax.make_jaxpr(make_step(static))(state, parameters, jnp.float32(300.0))
    return {str(equation.primitive) for equation in jaxpr.jaxpr.eqns}, state


def test_exact_step_traces_no_smoothing():
    scene = load_scene(example_scene_path("two_receptor"))
    exact, exact_state = _primitives(scene.with_static(events_per_chunk=16).static)
    smoothed, smoothed_state = _primitives(
        scene.with_static(events_per_chunk=16, kinetics="smoothed").static)
    assert "logistic" not in exact and "logistic" in smoothed
    assert all(b.formation_progress is None for b in exact_state.bonds.values())
    assert all(b.formation_progress is not None for b in smoothed_state.bonds.values())


def test_scene_selects_smoothed_kinetics():
    scene = parse_scene("[scene]\nkinetics = 'smoothed'\nsmoothing_temperature = 0.05\n"
                        "[species.selectin]\n")
    assert scene.static.kinetics == "smoothed"
    parameters = scene.parameters()
    assert float(parameters.smoothing_temperature) == pytest.approx(0.05, rel=1e-7)
    mode = kinetics_for(scene.static, parameters)
    assert isinstance(mode, SmoothedKinetics)
    assert mode.temperature is parameters.smoothing_temperature  # the runtime leaf itself
    assert isinstance(kinetics_for(parse_scene("[species.selectin]\n").static, parameters),
                      ExactKinetics)


def test_small_temperature_approaches_exact_statistics():
    """Same seeds: at T = 1e-4 the sigmoid transitions span ~c·T = 1e-3 of integrated hazard,
    a time shift far below one step for most events, so the runs agree to a few per cent (the
    residual: a few events whose thresholds fall within that shift)."""
    scene = _selectin_scene(0.05)
    exact = simulate(scene, seeds=SEEDS, progress=False)
    smoothed_scene = _selectin_scene(0.05, "kinetics = 'smoothed'\nsmoothing_temperature = 1e-4")
    smoothed = simulate(smoothed_scene, seeds=SEEDS, progress=False)
    assert exact.formations["selectin"].sum() > 8, "the comparison needs events"
    assert abs(smoothed.formations["selectin"].sum() - exact.formations["selectin"].sum()) <= 1
    relative = (smoothed.velocity_ratio.mean() - exact.velocity_ratio.mean()) \
        / exact.velocity_ratio.mean()
    assert abs(relative) < 0.03


def _with(parameters, **values):
    """Selectin parameters replaced by name (code units)."""
    names = list(values)
    return eqx.tree_at(lambda p: [getattr(p.species["selectin"], n) for n in names],
                       parameters, [jnp.float32(values[n]) for n in names])


def test_gradients_reach_every_parameter_with_physical_signs():
    """More on rate or density: slower; more off rate: faster (in expectation; 4 seeds of
    2000 steps show it at the default temperature). Every gradient is finite and nonzero."""
    scene = _selectin_scene(0.02)
    base = scene.parameters()
    run_plan = differentiable.plan(scene)

    def statistics(kf0, kr0, gamma, density):
        parameters = _with(base, unstressed_on_rate_per_s=kf0, unstressed_off_rate_per_s=kr0,
                           reactive_compliance_um=gamma, wall_density_per_um2=density)
        run = differentiable.run_cells(run_plan, parameters, SEEDS)
        return jnp.mean(run.velocity_ratio), jnp.mean(run.paused_fraction)

    point = (84.0, 2.4, 3.9e-5, 10.0)
    jacobian = jax.jacrev(lambda *a: jnp.stack(statistics(*a)), argnums=(0, 1, 2, 3))(*point)
    velocity_gradient = [float(g[0]) for g in jacobian]
    assert all(np.isfinite(g) and g != 0 for g in velocity_gradient)
    assert all(np.isfinite(g[1]) for g in jacobian)
    kf0, kr0, _, density = velocity_gradient
    assert kf0 < 0 and density < 0 and kr0 > 0


@pytest.mark.parametrize("size", [2, differentiable.FORWARD_MODE_MAX_PARAMETERS + 2])
def test_value_and_gradient_and_jacobian_in_either_mode(size):
    """Forward mode up to FORWARD_MODE_MAX_PARAMETERS values, reverse beyond: the same
    analytic value, gradient, Jacobian and aux either way."""
    values = jnp.linspace(0.5, 2.0, size)
    value, gradient, aux = differentiable.value_and_gradient(
        lambda v: (jnp.sum(jnp.sin(v) * v), v.shape[0]), values)
    assert aux == size and float(value) == pytest.approx(float(jnp.sum(jnp.sin(values) * values)))
    np.testing.assert_allclose(gradient, jnp.sin(values) + values * jnp.cos(values), rtol=1e-6)
    jacobian, aux = differentiable.jacobian(lambda v: (v[:2] ** 2, v[0]), values)
    assert float(aux) == 0.5 and jacobian.shape == (2, size)
    np.testing.assert_allclose(jacobian[:, :2], jnp.diag(2 * values[:2]), rtol=1e-6)


@pytest.mark.slow
def test_forward_and_reverse_mode_gradients_agree(monkeypatch):
    """`differentiable.value_and_gradient` in forward mode (the default for few parameters)
    and in reverse mode give the same value and gradient of a short run's loss."""
    scene = _selectin_scene(0.004)
    base, run_plan = scene.parameters(), differentiable.plan(scene)

    def loss(log_values):
        parameters = _with(base, unstressed_on_rate_per_s=jnp.exp(log_values[0]),
                           wall_density_per_um2=jnp.exp(log_values[1]))
        run = differentiable.run_cells(run_plan, parameters, SEEDS[:2])
        return jnp.mean(run.velocity_ratio), run.flags

    point = jnp.log(jnp.array([84.0, 10.0]))
    value, forward, _ = jax.jit(lambda v: differentiable.value_and_gradient(loss, v))(point)
    monkeypatch.setattr(differentiable, "FORWARD_MODE_MAX_PARAMETERS", 0)
    reverse_value, reverse, _ = differentiable.value_and_gradient(loss, point)
    assert float(value) == pytest.approx(float(reverse_value), rel=1e-6)
    assert np.all(np.asarray(forward) != 0)
    np.testing.assert_allclose(np.asarray(forward), np.asarray(reverse), rtol=1e-3, atol=1e-7)


@pytest.mark.slow
def test_gradients_finite_at_the_edges():
    """γ = 4 Å under G = 1000 1/s (off rates e^{γF/kT} at the Bell cap), k_f0 = 1e4 1/s, and
    densities 0 and 1000 /µm²: value and gradient finite everywhere, one compiled plan. (At
    these extremes the plan's event supply may run out; the gradient must stay finite even
    then, and the flag says so.)"""
    scene = parse_scene("[scene]\nduration_s = 0.003\n[flow]\nshear_rate_per_s = 1000.0\n"
                        "[species.selectin]\nwall_density_per_um2 = 1000.0\nkf0_per_s = 1e4\n"
                        "gamma_angstrom = 4.0\n")
    base = scene.parameters()
    run_plan = differentiable.plan(scene, headroom=4.0)

    def velocity(values, density):
        parameters = _with(base, unstressed_on_rate_per_s=values[0],
                           reactive_compliance_um=values[1], wall_density_per_um2=density)
        run = differentiable.run_cells(run_plan, parameters, SEEDS[:2])
        return jnp.mean(run.velocity_ratio) + jnp.mean(run.paused_fraction), run

    gradient = jax.jit(jax.grad(velocity, argnums=(0, 1), has_aux=True))
    for density in (0.0, 1000.0):
        (values_gradient, density_gradient), run = gradient(jnp.array([1e4, 4e-4]), density)
        assert np.all(np.isfinite(values_gradient)) and np.isfinite(density_gradient)
        assert np.all(np.isfinite(run.velocity_ratio))


@pytest.mark.parametrize("temperature", [0.0])
def test_zero_temperature_is_rejected_by_the_scene(temperature):
    with pytest.raises(ValueError, match="smoothing_temperature"):
        parse_scene(f"[scene]\nsmoothing_temperature = {temperature}\n")
