"""Differentiable runs: one checkpointed scan per cell, no host loop (layer 5, beside simulate).

`jaxad.simulate` runs chunks from a host loop and grows the capacity where a cell overflowed;
that cannot be differentiated. Here a whole run is one chunk of the same scan
(`jaxad.simulate.advance_chunk`), so `jax.grad` reaches the parameters through every step:

- sizes are fixed before the run (`plan`): capacity and the event supply for the whole run are
  those `jaxad.simulate` would choose, times `headroom` (`jaxad.simulate.fixed_for_steps`);
  the overflow bits come back with the statistics (`DifferentiableRun.overflowed`) and are
  checked after the run (`mean_velocity_ratio` raises through `equinox.error_if`);
- the scan is cut into segments of `segment_steps` steps with the gradient option
  `adjoint=CheckpointedGradients()` (`jaxad.simulate.scan`): the backward pass stores one cell
  state per segment and recomputes the steps inside a segment (memory ∝ steps / segment +
  segment instead of ∝ steps); the pre-drawn formation events stay outside the scanned carry,
  so they are stored once, not once per segment;
- the kinetics is `jaxad.kinetics_modes.SmoothedKinetics` at `temperature` (written into the
  parameters' `smoothing_temperature`) for pathwise gradients, or `ExactKinetics` for the
  exact forward (finite differences and SPSA with common random
  numbers: a cell's events are keyed by its seed and event number, `jaxad.simulate`).

Statistics per cell: V/V_H over the run and the paused fraction over the pause windows, each
window's indicator that of `jaxad.pauses` smoothed to σ((threshold − v_window)/s),
s = `pause_smoothing_um_per_s`. Units: µm, s.
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import pauses
from . import simulate as simulate_module
from . import step as step_module
from .simulate import Adjoint, CheckpointedGradients

CHECKPOINTED = CheckpointedGradients()
"""The default `adjoint` of `run_cells` and `run_rows`."""

MAX_SEGMENT_STEPS = 100
"""Longest checkpointed segment (steps). The backward pass holds one segment's step residuals
(about 100 × the cell state) besides one state per segment."""


@dataclasses.dataclass(frozen=True)
class Plan:
    """Static sizes of a differentiable run (hashable: it keys the compile cache).

    `static` the step's config (capacity, formations per step, events for the whole run),
    `segment_steps` × `segments` the steps simulated (the run's length rounded down to whole
    segments), `window_segments` the segments per pause window."""

    static: object
    segment_steps: int
    segments: int
    window_segments: int

    @property
    def steps(self):
        """The steps simulated."""
        return self.segment_steps * self.segments

    @property
    def duration_s(self):
        """The time simulated (s)."""
        return self.steps * self.static.dt_s


def _segment_length(window_steps, total_steps):
    """The largest divisor of the pause window ≤ MAX_SEGMENT_STEPS (so windows are whole
    segments), or MAX_SEGMENT_STEPS when the window has no divisor above half of that."""
    limit = min(MAX_SEGMENT_STEPS, total_steps)
    best = max(d for d in range(1, limit + 1) if window_steps % d == 0)
    return best if 2 * best >= limit else limit


def plan(scene, parameters=None, kinetics="smoothed",
         headroom=simulate_module.FIXED_HEADROOM):
    """Sizes for differentiating `scene` at (concrete) `parameters` (default the scene's).

    `kinetics` "smoothed" or "exact"; `headroom` multiplies the capacity and the event supply
    that `jaxad.simulate` would choose, so that parameters moved by a fit still fit
    (`jaxad.simulate.fixed_for_steps`, the one sizing policy).
    `parameters` may be batched (leaves of shape (R,), as `run_rows` takes them): the sizes
    are then those of the most demanding of them."""
    if kinetics not in ("smoothed", "exact"):
        raise ValueError(f"kinetics = {kinetics!r} is not 'smoothed' or 'exact'")
    parameters = scene.parameters() if parameters is None else parameters
    total = scene.total_steps
    batched = (parameters if any(jnp.ndim(leaf) > 0 for leaf in jax.tree_util.tree_leaves(
        parameters)) else simulate_module.batch_parameters(parameters, 1))
    static = dataclasses.replace(scene.static, chunk_steps=total, events_per_chunk=0,
                                 trajectory_stride_steps=0,
                                 effects=scene.static.effects - {"trajectory"})
    static = dataclasses.replace(
        simulate_module.fixed_for_steps(static, batched, total, headroom), kinetics=kinetics)
    segment = _segment_length(static.pause_window_steps, total)
    segments = max(1, total // segment)
    window_segments = max(1, round(static.pause_window_steps / segment))
    return Plan(static, segment, segments, window_segments)


class DifferentiableRun(eqx.Module):
    """Per-cell statistics of `run_cells`: `velocity_ratio` V/V_H and the smoothed
    `paused_fraction` (B,), and `flags` (B,) the step's error bitmasks."""

    velocity_ratio: jax.Array
    paused_fraction: jax.Array
    flags: jax.Array

    def overflowed(self, run_plan):
        """(B,) bool: the run's sizes were too small (capacity or events); rerun with more
        `headroom`."""
        return (self.flags & step_module.undersized_flags(run_plan.static)) != 0


def _compensated_distance(state):
    """The distance travelled (µm, its compensated sum): the sample at each segment's end."""
    return state.distance_um - state.distance_compensation


def _cell(run_plan, parameters, seed, pause_smoothing_um_per_s, adjoint):
    """One cell's run (`jaxad.simulate.advance_chunk` over the whole run, cut into the plan's
    segments): a `DifferentiableRun` of scalars, differentiable in `parameters`."""
    static = run_plan.static
    hydrodynamic_velocity = parameters.hydrodynamic_velocity_um_per_s()
    final, distances = simulate_module.advance_chunk(
        static, run_plan.steps, simulate_module.initial_state(static, parameters), parameters,
        seed, hydrodynamic_velocity, adjoint=adjoint,
        every=run_plan.segment_steps, record=_compensated_distance)
    velocity = distances[-1] / run_plan.duration_s
    windows = run_plan.segments // run_plan.window_segments
    boundaries = jnp.concatenate([jnp.zeros((1,), distances.dtype),
                                  distances[run_plan.window_segments - 1::run_plan.window_segments]
                                  [:windows]])
    window_time = run_plan.window_segments * run_plan.segment_steps * static.dt_s
    window_velocity = pauses.window_velocity_um_per_s(jnp.diff(boundaries), window_time)
    paused_fraction = pauses.paused_fraction(window_velocity, parameters.pause_threshold_um_per_s,
                                             pause_smoothing_um_per_s)
    return DifferentiableRun(velocity / hydrodynamic_velocity, paused_fraction, final.flags)


@eqx.filter_jit
def _cells(run_plan, parameters, seeds, pause_smoothing_um_per_s, adjoint):
    return jax.vmap(_cell, in_axes=(None, None, 0, None, None))(
        run_plan, parameters, seeds, pause_smoothing_um_per_s, adjoint)


def at_temperature(run_plan, parameters, temperature):
    """`parameters` (batched or not) with `smoothing_temperature` = `temperature` (units of
    integrated hazard; a float or a traced scalar, in `run_plan`'s dtype), the T of the
    smoothed kinetics (`jaxad.kinetics_modes.kinetics_for`); the exact kinetics reads none."""
    current = parameters.smoothing_temperature
    return eqx.tree_at(lambda p: p.smoothing_temperature, parameters, jnp.broadcast_to(
        jnp.asarray(temperature, run_plan.static.dtype), jnp.shape(current)))


DEFAULT_TEMPERATURE = 0.1
"""Default smoothing temperature (units of integrated hazard); docs/results/gradients.md."""

DEFAULT_PAUSE_SMOOTHING_UM_PER_S = 0.25
"""Default width s of the smoothed pause indicator σ((threshold − v)/s), µm/s."""


def run_cells(run_plan, parameters, seeds, temperature=DEFAULT_TEMPERATURE,
              pause_smoothing_um_per_s=DEFAULT_PAUSE_SMOOTHING_UM_PER_S,
              adjoint: Adjoint = CHECKPOINTED):
    """Run one cell per seed at the same `parameters` (unbatched leaves); a `DifferentiableRun`.

    Differentiable in `parameters` (and `temperature`); jit-compiled once per plan and
    `adjoint` (`jaxad.simulate.scan`: `CheckpointedGradients()`, the default, for gradients in
    memory ∝ segments; `NoGradients()` for a forward run that is never differentiated)."""
    seeds = jnp.asarray(np.asarray(seeds, np.uint32))
    return _cells(run_plan, at_temperature(run_plan, parameters, temperature), seeds,
                  pause_smoothing_um_per_s, adjoint)


@eqx.filter_jit
def _row_cells(run_plan, parameters, seeds, pause_smoothing_um_per_s, adjoint):
    per_row = jax.vmap(_cell, in_axes=(None, None, 0, None, None))
    return jax.vmap(per_row, in_axes=(None, 0, None, None, None))(
        run_plan, parameters, seeds, pause_smoothing_um_per_s, adjoint)


def run_rows(run_plan, parameters, seeds, temperature=DEFAULT_TEMPERATURE,
             pause_smoothing_um_per_s=DEFAULT_PAUSE_SMOOTHING_UM_PER_S,
             adjoint: Adjoint = CHECKPOINTED):
    """`run_cells` for R parameter sets at once: `parameters` batched (every leaf of shape
    (R,)), one cell per (set, seed); a `DifferentiableRun` whose fields are (R, len(seeds)).
    The same seed gives the same random numbers in every set (common random numbers); `seeds`
    may be a (traced) uint32 array; `adjoint` as in `run_cells`."""
    seeds = seeds if isinstance(seeds, jax.Array) else jnp.asarray(np.asarray(seeds, np.uint32))
    return _row_cells(run_plan, at_temperature(run_plan, parameters, temperature), seeds,
                      pause_smoothing_um_per_s, adjoint)


FORWARD_MODE_MAX_PARAMETERS = 2
"""`value_and_gradient` and `jacobian` differentiate in forward mode (one tangent per parameter,
pushed through the run with the primal: no recomputation, memory of a forward run) up to this many
parameters, in reverse mode (the checkpointed backward sweep) beyond. Measured on the two-receptor
benchmark (batch 16, 2000 steps, one process; docs/results/gradients.md, "Where the gradient's time
goes"): forward mode costs 3.4× the forward for one parameter and 6.2× for three, reverse mode 4.8×
and 5.2×; at two they tie (about 5×), and forward mode keeps less memory."""


def _uses_forward_mode(values):
    return jnp.size(values) <= FORWARD_MODE_MAX_PARAMETERS


def value_and_gradient(function, values):
    """(function(values), ∇function(values), aux) for a scalar `function` of a 1-d array
    `values` that returns (scalar, aux); forward or reverse mode by the number of values
    (`FORWARD_MODE_MAX_PARAMETERS`). The gradient has the dtype and shape of `values`."""
    if not _uses_forward_mode(values):
        (value, aux), gradient = jax.value_and_grad(function, has_aux=True)(values)
        return value, gradient, aux
    basis = jnp.eye(jnp.size(values), dtype=values.dtype)
    value, gradient, aux = jax.vmap(
        lambda tangent: jax.jvp(function, (values,), (tangent,), has_aux=True),
        out_axes=(None, 0, None))(basis)
    return value, gradient, aux


def jacobian(function, values):
    """(∂function/∂values, aux) for `function(values)` → (array, aux), `values` 1-d: forward
    mode (`jax.jacfwd`) up to `FORWARD_MODE_MAX_PARAMETERS` values, reverse mode beyond."""
    transform = jax.jacfwd if _uses_forward_mode(values) else jax.jacrev
    return transform(function, has_aux=True)(values)


def mean_velocity_ratio(scene, parameters, seeds, temperature=DEFAULT_TEMPERATURE,
                        run_plan=None):
    """Mean over `seeds` of V/V_H for `scene` at `parameters`, differentiable (`jax.grad`).

    `run_plan` defaults to `plan(scene)` (sized at the scene's own values); a run whose sizes
    overflowed raises at run time (`equinox.error_if`), never returns a silent value."""
    run_plan = plan(scene) if run_plan is None else run_plan
    run = run_cells(run_plan, parameters, seeds, temperature)
    ratio = jnp.mean(run.velocity_ratio)
    return eqx.error_if(ratio, jnp.any(run.overflowed(run_plan)),
                        "differentiable run overflowed its capacity or events: plan with more "
                        "headroom")
