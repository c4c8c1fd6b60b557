"""The plan of a sweep (`make_plan`): per time-step group, capacity buckets of cells of similar
bond need with sizes fixed for all their chunks, and equal chunks sized to the memory limit;
the memory estimates behind it, and the progress estimate's cost of each chunk.
"""

import dataclasses
import os
from collections.abc import Iterable, Sequence

import numpy as np

from ..scene import Scene, SceneError, StaticConfig
from ..simulate import sized_static
from ..simulate.inputs import host_rows
from ..state import Parameters, make_parameters
from .document import parse_point
from .spec import Sweep

DEFAULT_CHUNK_CELLS = 256
"""Cells per chunk unless memory asks for fewer: past ~128 cells per CPU device the throughput
per cell no longer grows (docs/results/performance.md, "Throughput by batch"), and smaller
chunks resume at a finer grain."""
MIN_CHUNK_CELLS = 8
"""The smallest chunk a sweep may need memory for (`SweepTooLarge` below it)."""
AUTOMATIC_BUCKETS = 4
"""Most capacity buckets per time-step group when `[sweep] capacity_buckets = 0`."""
BUCKET_CELL_STEPS = 5e7
"""Cell-steps of work per automatic capacity bucket: about a minute at 1e6 cell-steps/s."""
SAFETY_FACTOR = 4.0
"""Working memory of a compiled chunk per byte of cell state (scan carry, step temporaries,
double buffering), a deliberate overestimate."""


def point_parameters(sweep: Sweep, points: Sequence[int]) -> Parameters:
    """The physical parameters of some grid points.

    Arguments: `sweep` the sweep; `points` the points' indices (C order over the axes).
    Returns: their `Parameters` (code units), stacked along a leading batch axis."""
    values = [parse_point(sweep.point_document(int(p))).value_dict() for p in points]
    return make_parameters(_stack(values), sweep.scene.static.dtype)


def _stack(dicts):
    """Nested dicts of numbers stacked leaf by leaf into float64 arrays."""
    if isinstance(dicts[0], dict):
        return {key: _stack([d[key] for d in dicts]) for key in dicts[0]}
    return np.asarray(dicts, np.float64)


def bond_need(static: StaticConfig, parameters: Parameters) -> np.ndarray:
    """Relative estimate of the bonds a cell needs (a sorting key, not a count): Σ over species
    of the limiting density (1/µm²) × k_f0 / (k_f0 + k_r0), the fraction of reachable
    molecules bound at equilibrium without force (Bell 1978).

    Arguments: `static` the scene's config (its species); `parameters` batched over cells.
    Returns: the estimate per cell (1/µm²)."""
    need = 0.0
    for name, side in static.species:
        species = parameters.species[name]
        on = np.asarray(species.unstressed_on_rate_per_s, np.float64)
        off = np.asarray(species.unstressed_off_rate_per_s, np.float64)
        need = need + np.asarray(species.limiting_density_per_um2(side), np.float64) * (
            on / np.maximum(on + off, 1e-30))
    return np.broadcast_to(need, np.shape(parameters.radius_um))


def _sizes(base, sized):
    """The static fields `sized` changed from `base`, as JSON-ready values."""
    return {field.name: getattr(sized, field.name) for field in dataclasses.fields(base)
            if getattr(sized, field.name) != getattr(base, field.name)}


def cell_bytes(static: StaticConfig, total_steps: int) -> float:
    """Estimated memory one cell needs while its chunk runs: bond slots and event uniforms on
    the device (× `SAFETY_FACTOR`), its trajectory on device and host, and its results.

    Arguments: `static` the config it runs (its sizes); `total_steps` the steps of its run.
    Returns: the estimate in bytes."""
    itemsize = 8 if static.precision == "float64" else 4
    species = len(static.species)
    slots = sum(static.capacities.values())
    state = (slots * 9 + species * max(static.events_per_chunk, 64) * 5) * itemsize
    trajectory = 0
    if static.trajectory_stride_steps:
        fields = 2 + species
        samples = total_steps // static.trajectory_stride_steps + 1
        per_chunk = static.chunk_steps // static.trajectory_stride_steps + 1
        trajectory = fields * (per_chunk * itemsize * SAFETY_FACTOR + samples * 8 * 3)
    return SAFETY_FACTOR * state + trajectory + result_bytes(static, total_steps)


def result_bytes(static: StaticConfig, total_steps: int) -> float:
    """Bytes of one cell's results in memory (float64 scalars, histogram, trajectory).

    Arguments: as `cell_bytes`. Returns: the bytes."""
    samples = (total_steps // static.trajectory_stride_steps + 1
               if static.trajectory_stride_steps else 0)
    return 8 * (16 + 6 * len(static.species) + static.histogram_bins
                + samples * (2 + len(static.species)))


def memory_limit_bytes(sweep: Sweep) -> float:
    """The memory a sweep may use: `[sweep] memory_limit_gb`, or a quarter of this machine's
    (4 GB where that cannot be read).

    Arguments: `sweep` the sweep. Returns: the limit in bytes."""
    if sweep.memory_limit_gb > 0:
        return sweep.memory_limit_gb * 1e9
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 4
    except (ValueError, OSError, AttributeError):
        return 4e9


class SweepTooLarge(SceneError):
    """The sweep's estimated memory exceeds the limit (`[sweep] memory_limit_gb`)."""


def make_plan(sweep: Sweep, cells: Sequence[int] | None = None) -> dict:
    """Per time-step group, buckets of similar bond need, their fixed sizes (and dt), and equal
    chunks (module docstring), of every cell or of the cell numbers `cells` (point · seeds + s:
    an adaptive round's, `jaxad.adaptive`).

    Refuses (`SweepTooLarge`) before anything runs when even a chunk of `MIN_CHUNK_CELLS`
    cells, the requested `chunk_cells`, or the assembled dataset would exceed the memory limit.

    Arguments: `sweep` the sweep; `cells` the cell numbers to plan (None: every cell).
    Returns: the plan, a JSON-ready dict (its `buckets` and `chunks`), stored in the manifest.
    """
    scene, seeds = sweep.scene, sweep.seeds
    cells = np.arange(sweep.cells) if cells is None else np.unique(np.asarray(cells, np.int64))
    points = np.unique(cells // seeds)
    parameters = point_parameters(sweep, points)
    overall = sized_static(scene, parameters)
    limit, steps = memory_limit_bytes(sweep), scene.total_steps
    per_cell = cell_bytes(overall, steps)
    _refuse_if_too_large(sweep, per_cell, result_bytes(overall, steps), limit)
    chunk_cells = sweep.chunk_cells or min(DEFAULT_CHUNK_CELLS, int(limit // per_cell))
    need = bond_need(scene.static, parameters)
    time_steps = sweep.point_time_steps()[points]
    buckets, chunks = [], []
    for dt in sorted(set(time_steps.tolist()), reverse=True):
        group_scene = sweep.scene_at(dt)
        group = np.flatnonzero(time_steps == dt)  # positions in `points`
        order = points[group[np.argsort(need[group], kind="stable")]]
        rank = np.full(sweep.points, len(order))
        rank[order] = np.arange(len(order))
        group_cells = cells[rank[cells // seeds] < len(order)]
        group_cells = group_cells[np.lexsort((group_cells % seeds, rank[group_cells // seeds]))]
        wanted = sweep.capacity_buckets or _automatic_buckets(len(group_cells)
                                                              * group_scene.total_steps)
        for bucket_cells in np.array_split(group_cells,
                                           min(wanted, -(-len(group_cells) // chunk_cells))):
            rows = np.searchsorted(points, np.unique(bucket_cells // seeds))
            sized = sized_static(group_scene, host_rows(parameters, rows))
            pieces = np.array_split(bucket_cells, -(-len(bucket_cells) // chunk_cells))
            chunks += [{"bucket": len(buckets), "cells": [int(c) for c in piece]}
                       for piece in pieces]
            buckets.append({"dt_s": dt, "sizes": _sizes(group_scene.static, sized),
                            "chunk_size": len(pieces[0]), "cells": int(len(bucket_cells))})
    return {"chunk_cells": int(chunk_cells), "buckets": buckets, "chunks": chunks,
            "estimated_bytes_per_cell": float(per_cell)}


def _automatic_buckets(cell_steps):
    """Up to `AUTOMATIC_BUCKETS`, one per `BUCKET_CELL_STEPS` of a group's `cell_steps`: each
    bucket compiles its own program (about 15 s on 2 CPU cores), which pays only when its run
    time is longer."""
    return int(max(1, min(AUTOMATIC_BUCKETS, cell_steps // BUCKET_CELL_STEPS)))


def _refuse_if_too_large(sweep, per_cell, result_per_cell, limit):
    """`SweepTooLarge` where a smallest chunk, the requested chunk or the dataset would
    exceed `limit` bytes (`per_cell`, `result_per_cell`: a cell's bytes while it runs and
    of its results)."""
    gigabytes = lambda b: f"{b / 1e9:.3g} GB"  # noqa: E731
    if per_cell * MIN_CHUNK_CELLS > limit:
        raise SweepTooLarge(
            f"a chunk of {MIN_CHUNK_CELLS} cells needs about {gigabytes(per_cell * 8)}, over "
            f"the memory limit of {gigabytes(limit)}; record fewer trajectory samples, "
            "shorten the run, or raise sweep.memory_limit_gb")
    if sweep.chunk_cells and sweep.chunk_cells * per_cell > limit:
        raise SweepTooLarge(
            f"sweep.chunk_cells = {sweep.chunk_cells} needs about "
            f"{gigabytes(sweep.chunk_cells * per_cell)}, over the memory limit of "
            f"{gigabytes(limit)}; allowed [1, {int(limit // per_cell)}]")
    dataset = 3 * result_per_cell * sweep.cells
    if dataset > limit:
        raise SweepTooLarge(
            f"the sweep's {sweep.cells} cells make a dataset of about {gigabytes(dataset)} to "
            f"assemble, over the memory limit of {gigabytes(limit)}; sweep fewer points or "
            "seeds, or raise sweep.memory_limit_gb")



def bucket_scene(sweep: Sweep, bucket: dict) -> Scene:
    """The scene a bucket of a plan runs: its time-step group's dt and its sizes.

    Arguments: `sweep` the sweep; `bucket` one of the plan's `buckets`. Returns: the `Scene`."""
    return sweep.scene_at(bucket["dt_s"]).with_static(**bucket["sizes"])


ETA_SLOTS_PER_CELL = 5
"""The progress estimate's per-cell cost of a step, in bond slots' worth: about 150 ns of
per-cell work against about 30 ns per slot (docs/results/performance.md, "At the calibrated
defaults")."""


def chunk_work(sweep: Sweep, plan: dict, indices: Iterable[int]) -> dict[int, float]:
    """The progress estimate's cost of each chunk: cell-steps × (the bucket's bond slots +
    `ETA_SLOTS_PER_CELL`). A chunk at 1000 1/s takes 10× the steps of one at 100 1/s, and a
    dense bucket's slots cost per step, so cells alone would misjudge the remaining time.

    Arguments: `sweep` the sweep; `plan` its plan (`make_plan`); `indices` chunk indices.
    Returns: chunk index → cost (arbitrary units)."""
    scenes = {}
    work = []
    for index in indices:
        chunk = plan["chunks"][index]
        if chunk["bucket"] not in scenes:
            scenes[chunk["bucket"]] = bucket_scene(sweep, plan["buckets"][chunk["bucket"]])
        scene = scenes[chunk["bucket"]]
        slots = sum(scene.static.capacities.values())
        work.append(len(chunk["cells"]) * scene.total_steps * (slots + ETA_SLOTS_PER_CELL))
    return work
