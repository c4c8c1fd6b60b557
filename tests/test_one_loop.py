"""One scan for both runs (`jaxad.simulate.scan`, issue 34):

- the gradient option changes no value: `advance_chunk` with `CheckpointedGradients()` gives
  the state and the samples of `NoGradients()` bit for bit, a last, shorter segment included;
- the differentiable run (`jaxad.differentiable`, exact kinetics, either gradient option) and
  the host loop (`jaxad.simulate`) are the same run of a seed: V/V_H agrees to float64
  rounding, and the smoothed paused fraction at a vanishing width s is the hard indicator's
  paused fraction (`jaxad.pauses`), window for window;
- the one event stripping leaves every other leaf of a state as it was and puts the events back.
"""

import jax
import jax.numpy as jnp
import numpy as np

from jaxad import differentiable, pauses
from jaxad.scene import parse_scene
from jaxad.simulate import (
    CheckpointedGradients,
    NoGradients,
    advance_chunk,
    events_of,
    initial_state,
    simulate,
    sized_static,
    with_events,
    without_events,
)

SCENE = """
[scene]
duration_s = 0.02
dt_s = 5e-5
precision = "float64"
[analysis]
pause_window_s = 0.005
pause_threshold_um_per_s = {threshold}
[species.selectin]
wall_density_per_um2 = 30.0
"""


def _scene(threshold=2.0):
    return parse_scene(SCENE.format(threshold=threshold))


def _distance(state):
    return state.distance_um - state.distance_compensation


def test_checkpointed_gradients_change_no_value():
    with jax.enable_x64(True):
        scene = _scene()
        parameters = scene.parameters()
        static = sized_static(scene, jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None],
                                                            parameters))
        start = initial_state(static, parameters)
        velocity = parameters.hydrodynamic_velocity_um_per_s()
        runs = [jax.jit(lambda s, adjoint=adjoint: advance_chunk(
            static, 130, s, parameters, jnp.uint32(3), velocity, adjoint=adjoint, every=50,
            record=_distance))(start) for adjoint in (NoGradients(), CheckpointedGradients())]
        (plain, plain_samples), (checkpointed, checkpointed_samples) = runs
        assert plain_samples.shape == (3,)  # two whole segments and the last, shorter one
        assert float(plain_samples[-1]) == float(_distance(plain))
        assert float(plain_samples[0]) > 0
        for a, b in zip(jax.tree_util.tree_leaves((plain, plain_samples)),
                        jax.tree_util.tree_leaves((checkpointed, checkpointed_samples)),
                        strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_event_stripping_round_trips():
    scene = parse_scene(SCENE.format(threshold=2.0).replace('precision = "float64"\n', ""))
    state = initial_state(scene.static, scene.parameters())
    stripped = without_events(state)
    assert all(clock.events is None for clock in stripped.formation.values())
    assert (len(jax.tree_util.tree_leaves(stripped))
            == len(jax.tree_util.tree_leaves(state)) - len(state.formation))
    back = with_events(stripped, events_of(state))
    assert jax.tree_util.tree_structure(back) == jax.tree_util.tree_structure(state)
    for a, b in zip(jax.tree_util.tree_leaves(back), jax.tree_util.tree_leaves(state),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_differentiable_exact_run_is_the_host_loops_run():
    seeds = [0, 1, 2, 3]
    with jax.enable_x64(True):
        # a threshold near the cells' window velocities, so that windows fall on both sides
        scene = _scene(threshold=150.0)
        run_plan = differentiable.plan(scene, kinetics="exact")
        assert run_plan.steps == scene.total_steps
        assert run_plan.window_segments * run_plan.segment_steps == scene.static.pause_window_steps
        run = differentiable.run_cells(run_plan, scene.parameters(), seeds,
                                       pause_smoothing_um_per_s=1e-9)
        plain = differentiable.run_cells(run_plan, scene.parameters(), seeds,
                                         pause_smoothing_um_per_s=1e-9, adjoint=NoGradients())
    for a, b in zip(jax.tree_util.tree_leaves(run), jax.tree_util.tree_leaves(plain),
                    strict=True):  # the gradient option changes no value here either
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    result = simulate(scene, seeds=seeds)
    assert not np.any(np.asarray(run.overflowed(run_plan))) and np.all(result.valid)
    np.testing.assert_allclose(np.asarray(run.velocity_ratio), result.velocity_ratio,
                               rtol=1e-12)
    paused = np.asarray(run.paused_fraction)
    np.testing.assert_array_equal(paused, result.paused_fraction)
    assert 0 < paused.mean() < 1, paused


def test_smoothed_indicator_tends_to_the_hard_one():
    velocity = jnp.asarray([0.0, 1.9, 2.1, 10.0])
    hard = pauses.pause_indicator(velocity, 2.0)
    np.testing.assert_array_equal(np.asarray(hard), [True, True, False, False])
    for width, tolerance in ((1e-2, 1e-4), (1e-3, 1e-40)):
        smooth = pauses.pause_indicator(velocity, 2.0, width)
        np.testing.assert_allclose(np.asarray(smooth), np.asarray(hard, float), atol=tolerance)
    assert float(pauses.pause_indicator(jnp.asarray(2.0), 2.0, 0.25)) == 0.5
