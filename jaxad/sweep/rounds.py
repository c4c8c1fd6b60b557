"""The rounds of an adaptive sweep (`jaxad.adaptive` describes the map, its options, store
and dataset): each round's cells decided by `jaxad.analysis.refine.next_cells` from the
finished rounds' results, run through the grid's plan, store and chunk runner into
`DIR/rounds/round-NNN/`, replayed from their files on a rerun, and assembled into a dataset
laid out as the grid's.
"""

import itertools
import json
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

from ..analysis import axis_positions, log_velocity_ratio, refine
from ..checkpoint import canonical_json
from ..parameters import SceneError
from .adaptive_options import options
from .assembly import grid_dataset, stored_time_steps
from .execute import run_chunks
from .plan import make_plan
from .spec import Sweep, parse_sweep
from .store import (
    STORE_FORMAT,
    StoreMismatch,
    check_planned_time_steps,
    chunk_done,
    open_store,
    read_chunk,
    stored_sweep,
    write_json,
)

if TYPE_CHECKING:  # xarray is imported where it is used
    import xarray as xr


def design(sweep: Sweep) -> refine.Design:
    """The `jaxad.analysis.refine.Design` of an adaptive `sweep`: its lattice, map axes and
    rules."""
    chosen = options(sweep)
    axes = sweep.axes
    map_axes = (chosen.y,) if chosen.x is None else (chosen.x, chosen.y)
    order = tuple(i for i in range(len(axes)) if i not in map_axes) + map_axes
    positions = tuple(axis_positions(np.asarray(axes[i].values), axes[i].log) for i in map_axes)
    if chosen.x is None:
        positions = (np.zeros(1),) + positions
    return refine.Design(shape=sweep.shape, positions=positions, seeds=sweep.seeds, order=order,
                         start_stride=chosen.start_stride, start_seeds=chosen.start_seeds,
                         error_rate=chosen.error_rate,
                         refine_uncertain=chosen.refine_uncertain)


def with_adaptive_mode(text: str) -> str:
    """A sweep scene's text with `mode = "adaptive"` in its `[sweep]` table (unchanged if it
    has it); raises `SceneError` if it has no `[sweep]` header or sets another mode."""
    swept = parse_sweep(text)
    if swept.mode == "adaptive":
        return text
    if "mode" in swept.document["sweep"]:
        raise SceneError(f'[sweep] mode = "{swept.mode}" conflicts with --adaptive; remove it')
    changed, count = re.subn(r"^(\s*\[sweep\][ \t]*(#.*)?)$", r'\1\nmode = "adaptive"', text,
                             count=1, flags=re.MULTILINE)
    if not count:
        raise SceneError("the scene has no [sweep] header line to add mode = \"adaptive\" to")
    return changed


def round_path(out: str | Path, number: int) -> Path:
    """The folder of round `number` of the adaptive store `out`."""
    return Path(out) / "rounds" / f"round-{number:03d}"


def _open_round(sweep, out, number, cells):
    """The manifest of round `number` (created with its plan), checked to hold `cells`."""
    folder = round_path(out, number)
    path = folder / "manifest.json"
    if path.exists():
        manifest = json.loads(path.read_text())
        if _rules(manifest) != refine.RULES:
            raise StoreMismatch(
                f"{folder} was decided by the adaptive rules of version {_rules(manifest)}; "
                f"this jaxad's are version {refine.RULES} (jaxad.analysis.refine.RULES), so the "
                f"store cannot be resumed. Use another folder, or delete {out} to start over; "
                "jaxad.sweep.assemble still reads it as it was run.")
        if manifest["cells"] != [int(c) for c in cells]:
            raise StoreMismatch(
                f"{folder} holds other cells than the rounds before it decide now: the rules "
                f"changed since it ran. Use another folder, or delete {out} to start over.")
        check_planned_time_steps(manifest["plan"], sweep.point_time_steps()[
            np.asarray(cells, np.int64) // sweep.seeds], Path(out), folder)
        return manifest
    (folder / "chunks").mkdir(parents=True, exist_ok=True)
    manifest = {"format": STORE_FORMAT, "sweep_hash": sweep.digest(),
                "scene_text": sweep.text, "identity": json.loads(canonical_json(
                    sweep.identity())), "round": number, "rules": refine.RULES,
                "cells": [int(c) for c in cells],
                "plan": make_plan(sweep, cells)}
    write_json(path, manifest)
    return manifest


def _rules(manifest):
    """The version of the rules that decided a round (`jaxad.analysis.refine.RULES`; 1 before rounds
    recorded it)."""
    return manifest.get("rules", 1)


def _read_round(out, number, manifest):
    """The cells of round `number` (its `manifest`, with the plan) as a dataset over `cell`,
    or None if a chunk is missing."""
    import xarray as xr

    folder = round_path(out, number)
    parts = []
    for index in range(len(manifest["plan"]["chunks"])):
        if not chunk_done(folder, index, delete_incomplete=False):
            return None
        parts.append(read_chunk(folder, index))
    return xr.concat(parts, dim="cell").assign(round=("cell", np.full(
        sum(p.sizes["cell"] for p in parts), number, np.int32)))


class _Results:
    """The results of the finished rounds: floored log10(V/V_H) per (point, seed), NaN where
    not run or invalid, the seeds each point ran, and the cells' datasets."""

    def __init__(self, sweep):
        self.seeds = sweep.seeds
        self.logs = np.full((sweep.points, sweep.seeds), np.nan)
        self.seeds_run = np.zeros(sweep.points, np.int64)
        self.parts = []

    def add(self, cells):
        numbers = cells["cell"].values.astype(np.int64)
        points, seeds = numbers // self.seeds, numbers % self.seeds
        self.logs[points, seeds] = log_velocity_ratio(cells).values
        np.maximum.at(self.seeds_run, points, seeds + 1)
        self.parts.append(cells)

    @property
    def cells(self):
        return int(self.seeds_run.sum())


def _replay(sweep, out, plan_of):
    """Rounds of the store `out`, each decided by `jaxad.analysis.refine.next_cells` from the ones
    before: yields (number, cells, results) with `results` those before it; `plan_of(number,
    cells)` runs (or reads) a round and returns its cells' dataset, or None to stop."""
    layout, results = design(sweep), _Results(sweep)
    for number in itertools.count():
        cells = refine.next_cells(layout, results.logs, results.seeds_run)
        yield number, cells, results
        if not len(cells):
            return
        ran = plan_of(number, cells)
        if ran is None:
            return
        results.add(ran)


def run(sweep: Sweep, out: str | Path, progress: bool = True, scheduler: object = None,
        stream: TextIO | None = None) -> "xr.Dataset":
    """Run the adaptive sweep `sweep` into the store `out` round by round until a round would
    add no cell, resuming a store that holds its finished rounds; returns `assemble(out)`.
    `progress`, `scheduler` (a Dask address, client or cluster: one chunk per task) and
    `stream` as `jaxad.sweep.run`'s; a line per round says what it adds."""
    stream = sys.stderr if stream is None else stream
    open_store(sweep, out)

    def run_round(number, cells):
        manifest = _open_round(sweep, out, number, cells)
        header = _round_header(sweep, number, cells, results)
        run_chunks(sweep, round_path(out, number), manifest["plan"], progress, scheduler,
                        stream, header)
        return _read_round(out, number, manifest)

    for number, cells, results in _replay(sweep, out, run_round):
        if not len(cells) and progress:
            stream.write(f"[jaxad adaptive] done after {number} rounds: {results.cells} cells, "
                         f"{results.cells / sweep.cells:.1%} of the grid's {sweep.cells}\n")
    return assemble(out)


def _round_header(sweep, number, cells, results):
    points = np.unique(cells // sweep.seeds)
    new = int(np.sum(results.seeds_run[points] == 0))
    total = results.cells + len(cells)
    return (f"[jaxad adaptive] round {number}: {len(cells)} cells ({new} new points, "
            f"{len(points) - new} with more seeds; {total} cells in all, "
            f"{total / sweep.cells:.1%} of the grid's {sweep.cells})")


def assemble(out: str | Path) -> "xr.Dataset":
    """The adaptive store `out` as a dataset laid out as the grid's (`jaxad.adaptive`), from
    its finished rounds as they were run. Attrs: `sweep_mode` "adaptive" (not `mode`, which
    scipy's netCDF writer takes for its own), the options (`adaptive_*`), `adaptive_rules` (the
    `jaxad.analysis.refine.RULES` that decided its rounds), `rounds` (finished), `complete` (1
    when the rounds' results ask for no further cell, 0 while it runs or where other rules
    decided it), `simulated_cell_seconds`, `grid_cell_seconds` and `cells_run`. It never
    writes."""
    manifest, sweep = stored_sweep(out)
    results, rules, plans = _Results(sweep), refine.RULES, []
    for number in itertools.count():
        path = round_path(out, number) / "manifest.json"
        if not path.exists():
            break
        round_manifest = json.loads(path.read_text())
        if number == 0:
            rules = _rules(round_manifest)
        cells = _read_round(out, number, round_manifest)
        if cells is None:
            break
        results.add(cells)
        plans.append(round_manifest["plan"])
    if not results.parts:
        raise SceneError(f"{out}: the adaptive sweep has no finished round yet")
    complete = rules == refine.RULES and not len(refine.next_cells(
        design(sweep), results.logs, results.seeds_run))
    return _dataset(sweep, manifest, results, complete, rules,
                    stored_time_steps(plans, sweep))


def _dataset(sweep, manifest, results, complete, rules, time_steps):
    import xarray as xr

    chosen = options(sweep)
    cells = xr.concat(results.parts, dim="cell").sortby("cell")
    cells_run = int(cells.sizes["cell"])
    cells = cells.assign(ran=("cell", np.ones(cells_run, np.int8)))
    cells = cells.reindex(cell=np.arange(sweep.cells), fill_value={"ran": 0, "round": -1})
    cells["ran"].attrs.update(units="1", long_name="the cell ran (adaptive sweep)")
    cells["round"].attrs.update(units="1", long_name="the round the cell ran in (-1: not run)")
    data = grid_dataset(sweep, manifest, cells, time_steps, cells_run)
    names = [axis.name for axis in sweep.axes]
    data["seeds_run"] = (names, results.seeds_run.reshape(sweep.shape).astype(np.int32),
                         {"units": "1", "long_name": "seeds run at the point (0: not run)"})
    data.attrs.update(
        title="jaxad adaptive sweep", sweep_mode="adaptive", rounds=len(results.parts),
        complete=int(complete), cells_run=cells_run, adaptive_rules=rules,
        grid_cell_seconds=sweep.cells * sweep.scene.duration_s,
        adaptive_x="" if chosen.x is None else names[chosen.x], adaptive_y=names[chosen.y],
        adaptive_start_stride=chosen.start_stride, adaptive_start_seeds=chosen.start_seeds,
        adaptive_error_rate=chosen.error_rate,
        adaptive_refine_uncertain=int(chosen.refine_uncertain))
    return data
