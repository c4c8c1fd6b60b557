"""Adaptive boundary mapping: a sweep that runs only the points and seeds that its
boundaries need, in rounds, into a resumable store, on the lattice of the grid it replaces.

    [sweep]
    mode = "adaptive"
    seeds = 4                        # the cap on seeds per point
    species.selectin.wall_density_per_um2 = {log_from = 1, to = 100, points = 15, with_zero = true}
    species.integrin.wall_density_per_um2 = {log_from = 1, to = 100, points = 15, with_zero = true}
    [sweep.adaptive]                 # optional; the defaults are shown (`OPTIONS`)
    x = "species.selectin.wall_density_per_um2"   # the map's axes (default: the last two)
    y = "species.integrin.wall_density_per_um2"   # boundaries are crossings along y
    start_stride = 8                 # lattice steps between the start points
    start_seeds = 3                  # seeds of a new point (at most `seeds`)
    error_rate = 0.05                # chance that a decided point is in the wrong state
    refine_uncertain = false         # whether points undecided at the cap run their y neighbours

What a round runs follows from the finished rounds' results alone (`jaxad.analysis.refine`, whose
docstring states the rules, the test and its error rate, and the stopping rule). A cell is the
grid's cell: point · seeds + s runs seed `scene.seed + s` with the point's parameters, through
the same plan, buckets and chunks as a grid (`jaxad.sweep.make_plan` of the round's cells), so
its result is the grid's same cell, bit for bit, whatever round or batch it ran in.

Store. `DIR/manifest.json` is the sweep's (`jaxad.sweep.open_store`: scene text, hash, no
plan); round r is a store of its own, `DIR/rounds/round-NNN/` (`manifest.json` with its cells
and plan, `chunks/` as a grid's, every chunk hashed and checkpointed alike). A rerun replays
the finished rounds from their files, checks that each stored round holds the cells that the
rounds before it decide (`StoreMismatch` if not, as for a store whose rounds record other rules
than `jaxad.analysis.refine.RULES`), resumes the first unfinished one, and goes on.

The dataset (`assemble`) is laid out as the grid's: every lattice point along the axes, `seed`
up to the cap, NaN in every per-cell variable where a cell did not run (`ran` says which ran),
`seeds_run` per point, and `simulated_cell_seconds` beside `grid_cell_seconds` (the full
grid's). `jaxad.analysis.label_states` and `boundary` see its attr `sweep_mode` "adaptive" and
hand it to `label` and `boundary` here.

Where it lives (this module only gathers the names; nothing in jaxad imports it): the options,
`OPTIONS` (declared with the map in `jaxad.analysis.lattice`), `Options` and `options`, in
`jaxad.sweep.adaptive_options`, which `jaxad.sweep.parse_sweep` checks them with; the rounds,
`design`, `with_adaptive_mode`, `round_path`, `run` and `assemble`, in `jaxad.sweep.rounds`,
which `jaxad.sweep.run` and `jaxad.sweep.assemble` hand an adaptive sweep to; the dataset's
`label`, `boundary`, `replayed` and `compare` in `jaxad.analysis.lattice`, which
`jaxad.analysis.label_states` and `boundary` hand an adaptive dataset to; the decisions in
`jaxad.analysis.refine`.
"""

from .analysis.lattice import OPTIONS, boundary, compare, label, replayed
from .sweep.adaptive_options import Options, options
from .sweep.rounds import assemble, design, round_path, run, with_adaptive_mode

__all__ = [
    "OPTIONS", "Options", "assemble", "boundary", "compare", "design", "label", "options",
    "replayed", "round_path", "run", "with_adaptive_mode",
]
