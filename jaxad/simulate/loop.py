"""The host loop of a run: input checks, sizing, the batch cut over devices, chunks grown in
place where a cell overflows, checkpoints between chunks, progress, and the result
(`jaxad.simulate`).
"""

import time

import jax
import numpy as np

from .. import __version__
from ..checkpoint import Checkpoint, fingerprint
from ..progress import Callback, Progress
from ..scene import StaticConfig
from ..state import EVENT_FIELDS
from ..validation import validate_scene
from . import growth
from .devices import DeviceBatch, place
from .inputs import as_batch, batch_size, checked_parameters, checked_seeds
from .result import SimulationResult, make_result
from .scan import with_events, without_events
from .sizing import sized_for_steps
from .totals import Resumable, RunOutcome, RunTotals

CHECKPOINT_FORMAT = 3
"""Version of what `run_batch` saves in a checkpoint (a `Resumable`); part of the checkpoint's
fingerprint, so that a file of another format is set aside, never loaded."""


def simulate(scene, parameters=None, seeds=None, progress=False, fixed_sizes: bool = False,
             checkpoint=None) -> SimulationResult:
    """Run `scene` for `scene.duration_s` on one cell or a batch; returns `SimulationResult`.

    `parameters`: a `jaxad.state.Parameters` (default `scene.parameters()`), its leaves scalars
    or arrays with one leading batch axis. `seeds`: integers, one per cell (`jaxad.simulate`,
    "Seeds"). `progress`: report progress on stderr (off by default in Python;
    `jaxad.progress`), or a callable `report(done_steps, total_steps)` called after every chunk
    of steps. A float64 scene runs inside `jax.enable_x64(True)`, which it leaves as it found
    it. `fixed_sizes`: start with `scene.static`'s sizes as given (from `sized_static` over a
    larger set of cells, so that several batches share one compiled program, as `jaxad.sweep`
    does) instead of sizing them for this batch; they still grow in place where a cell
    overflows. `checkpoint`: a file path (or a `jaxad.checkpoint.Checkpoint`) where a long run
    saves its state every `jaxad.checkpoint.CHECKPOINT_INTERVAL_S` of wall time; rerun with
    the same arguments after an interruption, it resumes from there and gives the
    uninterrupted result. The caller removes the file when it has kept the result
    (`Checkpoint.discard`). Bad input (a non-finite or out-of-range parameter, mismatched
    batch sizes, bad seeds, a scene changed in Python beyond a scene file's ranges) raises
    `ParameterError` before anything runs (`jaxad.validation`).
    """
    return in_precision(scene, _simulate, scene, parameters, seeds, progress, fixed_sizes,
                        checkpoint)


def sized_static(scene, parameters) -> StaticConfig:
    """The static config (capacity, formations per step, events per chunk, chunk length) that
    `simulate` would choose for the batch `parameters` (leaves with a leading batch axis)."""
    return in_precision(scene, lambda: sized_for_steps(
        scene.static, as_batch(scene, parameters, batch_size(parameters) or 1),
        scene.total_steps))


def in_precision(scene, function, *arguments):
    """`function(*arguments)`, inside `jax.enable_x64(True)` for a float64 scene (which leaves
    the flag as it found it)."""
    if scene.static.precision == "float64":
        with jax.enable_x64(True):
            return function(*arguments)
    return function(*arguments)


def _simulate(scene, parameters, seeds, progress, fixed_sizes=False, checkpoint=None):
    validate_scene(scene)
    parameters = checked_parameters(scene, parameters)
    seeds = checked_seeds(seeds, scene, batch_size(parameters))
    cells = len(seeds)
    parameters = as_batch(scene, parameters, cells)
    total_steps = scene.total_steps
    started = time.perf_counter()
    progress_bar = (Callback(progress, total_steps) if callable(progress)
                    else Progress(total_steps, scene.static.dt_s, cells, progress))
    static = scene.static if fixed_sizes else sized_for_steps(scene.static, parameters, total_steps)
    if checkpoint is not None and not isinstance(checkpoint, Checkpoint):
        checkpoint = Checkpoint(checkpoint)
    outcome = run_batch(static, parameters, seeds, total_steps, progress_bar, checkpoint)
    progress_bar.close()
    return make_result(scene, outcome, time.perf_counter() - started)


def run_batch(static: StaticConfig, parameters, seeds: np.ndarray, total_steps: int, progress,
              checkpoint: Checkpoint | None = None) -> RunOutcome:
    """Run a batch from `static`'s sizes for `total_steps` steps, grown in place where a cell
    overflows (`growth.advance_growing`), cut over devices (`jaxad.simulate.devices`);
    returns its `RunOutcome`. `progress`: an object with `update(done_steps)`, called after
    every chunk. `checkpoint`: a `jaxad.checkpoint.Checkpoint` to resume from and to save to
    between chunks (every cell's state and the totals so far), or None.
    """
    identity = checkpoint and fingerprint(
        CHECKPOINT_FORMAT, static, seeds, total_steps, __version__,
        *[np.asarray(leaf) for leaf in jax.tree_util.tree_leaves(parameters)])
    resumed = _resumed(checkpoint, identity, total_steps)
    if resumed:
        static, totals = resumed.static, resumed.totals
        batch = place(static, parameters, seeds,
                      with_events(resumed.state, _zero_events(static, len(seeds))))
    else:
        totals = RunTotals.zeros(static, len(seeds))
        batch = place(static, parameters, seeds)
    while totals.done_steps < total_steps:
        steps = min(static.chunk_steps, total_steps - totals.done_steps)
        chunk = growth.advance_growing(static, steps, batch, totals.flags,
                                       growth.MAX_GROWTHS - totals.growths)
        static, batch = chunk.static, chunk.batch
        totals = totals.after_chunk(
            steps, static.trajectory_stride_steps,
            batch.gathered([state.reducers for state in batch.states]), chunk.flags,
            chunk.triggered, chunk.growths,
            batch.gathered(chunk.records) if chunk.records[0] is not None else None)
        if checkpoint and totals.done_steps < total_steps and checkpoint.due():
            state = batch.gathered([without_events(state) for state in batch.states])
            checkpoint.save(identity, Resumable(static=static, totals=totals, state=state))
        progress.update(totals.done_steps)
    return _outcome(static, seeds, totals, batch)


def _resumed(checkpoint, identity, total_steps) -> Resumable | None:
    """The checkpoint's `Resumable` for `identity`, announced, or None."""
    resumed = checkpoint and checkpoint.load(identity)
    if not resumed:
        return None
    done = resumed.totals.done_steps
    checkpoint.say(f"resuming from checkpoint {checkpoint.path} at step {done} of {total_steps}")
    checkpoint.resumed_share = done / total_steps
    return resumed


def _outcome(static, seeds, totals, batch: DeviceBatch) -> RunOutcome:
    """The `RunOutcome` of a batch whose last chunk has run."""
    final = batch.gathered(batch.states)
    return RunOutcome(
        static=static, seeds=seeds, totals=totals,
        distance_um=(np.asarray(final.distance_um, np.float64)
                     - np.asarray(final.distance_compensation, np.float64)),
        flags=np.asarray(final.flags, np.int64),
        first_nonfinite_step=np.asarray(final.first_nonfinite_step, np.int64),
        hydrodynamic_velocity_um_per_s=np.asarray(
            batch.gather([part.hydrodynamic_velocity for part in batch.slices]), np.float64))


def _zero_events(static, cells):
    """Zeroed pre-drawn events of `static`'s size for `cells` cells, by species name: what a
    resumed batch holds until the next chunk draws its own (`draw_events`)."""
    return {name: np.zeros((cells, static.events_per_chunk, EVENT_FIELDS), static.dtype)
            for name in static.species_names}
