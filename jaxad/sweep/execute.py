"""Running a sweep's chunks into its store: one chunk as one batched `simulate` call with its
bucket's fixed sizes, its record (hash, wall and compile seconds) written after its file, and
the pending chunks of a plan one after another here or as Dask tasks (`jaxad.sweep.cluster`).
A grid's plan and each adaptive round's run through `run_chunks` (`jaxad.sweep.run`).
"""

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import jax
import numpy as np

from ..checkpoint import Checkpoint, canonical_json
from ..progress import SweepProgress
from ..simulate import simulate
from ..simulate.inputs import host_rows
from .cluster import run_on_dask
from .plan import bucket_scene, chunk_work, point_parameters
from .spec import Sweep
from .store import (
    checkpoint_path,
    chunk_done,
    chunk_paths,
    file_sha256,
    stored_sweep,
    write_json,
    write_netcdf,
)
from .variables import chunk_dataset

if TYPE_CHECKING:  # xarray is imported where it is used
    import xarray as xr

Progress = bool | Callable[[int, int], None]
"""A run's progress over steps, as `jaxad.simulate` takes it: shown on stderr (True), not
(False), or a callback `(done_steps, total_steps)`."""

_COMPILE_SECONDS = [0.0]
"""XLA compile seconds counted in this process so far (`_listen_for_compiles`)."""


def _count_compile_time(event, duration, **_):
    if event.startswith("/jax/core/compile/"):
        _COMPILE_SECONDS[0] += duration


def _listen_for_compiles():
    """Count compile seconds from now on (once per process)."""
    if not getattr(_listen_for_compiles, "done", False):
        jax.monitoring.register_event_duration_secs_listener(_count_compile_time)
        _listen_for_compiles.done = True


def run_chunk(sweep: Sweep, plan: dict, index: int, progress: Progress = False,
              checkpoint: str | Path | Checkpoint | None = None) -> "xr.Dataset":
    """Run one chunk of a plan.

    Arguments: `sweep` the sweep; `plan` its plan (`make_plan`); `index` the chunk's;
    `progress` `jaxad.simulate`'s (`Progress`); `checkpoint` `jaxad.simulate`'s, a file to
    save the running chunk to and resume it from.
    Returns: the chunk's results as an `xarray.Dataset` over `cell`."""
    chunk = plan["chunks"][index]
    bucket = plan["buckets"][chunk["bucket"]]
    cells = np.asarray(chunk["cells"], np.int64)
    padded = np.concatenate([cells, np.full(bucket["chunk_size"] - len(cells), cells[-1])])
    scene = bucket_scene(sweep, bucket)
    points, rows = np.unique(padded // sweep.seeds, return_inverse=True)
    result = simulate(scene, host_rows(point_parameters(sweep, points), rows),
                      sweep.scene.seed + padded % sweep.seeds, progress=progress,
                      fixed_sizes=True, checkpoint=checkpoint)
    return chunk_dataset(result, cells)


_PROGRAMS_RUN = set()
"""`_program_key`s of the buckets whose chunk program this process has run (and compiled)."""


def _program_key(sweep, bucket):
    """What a bucket's compiled program depends on: the sweep, its dt, sizes and chunk size."""
    return canonical_json([sweep.digest(), bucket])


def run_stored_chunk(out: str | Path, index: int, progress: Progress = False) -> dict:
    """Run one chunk of a store unless it is done: the unit of work of a Dask task.

    Arguments: `out` the store's folder; `index` the chunk's; `progress` its progress over
    steps (`run_chunk`).
    Returns: its record (a dict with the wall and compile seconds)."""
    _listen_for_compiles()
    data, record = chunk_paths(out, index)
    if chunk_done(out, index):
        return json.loads(record.read_text())
    manifest, sweep = stored_sweep(out)
    started, compiled = time.perf_counter(), _COMPILE_SECONDS[0]
    checkpoint = Checkpoint(checkpoint_path(out, index))
    dataset = run_chunk(sweep, manifest["plan"], index, progress, checkpoint)
    write_netcdf(dataset, data)
    info = {"bytes": data.stat().st_size, "sha256": file_sha256(data),
            "cells": int(dataset.sizes["cell"]), "devices": jax.device_count(),
            "cell_seconds": int(dataset.sizes["cell"]) * sweep.scene.duration_s,
            "wall_time_s": time.perf_counter() - started,
            "compile_time_s": _COMPILE_SECONDS[0] - compiled,
            "resumed_share": checkpoint.resumed_share}
    write_json(record, info)
    checkpoint.discard()
    plan = manifest["plan"]
    _PROGRAMS_RUN.add(_program_key(sweep, plan["buckets"][plan["chunks"][index]["bucket"]]))
    return info


def run_chunks(sweep: Sweep, out: str | Path, plan: dict, progress: bool = True,
               scheduler: object = None, stream: TextIO | None = None,
               header: str = "[jaxad sweep]") -> None:
    """Run every chunk of a plan not yet done in a store.

    Arguments: `sweep` the sweep; `out` the store's folder, whose manifest holds `plan` and the
    text of `sweep`; `plan` the plan (`make_plan`); `progress`, `scheduler` and `stream` as
    `jaxad.sweep.run`'s; `header` the progress line's start."""
    stream = sys.stderr if stream is None else stream
    chunks = plan["chunks"]
    pending = [i for i in range(len(chunks)) if not chunk_done(out, i)]
    work = dict(zip(pending, chunk_work(sweep, plan, pending), strict=True))
    done_cells = sum(len(chunks[i]["cells"]) for i in range(len(chunks)) if i not in work)
    bar = SweepProgress(len(chunks), sum(len(chunk["cells"]) for chunk in chunks),
                        sum(work.values()), stream, progress,
                        done_chunks=len(chunks) - len(pending), done_cells=done_cells,
                        buckets=[chunks[i]["bucket"] for i in pending if _program_key(
                            sweep, plan["buckets"][chunks[i]["bucket"]]) not in _PROGRAMS_RUN])
    if progress:
        stream.write(f"{header} in {len(chunks)} chunks of {len(plan['buckets'])} capacity "
                     f"bucket(s); {len(chunks) - len(pending)} already done\n")
    if scheduler is None:
        for index in pending:
            bucket = chunks[index]["bucket"]
            bar.chunk_started(len(chunks[index]["cells"]), bucket)
            within = bar.within_chunk(work[index]) if progress else False
            bar.chunk_done(run_stored_chunk(out, index, within), work[index], bucket)
    else:
        run_on_dask(scheduler, run_stored_chunk, out, work, bar,
                    {index: chunks[index]["bucket"] for index in pending})
