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

What a round runs follows from the finished rounds' results alone (`jaxad.refine`, whose
docstring states the rules, the test and its error rate, and the stopping rule). A cell is the
grid's cell: point · seeds + s runs seed `scene.seed + s` with the point's parameters, through
the same plan, buckets and chunks as a grid (`jaxad.sweep.make_plan` of the round's cells), so
its result is the grid's same cell, bit for bit, whatever round or batch it ran in.

Store. `DIR/manifest.json` is the sweep's (`jaxad.sweep.open_store`: scene text, hash, no
plan); round r is a store of its own, `DIR/rounds/round-NNN/` (`manifest.json` with its cells
and plan, `chunks/` as a grid's, every chunk hashed and checkpointed alike). A rerun replays
the finished rounds from their files, checks that each stored round holds the cells that the
rounds before it decide (`StoreMismatch` if not, as for a store whose rounds record other rules
than `jaxad.refine.RULES`), resumes the first unfinished one, and goes on.

The dataset (`assemble`) is laid out as the grid's: every lattice point along the axes, `seed`
up to the cap, NaN in every per-cell variable where a cell did not run (`ran` says which ran),
`seeds_run` per point, and `simulated_cell_seconds` beside `grid_cell_seconds` (the full
grid's). `jaxad.analysis.label_states` and `boundary` see its attr `sweep_mode` "adaptive" and
hand it to `label` and `boundary` here.
"""

import dataclasses
import itertools
import json
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

from . import refine
from . import sweep as grid
from .analysis import STATES, axis_positions, log_velocity_ratio
from .checkpoint import canonical_json
from .parameters import Key, SceneError, check

if TYPE_CHECKING:
    import xarray as xr

OPTIONS = {
    "x": Key("", doc="scene key of the map's x axis (default: the second-to-last axis)"),
    "y": Key("", doc="scene key of the axis the boundaries cross (default: the last axis)"),
    "start_stride": Key(8, low=1, high=1 << 20, doc="lattice steps between start points"),
    "start_seeds": Key(3, low=2, high=1 << 20,
                       doc="seeds of a new point (at most sweep.seeds; default min(3, seeds))"),
    "error_rate": Key(0.05, low=0.0, high=0.5, low_open=True,
                      doc="chance that a decided point is in the wrong state"),
    "refine_uncertain": Key(False, choices=(False, True),
                            doc="whether a point undecided at the cap also has its two lattice "
                                "neighbours along y run"),
}


@dataclasses.dataclass(frozen=True)
class Options:
    """The validated `[sweep.adaptive]` options: `x` and `y` are axis indices (`x` None for a
    sweep of one axis)."""

    x: int | None
    y: int
    start_stride: int
    start_seeds: int
    error_rate: float
    refine_uncertain: bool


def options(sweep: "grid.Sweep") -> Options:
    """The adaptive options of `sweep` (`jaxad.sweep.Sweep`), checked; raises `SceneError`
    naming the key and its allowed values, before anything runs."""
    given = dict(sweep.adaptive)
    unknown = sorted(set(given) - set(OPTIONS))
    if unknown:
        raise SceneError(f"unknown key sweep.adaptive.{unknown[0]}; allowed: "
                         + ", ".join(OPTIONS))
    if sweep.mode != "adaptive":
        raise SceneError('[sweep.adaptive] needs [sweep] mode = "adaptive"')
    if any(isinstance(axis, grid.CaseAxis) for axis in sweep.axes):
        raise SceneError('[sweep] mode = "adaptive" maps a lattice: it needs grid axes, not '
                         "cases")
    if sweep.seeds < 2:
        raise SceneError(f'[sweep] mode = "adaptive" needs seeds >= 2 (the cap on seeds per '
                         f"point, for a confidence interval), got {sweep.seeds}")
    paths = [axis.path for axis in sweep.axes]
    indices = {}
    for name in ("y", "x"):
        value = given.get(name, "")
        if not isinstance(value, str) or (value and value not in paths):
            raise SceneError(f"sweep.adaptive.{name} = {value!r} must be one of the sweep's "
                             "axes: " + ", ".join(paths))
        others = [i for i in range(len(paths)) if i not in indices.values()]
        indices[name] = paths.index(value) if value else (others[-1] if others else None)
    if indices["x"] == indices["y"]:
        raise SceneError(f"sweep.adaptive.x and y name the same axis {paths[indices['y']]}; "
                         "give two different axes")
    numbers = {}
    for name in ("start_stride", "start_seeds", "error_rate"):
        key = OPTIONS[name]
        default = min(3, sweep.seeds) if name == "start_seeds" else key.default
        numbers[name] = check(f"sweep.adaptive.{name}", key, given.get(name, default))
    if numbers["start_seeds"] > sweep.seeds:
        raise SceneError(f"sweep.adaptive.start_seeds = {numbers['start_seeds']} is out of "
                         f"range; allowed [2, {sweep.seeds}] (sweep.seeds, the cap)")
    numbers["refine_uncertain"] = given.get("refine_uncertain", False)
    if not isinstance(numbers["refine_uncertain"], bool):
        raise SceneError("sweep.adaptive.refine_uncertain must be true or false, got "
                         f"{numbers['refine_uncertain']!r}")
    return Options(x=indices["x"], y=indices["y"], **numbers)


def design(sweep: "grid.Sweep") -> refine.Design:
    """The `jaxad.refine.Design` of an adaptive `sweep`: its lattice, map axes and rules."""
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
    swept = grid.parse_sweep(text)
    if swept.mode == "adaptive":
        return text
    if "mode" in swept.document["sweep"]:
        raise SceneError(f'[sweep] mode = "{swept.mode}" conflicts with --adaptive; remove it')
    changed, count = re.subn(r"^(\s*\[sweep\][ \t]*(#.*)?)$", r'\1\nmode = "adaptive"', text,
                             count=1, flags=re.MULTILINE)
    if not count:
        raise SceneError("the scene has no [sweep] header line to add mode = \"adaptive\" to")
    return changed


# --- the store ---------------------------------------------------------------------------------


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
            raise grid.StoreMismatch(
                f"{folder} was decided by the adaptive rules of version {_rules(manifest)}; "
                f"this jaxad's are version {refine.RULES} (jaxad.refine.RULES), so the store "
                f"cannot be resumed. Use another folder, or delete {out} to start over; "
                "jaxad.sweep.assemble still reads it as it was run.")
        if manifest["cells"] != [int(c) for c in cells]:
            raise grid.StoreMismatch(
                f"{folder} holds other cells than the rounds before it decide now: the rules "
                f"changed since it ran. Use another folder, or delete {out} to start over.")
        return manifest
    (folder / "chunks").mkdir(parents=True, exist_ok=True)
    manifest = {"format": grid.STORE_FORMAT, "sweep_hash": sweep.digest(),
                "scene_text": sweep.text, "identity": json.loads(canonical_json(
                    sweep.identity())), "round": number, "rules": refine.RULES,
                "cells": [int(c) for c in cells],
                "plan": grid.make_plan(sweep, cells)}
    grid.write_json(path, manifest)
    return manifest


def _rules(manifest):
    """The version of the rules that decided a round (`jaxad.refine.RULES`; 1 before rounds
    recorded it)."""
    return manifest.get("rules", 1)


def _read_round(out, number):
    """The cells of round `number` as a dataset over `cell`, or None if a chunk is missing."""
    import xarray as xr

    folder = round_path(out, number)
    manifest = json.loads((folder / "manifest.json").read_text())
    parts = []
    for index in range(len(manifest["plan"]["chunks"])):
        if not grid.chunk_done(folder, index, delete_incomplete=False):
            return None
        parts.append(grid.read_chunk(folder, index))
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
    """Rounds of the store `out`, each decided by `jaxad.refine.next_cells` from the ones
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


def run(sweep: "grid.Sweep", out: str | Path, progress: bool = True, scheduler: object = None,
        stream: TextIO | None = None) -> "xr.Dataset":
    """Run the adaptive sweep `sweep` into the store `out` round by round until a round would
    add no cell, resuming a store that holds its finished rounds; returns `assemble(out)`.
    `progress`, `scheduler` (a Dask address, client or cluster: one chunk per task) and
    `stream` as `jaxad.sweep.run`'s; a line per round says what it adds."""
    stream = sys.stderr if stream is None else stream
    grid.open_store(sweep, out)

    def run_round(number, cells):
        manifest = _open_round(sweep, out, number, cells)
        header = _round_header(sweep, number, cells, results)
        grid.run_chunks(sweep, round_path(out, number), manifest["plan"], progress, scheduler,
                        stream, header)
        return _read_round(out, number)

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
    """The adaptive store `out` as a dataset laid out as the grid's (module docstring), from
    its finished rounds as they were run. Attrs: `sweep_mode` "adaptive" (not `mode`, which
    scipy's netCDF writer takes for its own), the options (`adaptive_*`), `adaptive_rules` (the
    `jaxad.refine.RULES` that decided its rounds), `rounds` (finished), `complete` (1 when the
    rounds' results ask for no further cell, 0 while it runs or where other rules decided it),
    `simulated_cell_seconds`, `grid_cell_seconds` and `cells_run`. It never writes."""
    manifest, sweep = grid.stored_sweep(out)
    results, rules = _Results(sweep), refine.RULES
    for number in itertools.count():
        if not (round_path(out, number) / "manifest.json").exists():
            break
        if number == 0:
            rules = _rules(json.loads((round_path(out, 0) / "manifest.json").read_text()))
        cells = _read_round(out, number)
        if cells is None:
            break
        results.add(cells)
    if not results.parts:
        raise SceneError(f"{out}: the adaptive sweep has no finished round yet")
    complete = rules == refine.RULES and not len(refine.next_cells(
        design(sweep), results.logs, results.seeds_run))
    return _dataset(sweep, manifest, results, complete, rules)


def _dataset(sweep, manifest, results, complete, rules):
    import xarray as xr

    chosen = options(sweep)
    cells = xr.concat(results.parts, dim="cell").sortby("cell")
    cells_run = int(cells.sizes["cell"])
    cells = cells.assign(ran=("cell", np.ones(cells_run, np.int8)))
    cells = cells.reindex(cell=np.arange(sweep.cells), fill_value={"ran": 0, "round": -1})
    cells["ran"].attrs.update(units="1", long_name="the cell ran (adaptive sweep)")
    cells["round"].attrs.update(units="1", long_name="the round the cell ran in (-1: not run)")
    time_steps = np.where(results.seeds_run > 0, sweep.point_time_steps(), np.nan)
    data = grid.grid_dataset(sweep, manifest, cells, time_steps, cells_run)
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


# --- labels and boundaries of an adaptive dataset ------------------------------------------------


def _data_design(data, dims):
    """The `jaxad.refine.Design` of an adaptive dataset over `dims` (its point dimensions, in
    order), from its attrs and coordinates."""
    y, x = data.attrs["adaptive_y"], data.attrs["adaptive_x"] or None
    map_dims = (y,) if x is None else (x, y)
    missing = [d for d in map_dims if d not in dims]
    if missing:
        raise ValueError(f"an adaptive map over {' × '.join(map_dims)} needs those dimensions; "
                         f"{', '.join(missing)} was selected away")
    order = tuple(i for i, d in enumerate(dims) if d not in map_dims) + tuple(
        dims.index(d) for d in map_dims)
    positions = tuple(axis_positions(data[d].values, data[d].attrs.get("spacing") == "log")
                      for d in map_dims)
    if x is None:
        positions = (np.zeros(1),) + positions
    return refine.Design(shape=tuple(data.sizes[d] for d in dims), positions=positions,
                         seeds=data.sizes["seed"], order=order,
                         start_stride=int(data.attrs["adaptive_start_stride"]),
                         start_seeds=int(data.attrs["adaptive_start_seeds"]),
                         error_rate=float(data.attrs["adaptive_error_rate"]),
                         refine_uncertain=bool(data.attrs["adaptive_refine_uncertain"]))


def _run_logs(data, dims):
    """(floored log10 V/V_H as (points, seeds) with NaN where not run, seeds run per point)."""
    logs = log_velocity_ratio(data).where(data["ran"] == 1).transpose(*dims, "seed").values
    return (logs.reshape(-1, data.sizes["seed"]),
            data["seeds_run"].transpose(*dims).values.ravel().astype(np.int64))


def label(data: "xr.Dataset") -> "xr.Dataset":
    """`jaxad.analysis.label_states` of an adaptive dataset: the grid's labels over the seeds
    that ran, and per point `seeds_run`, `decided` and `uncertain` (int8: the t interval of
    `jaxad.refine.point_statistics` inside one state; undecided at the cap),
    `log_velocity_ratio_ci_lower`/`_upper` (that interval), `log_velocity_ratio_field` (the
    seed mean where run, interpolated elsewhere: `jaxad.refine.lattice_field`),
    `interpolated` (int8: not run) and `point_state`, the state of that field."""
    from .analysis import label_grid, state_attrs

    labelled = label_grid(data)
    dims = [d for d in data["velocity_ratio"].dims if d != "seed"]
    layout = _data_design(data, dims)
    logs, seeds_run = _run_logs(data, dims)
    stats = refine.point_statistics(logs, layout)
    run = seeds_run > 0
    field = layout.family_view(np.where(run, stats["mean"], np.nan))
    runs = layout.family_view(run)
    filled = np.stack([refine.lattice_field(field[f].ravel(), runs[f], layout)
                       for f in range(layout.families)])
    shape = tuple(data.sizes[d] for d in dims)
    as_grid = lambda flat: layout.flat(flat).reshape(shape)  # noqa: E731
    codes = labelled["state"].where(data["ran"] == 1)
    counts = np.stack([(codes == k).sum("seed").values for k in range(len(STATES))], axis=-1)
    labelled["state_fraction"].values = counts / np.maximum(seeds_run.reshape(shape), 1)[..., None]
    ratio = "log10(V / V_H)"
    decided = stats["decided"] & run
    half = stats["half_width"]
    extra = {
        "decided": (decided, "int8", f"state decided (t interval at 1 - {layout.error_rate:g}"
                    f" / {len(layout.looks())} inside one state)"),
        "uncertain": (run & ~decided & (seeds_run >= layout.seeds), "int8",
                      "state undecided at the seed cap"),
        "log_velocity_ratio_ci_lower": (stats["mean"] - half, "float64",
                                        f"{ratio}, lower end of the t interval"),
        "log_velocity_ratio_ci_upper": (stats["mean"] + half, "float64",
                                        f"{ratio}, upper end of the t interval"),
        "interpolated": (~run, "int8", "not run: state and field interpolated in its cell"),
    }
    for name, (values, kind, long_name) in extra.items():
        labelled[name] = (dims, np.asarray(values).reshape(shape).astype(kind),
                          {"units": "1", "long_name": long_name})
    labelled["log_velocity_ratio_field"] = (dims, as_grid(filled), {
        "units": "1", "long_name": f"{ratio}: seed mean where run, interpolated elsewhere"})
    labelled["point_state"] = (dims, refine.state_of_log(as_grid(filled)),
                               state_attrs("state of the geometric-mean V / V_H over seeds "
                                            "(interpolated where not run)"))
    return labelled


def boundary(dataset: "xr.Dataset", level: float, x: str, y: str, resamples: int = 400,
             seed: int = 0) -> "xr.Dataset":
    """`jaxad.analysis.boundary` of an adaptive dataset with exactly the dimensions `x`, `y`,
    `seed` (one family selected): the first crossing of log10(`level`) along `y` per `x`
    value on the lattice (`jaxad.refine.boundary_along_y`), with its 68% band over seeds.
    `x` and `y` must be the map's axes (attrs `adaptive_x`, `adaptive_y`)."""
    from .analysis import boundary_dataset

    if (x, y) != (dataset.attrs["adaptive_x"], dataset.attrs["adaptive_y"]):
        raise ValueError(f"this adaptive map finds boundaries along {dataset.attrs['adaptive_y']}"
                         f" per {dataset.attrs['adaptive_x']} value, not along {y} per {x}")
    layout = _data_design(dataset, [x, y])
    logs, seeds_run = _run_logs(dataset, [x, y])
    estimate, lower, upper, crossed = refine.boundary_along_y(layout, logs, seeds_run, level,
                                                              resamples, seed)
    return boundary_dataset(dataset, level, x, y, estimate[0], (lower[0], upper[0]), crossed[0])




def replayed(full: "xr.Dataset", x: str, y: str, **chosen: object) -> "xr.Dataset":
    """The adaptive dataset that a sweep over the lattice of the full grid `full` (a
    `jaxad.sweep.assemble` dataset) would give, from the grid's own cells (a cell's result
    depends only on its parameters and seed): `jaxad.refine.replay` with the options `chosen`
    (`OPTIONS`' names but x and y), the cells it would not run set to NaN. It runs nothing."""
    dims = [d for d in full["velocity_ratio"].dims if d != "seed"]
    seeds = full.sizes["seed"]
    values = {**{name: key.default for name, key in OPTIONS.items()},
              "start_seeds": min(3, seeds), **chosen}
    data = full.copy()
    data.attrs.update(sweep_mode="adaptive", adaptive_x=x, adaptive_y=y,
                      **{f"adaptive_{k}": (int(v) if isinstance(v, bool) else v)
                         for k, v in values.items() if k not in ("x", "y")})
    shape = tuple(full.sizes[d] for d in dims)
    data["ran"] = ((*dims, "seed"), np.ones((*shape, seeds), np.int8))
    data["seeds_run"] = (dims, np.full(shape, seeds, np.int32))
    layout = _data_design(data, dims)
    seeds_run, rounds = refine.replay(layout, _run_logs(data, dims)[0])
    ran = (np.arange(seeds) < seeds_run[:, None]).reshape(*shape, seeds)
    data["ran"] = ((*dims, "seed"), ran.astype(np.int8))
    data["seeds_run"] = (dims, seeds_run.reshape(shape).astype(np.int32))
    for name, variable in full.data_vars.items():
        if set((*dims, "seed")) <= set(variable.dims):
            data[name] = variable.where(data["ran"] == 1)
    data.attrs.update(rounds=rounds, complete=1, cells_run=int(ran.sum()),
                      adaptive_rules=refine.RULES,
                      grid_cell_seconds=ran.size * full.attrs["duration_s"],
                      simulated_cell_seconds=int(ran.sum()) * full.attrs["duration_s"])
    return data


def compare(data: "xr.Dataset", full: "xr.Dataset", x: str, y: str,
            levels: tuple[float, ...] = (0.02, 0.5)) -> list[dict]:
    """An adaptive dataset's boundaries against the full grid `full` of the same lattice and
    seeds, every family (the dimensions other than `x`, `y` and the per-cell ones) and `x`
    value: a list of dicts with the family's coordinates, `level`, `x`, the grid's crossing
    `grid` and band (`grid_lower`, `grid_upper`), the `adaptive` crossing and `agrees`: both
    find none, or the adaptive one lies in the grid's 68% band (where the band is undefined,
    under half of the resamples crossing, it equals the grid's crossing)."""
    from .analysis import boundary as find

    families = [d for d in data["velocity_ratio"].dims if d not in (x, y, "seed")]
    sizes = [data.sizes[f] for f in families]
    rows = []
    for number in range(int(np.prod(sizes))):
        where = dict(zip(families, (int(i) for i in np.unravel_index(number, sizes)),
                         strict=True))
        member, reference = (d.isel(where) for d in (data, full))
        family = {f: float(member[f]) for f in families}
        for level in levels:
            found, expected = find(member, level, x, y), find(reference, level, x, y)
            for index, value in enumerate(data[x].values):
                rows.append({**family, "level": level, "x": float(value),
                             **_agreement(found, expected, index)})
    return rows


def _agreement(found, expected, index):
    number = lambda d, name: float(d[name][index])  # noqa: E731
    grid_value, adaptive_value = number(expected, "value"), number(found, "value")
    lower, upper = number(expected, "lower"), number(expected, "upper")
    if not np.isfinite(grid_value) or not np.isfinite(adaptive_value):
        agrees = not np.isfinite(grid_value) and not np.isfinite(adaptive_value)
    elif np.isfinite(lower):
        agrees = lower * (1 - 1e-12) <= adaptive_value <= upper * (1 + 1e-12)
    else:
        agrees = bool(np.isclose(adaptive_value, grid_value, rtol=1e-9))
    finite = lambda v: v if np.isfinite(v) else None  # noqa: E731
    return {"grid": finite(grid_value), "grid_lower": finite(lower),
            "grid_upper": finite(upper), "adaptive": finite(adaptive_value),
            "adaptive_lower": finite(number(found, "lower")),
            "adaptive_upper": finite(number(found, "upper")), "agrees": bool(agrees)}
