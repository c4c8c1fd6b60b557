"""Runs: a chunked `lax.scan` of the step, vmapped over cells, with host-side growth of the
bond capacity where it overflows (layer 5).

`simulate(scene)` runs the scene's one cell; `simulate(scene, parameters, seeds)` runs a batch
(every leaf of `parameters` with a leading batch axis, or scalars broadcast to `len(seeds)`)
as one compiled program. Chunks of `chunk_steps` steps are jitted once per (static config,
chunk length) and called from a host loop, which sums the chunk reducers in float64, checks
the error bitmask and, with `progress=True` (the CLI's default), reports progress on stderr for
runs longer than a few seconds (`jaxad.progress`).

Seeds. Cell i of a batch uses the integer `seeds[i]` (default `scene.seed + i`). Its key is
`jax.random.key(seed)`; species s (index in `jaxad.state.SPECIES`) draws from
`fold_in(key, s + 1)`, and its n-th formation event from `fold_in(species key, n)`: five
uniforms (the Exp(1) hazard gap before it, piece, position, angle, and the Exp(1) lifetime
hazard of the bond it makes). Breakage needs no other random number. So a cell's result depends
only on its seed and parameters: not on batch size, position in the batch, chunk length or
capacity (up to float rounding of sums over slots). The uniforms are drawn in float32 in both
precisions (`EVENT_UNIFORM_DTYPE`), so a float64 run of a seed sees the same events as the
float32 run and the two differ only by arithmetic: precision is compared per seed, paired.

Sizes. Before a run, `sized_for_steps` estimates the bonds each species holds (twice the
molecules of its full contact disk), bounds the formations per step and the pre-drawn events
per chunk (at most `EVENTS_PER_CHUNK_START_CAP` to start), and shrinks each species' capacity
to its estimate where that is below the scene's (fewer slots, less work per step); growth in
place enlarges the capacity of a species, or the event supply, where a cell needs more. A run
that cannot grow (`jaxad.differentiable`) takes `fixed_for_steps`: the same sizes for the whole
run, times a headroom, to powers of two.

Overflow: growth in place. After every chunk the host reads the cells' bitmasks. When a cell
newly says that a formation found no free slot, or that the chunk's pre-drawn events ran out,
the chunk is repeated for the whole batch from the state it started from, with every cell's
bond arrays of the species that overflowed padded by empty slots (as many as the chunk's lost
formations say were missing, `missing_slots`, at least a third more, to a size of
`capacity_ladder`), or twice the events per chunk; the run then goes on at the larger sizes.
Nothing was lost before that chunk and slots are filled first-free, so the repeated run is the
run a larger capacity would have made from the start (up to float rounding of sums over
slots). Each growth costs one chunk and one compilation, where a rerun from t = 0 of the few
cells that overflowed would pay a small batch's per-step overhead for the whole run. At most
`MAX_GROWTHS` growths per run; `SimulationResult.capacity_growths` counts the growths each
cell triggered, `.capacity` is the final size (of the species with the most slots), and `.overflow`
is true only where a loss could not be avoided.

One scan. A chunk is `advance_chunk`: `scan_steps` of the step, cut into segments (the
trajectory's stride here) with a sample at each segment's end. The differentiable run
(`jaxad.differentiable`) calls the same function for its whole run with the gradient option
`adjoint=CheckpointedGradients()` (each segment and step under `jax.checkpoint`, the events
out of the carry, `without_events`); the chunks here take `NoGradients()`.

Modules: `loop` (the host loop, checkpoints between chunks), `chunk` (the compiled chunk
program), `scan` (the scan of steps and its gradient option), `sizing` (sizes before a run),
`growth` (growth in place), `devices` (the batch cut over devices), `inputs` (checks of the
input), `totals` (the run's host-side state as typed records) and `result`
(`SimulationResult`).
"""

from .chunk import (
    EVENT_UNIFORM_DTYPE,
    TrajectorySample,
    advance_chunk,
    advance_chunk_batched,
    draw_events,
    empty_reducers,
    hydrodynamic_velocity_batched,
    initial_state,
    initial_state_batched,
    open_window_kept,
    trajectory_sample,
)
from .growth import MAX_CAPACITY, MAX_GROWTHS, capacity_ladder, missing_slots
from .inputs import as_batch, batch_parameters
from .loop import simulate, sized_static
from .result import SimulationResult
from .scan import (
    NO_GRADIENTS,
    Adjoint,
    CheckpointedGradients,
    NoGradients,
    events_of,
    scan_steps,
    with_events,
    without_events,
)
from .sizing import (
    CAPACITY_HEADROOM,
    EVENTS_PER_CHUNK_START_CAP,
    FIXED_HEADROOM,
    SLIP_SPEED_MARGIN,
    even_chunk_steps,
    fixed_for_steps,
    sized_for_steps,
)

__all__ = [
    "CAPACITY_HEADROOM", "EVENTS_PER_CHUNK_START_CAP", "EVENT_UNIFORM_DTYPE", "FIXED_HEADROOM",
    "MAX_CAPACITY", "MAX_GROWTHS", "NO_GRADIENTS", "SLIP_SPEED_MARGIN", "Adjoint",
    "CheckpointedGradients", "NoGradients", "SimulationResult", "TrajectorySample",
    "advance_chunk", "advance_chunk_batched", "as_batch", "batch_parameters", "capacity_ladder",
    "draw_events", "empty_reducers", "even_chunk_steps", "events_of", "fixed_for_steps",
    "hydrodynamic_velocity_batched", "initial_state", "initial_state_batched", "missing_slots",
    "open_window_kept", "scan_steps", "simulate", "sized_for_steps", "sized_static",
    "trajectory_sample", "with_events", "without_events",
]
