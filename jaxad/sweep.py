"""Sweeps (layer 6): a Cartesian grid of scene parameters × seeds, run in batched chunks into a
resumable store of netCDF files, assembled into one labelled `xarray.Dataset`.

A scene file's `[sweep]` table names the axes, each a numeric scene key, plus run options:

    [sweep]
    seeds = 4                                   # independent seeds per grid point
    species.selectin.wall_density_per_um2 = [0, 1, 3, 10, 30]
    species.integrin.wall_density_per_um2 = {log_from = 1, to = 100, points = 12, with_zero = true}
    flow.shear_rate_per_s = {from = 100, to = 1000, points = 4}    # a linear range
    # optional: chunk_cells (cells per compiled batch; 0 = sized to memory),
    # capacity_buckets (groups of similar bond need; 0 = automatic, one per 5e7 cell-steps of
    # work, at most 4), memory_limit_gb (0 = a quarter of this machine's memory)

`load_sweep` / `parse_sweep` check every axis before anything runs (`SceneError` naming the
path and the allowed range): unknown paths, empty or non-increasing lists, bad ranges, values
out of the key's range, and keys that would change the compiled program (`[scene]`,
`[analysis]`, choices) are refused.

Time step. dt is static (part of the compiled program). A scene that sets `scene.dt_s` keeps
it at every point. One that does not, with a `flow.shear_rate_per_s` axis, runs each shear rate
at the measured rule's dt for that rate (`jaxad.scene.default_dt_s`, min(5e-5 s, 5e-3 s / G)):
the per-step motion, and with it the bias, grows with G·dt, so every point stays within the
measured 2% rule exactly as if it were run alone. The points of one dt form a time-step group
with programs of its own (`Sweep.time_step_by_shear_rate`, `Sweep.point_time_steps`); a point
at 100 1/s in a sweep up to 1000 1/s takes 10× fewer steps than at the largest rate's dt.
With "trajectory" recorded, the whole sweep instead runs the dt of the LARGEST shear rate, so
that every cell's samples share one time axis. The sweep's document carries the largest rate's
dt (the base scene, sized as the most demanding group); each point's document carries its own.
The dataset has the variable `time_step_s` over the grid, and the attribute `dt_s` when one dt
ran everywhere. An explicit dt_s above the rule at the largest shear rate gives one
`jaxad.scene.TimeStepWarning`.

Cells. The grid's points are numbered in C order over the axes; cell `point · seeds + s` runs
seed `scene.seed + s` (the same seeds at every point: common random numbers, so that
neighbouring points differ by their parameters, not their noise; bootstrap over seeds resamples
seed indices jointly).

Plan (`make_plan`). Within each time-step group, points are sorted by an estimate of the bonds
they need (`bond_need`), split into `capacity_buckets` groups of equal size, and each group
into equal chunks of at most `chunk_cells` cells (the last padded by repeating a cell). A
bucket's sizes (bond capacity, formations per step, event supply) are chosen once by
`jaxad.simulate.sized_static` for all its cells and fixed for its chunks (`simulate(...,
fixed_sizes=True)`), so each bucket compiles one program, and low-density cells do not pay for
the capacity of high-density ones. Overflow
within a chunk is handled by the engine's growth in place (`jaxad.simulate`, "Overflow").

Store (`run`). `DIR/manifest.json` holds the scene text, a hash of the parsed scene with its
resolved values and the jaxad version, and the plan. Each finished chunk is written at once as
`DIR/chunks/chunk-NNNNN.nc` (temporary file + rename) followed by `chunk-NNNNN.json`, which
holds the netCDF file's SHA-256 and size (and the chunk's simulated cell-seconds, wall and
compile seconds and device count; the dataset's attr `simulated_cell_seconds` adds them
up). A chunk counts as done only when both exist and the hash matches; anything else (a kill
between the two writes, a truncated or altered file) is deleted and rerun, never merged.
Rerunning the same sweep into the same folder skips finished chunks and gives the identical
dataset; a changed scene is refused with the keys that differ.
With `scheduler=` (a Dask address) every pending chunk is one task writing into the same store.
"""

import dataclasses
import hashlib
import itertools
import json
import math
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

import jax
import numpy as np
import tomllib

from . import __version__
from .checkpoint import Checkpoint, replace_atomically
from .progress import TERMINAL_INTERVAL_S, Pacing
from .scene import (
    SCHEMA,
    SPECIES_SCHEMA,
    Key,
    SceneError,
    TimeStepWarning,
    _check,
    _describe,
    default_dt_s,
    dt_above_rule,
    parse_scene,
    read_scene_text,
)
from .simulate import EVENTS_PER_CHUNK_START_CAP, simulate, sized_static
from .state import SPECIES, make_parameters

STORE_FORMAT = 1
DEFAULT_CHUNK_CELLS = 256
"""Cells per chunk unless memory asks for fewer: past ~128 cells per CPU device the throughput
per cell no longer grows (docs/results/performance.md, "Throughput by batch"), and smaller
chunks resume at a finer grain."""
MIN_CHUNK_CELLS = 8
AUTOMATIC_BUCKETS = 4
BUCKET_CELL_STEPS = 5e7
"""Cell-steps of work per automatic capacity bucket: about a minute at 1e6 cell-steps/s."""
SAFETY_FACTOR = 4.0
"""Working memory of a compiled chunk per byte of cell state (scan carry, step temporaries,
double buffering), a deliberate overestimate."""

OPTIONS = {
    "seeds": Key(1, low=1, high=1 << 20, doc="independent seeds per grid point"),
    "chunk_cells": Key(0, low=0, high=1 << 20, doc="cells per chunk (0: sized to memory)"),
    "capacity_buckets": Key(0, low=0, high=64,
                            doc="groups of cells of similar bond need (0: automatic)"),
    "memory_limit_gb": Key(0.0, low=0.0, high=1e5, unit="GB",
                           doc="memory a sweep may use (0: a quarter of this machine's)"),
    "mode": Key("grid", choices=("grid", "adaptive"),
                doc="run every point (grid), or map the boundaries adaptively on the grid's "
                    "lattice (jaxad.adaptive; seeds is then the cap per point)"),
}
ADAPTIVE_TABLE = "adaptive"
"""`[sweep.adaptive]`: the options of an adaptive sweep (`jaxad.adaptive.OPTIONS`)."""
RANGE_KEYS = {"log_from", "from", "to", "points", "with_zero"}
STATIC_SECTIONS = ("scene", "analysis")
SHEAR_RATE_PATH = "flow.shear_rate_per_s"


def options_table():
    """The `[sweep]` keys as Markdown table rows (the format of `jaxad.scene.schema_table`)."""
    rows = [f"| sweep.{name} | {key.default!r} | {_describe(key)} | {key.doc} |"
            for name, key in OPTIONS.items()]
    from .adaptive import OPTIONS as ADAPTIVE_OPTIONS

    rows += [f"| sweep.adaptive.{name} | {key.default!r} | {_describe(key)} | {key.doc} |"
             for name, key in ADAPTIVE_OPTIONS.items()]
    rows.append("| sweep.SECTION.KEY | — | a strictly increasing list, or {log_from, to, points}"
                " or {from, to, points}, optional with_zero | an axis: any numeric key outside "
                "[scene] and [analysis] |")
    return "\n".join(rows)


@dataclasses.dataclass(frozen=True)
class Axis:
    """One sweep axis: a scene key `path`, its increasing `values` (in the scene's units), and
    whether they are log-spaced (`log`, used by analysis and plots)."""

    path: str
    values: tuple
    log: bool
    unit: str
    doc: str

    @property
    def name(self):
        """Dimension name: the path without "species." and with "." → "_"."""
        path = self.path.removeprefix("species.")
        return path.replace(".", "_")


@dataclasses.dataclass(frozen=True)
class CaseAxis:
    """The sweep's list of cases (`[sweep] cases`): each case sets the scene keys `paths` to its
    own `values` (a tuple per case, in `paths` order), so the cases are points picked by hand
    rather than a grid. `labels` names each case ("" where a case has no `name`); `units` and
    `docs` describe each path."""

    paths: tuple
    values: tuple
    labels: tuple
    units: tuple
    docs: tuple
    name = "case"
    path = "case"
    log = False

    def settings(self, index):
        """{path: value} of case `index`."""
        return dict(zip(self.paths, self.values[index], strict=True))


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A validated sweep: the base scene, its parsed TOML document (with `scene.dt_s` filled in
    where the module docstring's time-step rule chose it), the axes and options.
    `time_step_by_shear_rate`: each point runs the rule's dt at its own shear rate rather than
    the document's (module docstring, "Time step")."""

    scene: object
    document: dict
    text: str
    axes: tuple
    seeds: int
    chunk_cells: int
    capacity_buckets: int
    memory_limit_gb: float
    time_step_by_shear_rate: bool = False
    mode: str = "grid"
    adaptive: tuple = ()
    """The `[sweep.adaptive]` table as (key, value) pairs (`jaxad.adaptive.options`)."""

    @property
    def shape(self):
        return tuple(len(axis.values) for axis in self.axes)

    @property
    def points(self):
        return math.prod(self.shape)

    @property
    def cells(self):
        return self.points * self.seeds

    def seed_values(self):
        return self.scene.seed + np.arange(self.seeds)

    def point_values(self, point):
        """{scene key: value} that grid point `point` (C order over the axes) sets."""
        return _point_settings(self.axes, point)

    def point_document(self, point):
        """The scene document of grid point `point` (C order over the axes), with the dt it
        runs."""
        document = _without_sweep(self.document)
        values = self.point_values(point)
        for path, value in values.items():
            _set_path(document, path, value)
        if self.time_step_by_shear_rate:
            document["scene"]["dt_s"] = default_dt_s(values[SHEAR_RATE_PATH])
        return document

    def point_time_steps(self):
        """The time step (s) every grid point runs, C order over the axes."""
        if not self.time_step_by_shear_rate:
            return np.full(self.points, self.scene.static.dt_s)
        return np.array([default_dt_s(self.point_values(point)[SHEAR_RATE_PATH])
                         for point in range(self.points)])

    def scene_at(self, dt_s):
        """The base scene with time step `dt_s` (s): one time-step group's scene."""
        if dt_s == self.scene.static.dt_s:
            return self.scene
        document = _without_sweep(self.document)
        document["scene"]["dt_s"] = dt_s
        return _parse_point(document)

    def digest(self):
        """SHA-256 over the parsed document, the resolved values and the jaxad version."""
        return hashlib.sha256(_canonical(self.identity()).encode()).hexdigest()

    def identity(self):
        """What a store must match to be resumed: document, resolved values, version."""
        identity = {"document": self.document, "resolved": _resolved(self.scene),
                    "jaxad_version": __version__}
        if self.time_step_by_shear_rate:
            identity["time_step_by_shear_rate"] = True
        return identity


def _without_sweep(document):
    copy = json.loads(json.dumps(document))
    copy.pop("sweep", None)
    return copy


def _set_path(document, path, value):
    *tables, key = path.split(".")
    for table in tables:
        document = document.setdefault(table, {})
    document[key] = value


def _canonical(value):
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)


def _resolved(scene):
    static = dataclasses.asdict(scene.static)
    static["effects"] = sorted(static["effects"])
    if not static["species_capacities"]:  # set by sizing only; stores before it lack it
        del static["species_capacities"]
    return {"duration_s": scene.duration_s, "seed": scene.seed, "static": static,
            "values": json.loads(_canonical(scene.values))}


def load_sweep(path):
    """Read and validate a sweep scene file, or a shipped one by name (`jaxad.scene.load_scene`
    explains the lookup); raises `SceneError` before anything runs."""
    text, source = read_scene_text(path)
    return parse_sweep(text, source=source)


def parse_sweep(text, source="<string>"):
    """Validate a scene text with a `[sweep]` table; returns a `Sweep`."""
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SceneError(f"{source}: not valid TOML: {error}") from None
    table = document.get("sweep")
    if not isinstance(table, dict):
        raise SceneError(f"{source}: a sweep needs a [sweep] table naming at least one axis, "
                         "e.g. species.selectin.wall_density_per_um2 = [1, 10]")
    entries = [(path, value) for path, value in _flatten(table) if path not in OPTIONS
               and path.split(".")[0] != ADAPTIVE_TABLE]
    cases = [value for path, value in entries if path == CASES_KEY]
    shear_rates = [value for path, value in entries if path == SHEAR_RATE_PATH]
    shear_rates += [case["flow"]["shear_rate_per_s"] for case in
                    (cases[0] if cases and isinstance(cases[0], list) else [])
                    if isinstance(case, dict) and isinstance(case.get("flow"), dict)
                    and "shear_rate_per_s" in case["flow"]]
    filled = _with_sweep_time_step(document, shear_rates)
    scene = _parse_point(_without_sweep(filled), source=source)  # [scene] is a table past here
    rule_chose_dt = "dt_s" not in document.get("scene", {}) and "dt_s" in filled.get("scene", {})
    by_shear_rate = rule_chose_dt and "trajectory" not in scene.static.effects
    document = filled
    options = {name: _check(f"sweep.{name}", key, table.get(name, key.default))
               for name, key in OPTIONS.items()}
    adaptive = table.get(ADAPTIVE_TABLE, {})
    if not isinstance(adaptive, dict):
        raise SceneError("[sweep] adaptive must be a table of options ([sweep.adaptive])")
    if not entries:
        raise SceneError("[sweep] names no axis; add one such as "
                         "species.integrin.wall_density_per_um2 = [0, 1, 2, 4]")
    axes = tuple(_case_axis(value, document, scene) if path == CASES_KEY
                 else _axis(path, value, document, scene) for path, value in entries)
    _refuse_repeated_keys(axes)
    rates = [value for point in range(math.prod(len(axis.values) for axis in axes))
             for path, value in _point_settings(axes, point).items() if path == SHEAR_RATE_PATH]
    dt_above_rule(scene.static.dt_s, max(rates or [scene.value_dict()["shear_rate_per_s"]]),
                  stacklevel=2)
    parsed = Sweep(scene=scene, document=document, text=text, axes=axes,
                   time_step_by_shear_rate=by_shear_rate, adaptive=tuple(adaptive.items()),
                   **options)
    if parsed.mode == "adaptive" or adaptive:
        from .adaptive import options as adaptive_options

        adaptive_options(parsed)  # refuses bad options before anything runs
    return parsed


def _with_sweep_time_step(document, shear_rates):
    """`document` with `scene.dt_s` = the rule at the largest shear rate that a shear axis
    (its list or range) or a case in `shear_rates` sets, when the scene sets no dt_s (module
    docstring, "Time step")."""
    scene_table = document.get("scene", {})
    if not shear_rates or not isinstance(scene_table, dict) or "dt_s" in scene_table:
        return document
    try:
        largest = max(max(_axis_values(SHEAR_RATE_PATH, rate)[0]) if isinstance(
            rate, (list, dict)) else float(rate) for rate in shear_rates)
    except (SceneError, TypeError, ValueError):  # left to the axis and case checks
        return document
    if largest <= 0:  # out of range: left to the point checks, which name the bad value
        return document
    return {**document, "scene": {**scene_table, "dt_s": default_dt_s(largest)}}


def _parse_point(document, source="<string>"):
    """`parse_scene` without its per-point `TimeStepWarning`: `parse_sweep` warns once, at the
    sweep's largest shear rate."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TimeStepWarning)
        return parse_scene(document, source=source)


def _flatten(table, prefix=""):
    for key, value in table.items():
        path = prefix + key
        if isinstance(value, dict) and not (set(value) & RANGE_KEYS):
            yield from _flatten(value, path + ".")
        else:
            yield path, value


def _axis_key(path, scene):
    """The schema `Key` of a sweepable path, or a `SceneError` saying why it is not one."""
    parts = path.split(".")
    example = "a sweep axis is a numeric scene key such as species.integrin.wall_density_per_um2"
    if parts[0] == "species":
        if len(parts) != 3 or parts[1] not in SPECIES or parts[2] not in SPECIES_SCHEMA:
            raise SceneError(f"[sweep] unknown parameter path {path!r}; species keys are "
                             f"species.NAME.KEY with NAME one of {', '.join(SPECIES)} and KEY "
                             f"one of {', '.join(SPECIES_SCHEMA)}")
        if parts[1] not in scene.static.species_names:
            raise SceneError(f"[sweep] {path}: species {parts[1]!r} is not in this scene; add "
                             f"a [species.{parts[1]}] table")
        key = SPECIES_SCHEMA[parts[2]]
    elif parts[0] in STATIC_SECTIONS and len(parts) == 2:
        raise SceneError(f"[sweep] {path} cannot be swept: [{parts[0]}] keys change the "
                         "compiled program or the run length; run one sweep per value")
    elif len(parts) == 2 and parts[0] in SCHEMA and parts[1] in SCHEMA[parts[0]]:
        key = SCHEMA[parts[0]][parts[1]]
    else:
        raise SceneError(f"[sweep] unknown parameter path {path!r}; {example} or "
                         "flow.shear_rate_per_s")
    if key.choices is not None:
        raise SceneError(f"[sweep] {path} is a choice, not a number; it cannot be swept")
    return key


def _axis_values(path, value):
    """(values, log-spaced) of a list or a range table."""
    if isinstance(value, list):
        if not value:
            raise SceneError(f"[sweep] {path} is an empty list; give at least one value")
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise SceneError(f"[sweep] {path} must be a list of numbers, got {value!r}")
        values = [float(v) for v in value]
        if any(b <= a for a, b in itertools.pairwise(values)):
            raise SceneError(f"[sweep] {path} = {value!r} must be strictly increasing")
        positive = [v for v in values if v > 0]
        log = bool(positive) and len(positive) >= len(values) - 1 and min(values) >= 0 and (
            max(positive) / min(positive) >= 10)
        return values, log
    if not isinstance(value, dict):
        raise SceneError(f"[sweep] {path} must be a list of numbers or a range such as "
                         "{log_from = 1, to = 100, points = 12}")
    unknown = sorted(set(value) - RANGE_KEYS)
    if unknown or ("log_from" in value) == ("from" in value) or "to" not in value \
            or "points" not in value:
        raise SceneError(f"[sweep] {path} = {value!r}: a range has exactly one of log_from or "
                         "from, plus to and points (and optionally with_zero = true)")
    log = "log_from" in value
    start, stop, points = value["log_from" if log else "from"], value["to"], value["points"]
    for name, number in (("to", stop), ("log_from" if log else "from", start)):
        if isinstance(number, bool) or not isinstance(number, (int, float)) \
                or not math.isfinite(number):
            raise SceneError(f"[sweep] {path}.{name} must be a finite number, got {number!r}")
    if isinstance(points, bool) or not isinstance(points, int) or not 2 <= points <= 100_000:
        raise SceneError(f"[sweep] {path}.points = {points!r} must be an integer in [2, 100000]")
    if log and start <= 0:
        raise SceneError(f"[sweep] {path}.log_from = {start!r} must be > 0 (use with_zero = "
                         "true to add a 0)")
    if stop <= start:
        raise SceneError(f"[sweep] {path}: to = {stop!r} must be greater than "
                         f"{'log_from' if log else 'from'} = {start!r}")
    with_zero = value.get("with_zero", False)
    if not isinstance(with_zero, bool) or (with_zero and start <= 0):
        raise SceneError(f"[sweep] {path}.with_zero must be true or false, and the range must "
                         "start above 0 to add a 0")
    grid = np.geomspace(start, stop, points) if log else np.linspace(start, stop, points)
    return ([0.0] if with_zero else []) + [float(v) for v in grid], log


def _axis(path, value, document, scene):
    key = _axis_key(path, scene)
    values, log = _axis_values(path, value)
    base = _without_sweep(document)
    for number in values:  # every value through the scene's own checks, before anything runs
        _set_path(base, path, number)
        try:
            point = _parse_point(base)
        except SceneError as error:
            raise SceneError(f"[sweep] axis {path}: {error}") from None
        if point.static != scene.static:
            raise SceneError(f"[sweep] {path} changes the compiled program; it cannot be swept")
    return Axis(path=path, values=tuple(values), log=log, unit=key.unit, doc=key.doc)


CASES_KEY = "cases"
"""`[sweep] cases = [{...}, ...]` (or `[[sweep.cases]]` tables): points picked by hand, each a
table of scene keys with numbers (dotted or nested) and an optional `name`."""


def _case_axis(value, document, scene):
    """The `CaseAxis` of `[sweep] cases`: every case sets the same numeric, sweepable keys and
    passes the scene's own checks without changing the compiled program."""
    if not isinstance(value, list) or not value or not all(isinstance(c, dict) for c in value):
        raise SceneError("[sweep] cases must be a non-empty list of tables, e.g. cases = "
                         "[{species.selectin.wall_density_per_um2 = 10}, ...]")
    settings, labels = [], []
    for number, case in enumerate(value):
        name = case.get("name", "")
        if not isinstance(name, str):
            raise SceneError(f"[sweep] case {number}: name must be a string, got {name!r}")
        fields = {path: v for path, v in _flatten({k: v for k, v in case.items()
                                                   if k != "name"})}
        if not fields:
            raise SceneError(f"[sweep] case {number} sets no scene key")
        for path, v in fields.items():
            _axis_key(path, scene)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise SceneError(f"[sweep] case {number}: {path} must be a finite number, got "
                                 f"{v!r}")
        if settings and set(fields) != set(settings[0]):
            raise SceneError(f"[sweep] case {number} sets {sorted(fields)}, but case 0 sets "
                             f"{sorted(settings[0])}; every case must set the same keys")
        settings.append(fields)
        labels.append(name)
    paths = tuple(settings[0])
    base = _without_sweep(document)
    for number, fields in enumerate(settings):
        point = json.loads(json.dumps(base))
        for path, v in fields.items():
            _set_path(point, path, float(v))
        try:
            parsed = _parse_point(point)
        except SceneError as error:
            raise SceneError(f"[sweep] case {number}: {error}") from None
        if parsed.static != scene.static:
            raise SceneError(f"[sweep] case {number} changes the compiled program")
    keys = [_axis_key(path, scene) for path in paths]
    return CaseAxis(paths=paths,
                    values=tuple(tuple(float(f[path]) for path in paths) for f in settings),
                    labels=tuple(labels), units=tuple(k.unit for k in keys),
                    docs=tuple(k.doc for k in keys))


def _point_settings(axes, point):
    """{path: value} that point `point` of `axes` sets (`Sweep.point_values`)."""
    shape = tuple(len(axis.values) for axis in axes)
    values = {}
    for axis, index in zip(axes, np.unravel_index(point, shape), strict=True):
        if isinstance(axis, CaseAxis):
            values.update(axis.settings(index))
        else:
            values[axis.path] = axis.values[index]
    return values


def _refuse_repeated_keys(axes):
    seen = set()
    for axis in axes:
        for path in (axis.paths if isinstance(axis, CaseAxis) else (axis.path,)):
            if path in seen:
                raise SceneError(f"[sweep] {path} is set by two axes (or by an axis and the "
                                 "cases); set each key once")
            seen.add(path)


# --- parameters of grid points and the plan -------------------------------------------------


def point_parameters(sweep, points):
    """`Parameters` of the grid points `points`, stacked along a leading batch axis."""
    values = [_parse_point(sweep.point_document(int(p))).value_dict() for p in points]
    return make_parameters(_stack(values), sweep.scene.static.dtype)


def _stack(dicts):
    if isinstance(dicts[0], dict):
        return {key: _stack([d[key] for d in dicts]) for key in dicts[0]}
    return np.asarray(dicts, np.float64)


def bond_need(static, parameters):
    """Relative estimate of the bonds a cell needs (a sorting key, not a count): Σ over species
    of the limiting density (1/µm²) × k_f0 / (k_f0 + k_r0), the fraction of reachable
    molecules bound at equilibrium without force (Bell 1978)."""
    need = 0.0
    for name, side in static.species:
        species = parameters.species[name]
        on = np.asarray(species.unstressed_on_rate_per_s, np.float64)
        off = np.asarray(species.unstressed_off_rate_per_s, np.float64)
        need = need + np.asarray(species.limiting_density_per_um2(side), np.float64) * (
            on / np.maximum(on + off, 1e-30))
    return np.broadcast_to(need, np.shape(parameters.radius_um))


def _take(parameters, rows):
    return jax.tree_util.tree_map(lambda leaf: np.asarray(leaf)[rows], parameters)


def _sizes(base, sized):
    """The static fields `sized` changed from `base`, as JSON-ready values."""
    return {field.name: getattr(sized, field.name) for field in dataclasses.fields(base)
            if getattr(sized, field.name) != getattr(base, field.name)}


def cell_bytes(static, total_steps):
    """Estimated memory (bytes) one cell needs while its chunk runs: bond slots and event
    uniforms on the device (× `SAFETY_FACTOR`), its trajectory on device and host, and its
    results."""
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


def result_bytes(static, total_steps):
    """Bytes of one cell's results in memory (float64 scalars, histogram, trajectory)."""
    samples = (total_steps // static.trajectory_stride_steps + 1
               if static.trajectory_stride_steps else 0)
    return 8 * (16 + 6 * len(static.species) + static.histogram_bins
                + samples * (2 + len(static.species)))


def memory_limit_bytes(sweep):
    if sweep.memory_limit_gb > 0:
        return sweep.memory_limit_gb * 1e9
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 4
    except (ValueError, OSError, AttributeError):
        return 4e9


class SweepTooLarge(SceneError):
    """The sweep's estimated memory exceeds the limit (`[sweep] memory_limit_gb`)."""


def make_plan(sweep, cells=None):
    """Per time-step group, buckets of similar bond need, their fixed sizes (and dt), and equal
    chunks (module docstring), of every cell or of the cell numbers `cells` (point · seeds + s:
    an adaptive round's, `jaxad.adaptive`).

    Refuses (`SweepTooLarge`) before anything runs when even a chunk of `MIN_CHUNK_CELLS`
    cells, the requested `chunk_cells`, or the assembled dataset would exceed the memory limit.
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
            sized = sized_static(group_scene, _take(parameters, rows))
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


# --- running chunks ----------------------------------------------------------------------------

_COMPILE_SECONDS = [0.0]


def _count_compile_time(event, duration, **_):
    if event.startswith("/jax/core/compile/"):
        _COMPILE_SECONDS[0] += duration


def _listen_for_compiles():
    if not getattr(_listen_for_compiles, "done", False):
        jax.monitoring.register_event_duration_secs_listener(_count_compile_time)
        _listen_for_compiles.done = True


def run_chunk(sweep, plan, index, progress=False, checkpoint=None):
    """Run chunk `index` of `plan`; returns its results as an `xarray.Dataset` over `cell`.
    `progress`: `jaxad.simulate`'s: show the run's progress over steps on stderr (True), or a
    callback `(done_steps, total_steps)`. `checkpoint`: `jaxad.simulate`'s, a file to save the
    running chunk to and resume it from."""
    chunk = plan["chunks"][index]
    bucket = plan["buckets"][chunk["bucket"]]
    cells = np.asarray(chunk["cells"], np.int64)
    padded = np.concatenate([cells, np.full(bucket["chunk_size"] - len(cells), cells[-1])])
    scene = _bucket_scene(sweep, bucket)
    points, rows = np.unique(padded // sweep.seeds, return_inverse=True)
    result = simulate(scene, _take(point_parameters(sweep, points), rows),
                      sweep.scene.seed + padded % sweep.seeds, progress=progress,
                      fixed_sizes=True, checkpoint=checkpoint)
    return _chunk_dataset(result, cells)


def _bucket_scene(sweep, bucket):
    """The scene a bucket of a plan runs: its time-step group's dt and its sizes."""
    # plans written before time-step groups have no "dt_s": they ran the sweep's one dt
    dt = bucket.get("dt_s", sweep.scene.static.dt_s)
    sizes = dict(bucket["sizes"])
    if "events_per_chunk" in sizes:  # plans written before the cap start at most at it
        sizes["events_per_chunk"] = min(sizes["events_per_chunk"], EVENTS_PER_CHUNK_START_CAP)
    return sweep.scene_at(dt).with_static(**sizes)


ETA_SLOTS_PER_CELL = 5
"""The progress estimate's per-cell cost of a step, in bond slots' worth: about 150 ns of
per-cell work against about 30 ns per slot (docs/results/performance.md, "At the calibrated
defaults")."""


def chunk_work(sweep, plan, indices):
    """The progress estimate's cost of each chunk in `indices` (arbitrary units): cell-steps
    × (the bucket's bond slots + `ETA_SLOTS_PER_CELL`). A chunk at 1000 1/s (dt 3e-6 s) takes
    10× the steps of one at 100 1/s, and a dense bucket's slots cost per step, so counting
    cells alone put E9's first estimates several times too low."""
    scenes = {}
    work = []
    for index in indices:
        chunk = plan["chunks"][index]
        if chunk["bucket"] not in scenes:
            scenes[chunk["bucket"]] = _bucket_scene(sweep, plan["buckets"][chunk["bucket"]])
        scene = scenes[chunk["bucket"]]
        slots = sum(scene.static.capacities.values())
        work.append(len(chunk["cells"]) * scene.total_steps * (slots + ETA_SLOTS_PER_CELL))
    return work


def _chunk_dataset(result, cells):
    import xarray as xr

    rows = slice(0, len(cells))
    variables = {}
    for name, (values, attrs) in _cell_variables(result).items():
        values = np.asarray(values)[rows]
        dims = ("cell", "velocity_ratio_bin") if values.ndim == 2 else ("cell",)
        variables[name] = (dims, values, attrs)
    for name, values in (result.trajectory or {}).items():
        if name != "time_s":
            variables[f"trajectory_{name}"] = (
                ("cell", "time_s"), np.asarray(values)[rows],
                {"units": "µm" if name.endswith("_um") else "1",
                 "long_name": _TRAJECTORY_NAMES.get(name, name.replace("_", " "))})
    edges = result.histogram_edges
    coords = {"cell": ("cell", cells.astype(np.int32)),
              "velocity_ratio_bin": ("velocity_ratio_bin", 0.5 * (edges[1:] + edges[:-1]),
                                     {"units": "1", "long_name": "window velocity / V_H "
                                      "(bin centre)", "bin_width": float(edges[1] - edges[0])})}
    if result.trajectory:
        coords["time_s"] = ("time_s", result.trajectory["time_s"],
                            {"units": "s", "long_name": "time"})
    return xr.Dataset(variables, coords=coords)


_TRAJECTORY_NAMES = {"distance_um": "distance travelled", "tip_gap_um": "tip separation"}


def _cell_variables(result):
    """name → (per-cell values, attrs) written for every cell (netCDF3 types: no bool, no
    int64)."""
    int32 = lambda x: np.asarray(x).astype(np.int32)  # noqa: E731
    variables = {
        "mean_velocity_um_per_s": (result.mean_velocity_um_per_s,
                                   {"units": "µm/s", "long_name": "mean velocity V"}),
        "hydrodynamic_velocity_um_per_s": (
            result.hydrodynamic_velocity_um_per_s,
            {"units": "µm/s", "long_name": "free hydrodynamic velocity V_H"}),
        "velocity_ratio": (result.velocity_ratio, {"units": "1", "long_name": "V / V_H"}),
        "paused_fraction": (result.paused_fraction,
                            {"units": "1", "long_name": "fraction of time paused"}),
        "pause_windows": (int32(result.windows), {"units": "1",
                                                 "long_name": "pause windows counted"}),
        "pauses": (int32(result.pauses), {"units": "1",
                                          "long_name": "runs of consecutive paused windows"}),
        "velocity_histogram": (int32(result.velocity_histogram),
                               {"units": "1", "long_name": "pause windows per velocity bin"}),
        "overflow": (result.overflow.astype(np.int8),
                     {"units": "1", "long_name": "unresolved bond-capacity overflow",
                      "flag_values": np.array([0, 1], np.int8), "flag_meanings": "no yes"}),
        "flags": (int32(result.flags), {"units": "1",
                                        "long_name": "error bitmask (jaxad.step FLAG_*)"}),
        "reruns": (int32(result.reruns), {"units": "1",
                                          "long_name": "growths of the sizes this cell triggered"}),
        "capacity": (int32(result.capacity), {"units": "1",
                                              "long_name": "bond slots per species"}),
    }
    for name in result.mean_bonds:
        variables[f"mean_bonds_{name}"] = (result.mean_bonds[name],
                                           {"units": "1", "long_name": f"mean {name} bonds"})
        variables[f"max_bonds_{name}"] = (int32(result.max_bonds[name]),
                                          {"units": "1", "long_name": f"most {name} bonds"})
        variables[f"formations_{name}"] = (int32(result.formations[name]),
                                           {"units": "1", "long_name": f"{name} formations"})
        variables[f"mean_bond_lifetime_s_{name}"] = (
            result.mean_lifetime_s[name], {"units": "s",
                                           "long_name": f"mean {name} bond lifetime"})
    return variables


# --- the store ----------------------------------------------------------------------------------


class StoreMismatch(SceneError):
    """A store folder holds another sweep's results."""


def chunk_paths(out, index: int) -> tuple[Path, Path]:
    """(netCDF file, JSON record) of chunk `index` in the store `out`."""
    base = Path(out) / "chunks" / f"chunk-{index:05d}"
    return base.with_suffix(".nc"), base.with_suffix(".json")


def _checkpoint_path(out, index):
    """Where chunk `index` of the store `out` saves its state while it runs
    (`jaxad.checkpoint`): an interrupted chunk resumes from it instead of from its start."""
    return chunk_paths(out, index)[0].with_suffix(".checkpoint")


def _sha256(path):
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_netcdf(dataset, path):
    """Write `dataset` to `path` (netCDF3 through scipy) atomically: temporary file + rename."""
    replace_atomically(path, lambda p: dataset.to_netcdf(p, engine="scipy"))


def _write_json(path, value):
    replace_atomically(path, lambda p: Path(p).write_text(json.dumps(value, indent=1)))


def chunk_done(out, index, delete_incomplete=True):
    """Whether chunk `index` is complete in the store: its record exists and the netCDF file's
    size and SHA-256 match it. A chunk that is not complete is deleted (rerun, never merged),
    unless `delete_incomplete` is false: a reader (`assemble`) leaves alone a chunk that a
    running sweep may be writing."""
    data, record = chunk_paths(out, index)
    try:
        expected = json.loads(record.read_text())
        complete = (data.stat().st_size == expected["bytes"]
                    and _sha256(data) == expected["sha256"])
    except (OSError, ValueError, KeyError, TypeError):
        complete = False
    if not complete and delete_incomplete:
        for path in (record, data):
            path.unlink(missing_ok=True)
    return complete


def open_store(sweep, out):
    """Create the store `out` for `sweep`, or check that it holds this sweep; returns the
    manifest (with the plan). Raises `StoreMismatch` naming what changed."""
    out = Path(out)
    manifest_path = out / "manifest.json"
    if manifest_path.exists():
        manifest = json.loads(manifest_path.read_text())
        if manifest.get("sweep_hash") != sweep.digest():
            raise StoreMismatch(
                f"{out} holds a different sweep, so it cannot be resumed: "
                + _differences(manifest.get("identity", {}), sweep.identity())
                + f". Use another --out folder, or delete {out} to start over; to read its "
                "results as they were run, use jaxad.sweep.assemble (a study: --from-store).")
        return manifest
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    manifest = {"format": STORE_FORMAT, "sweep_hash": sweep.digest(), "scene_text": sweep.text,
                "identity": json.loads(_canonical(sweep.identity()))}
    if sweep.mode == "adaptive":  # each round has a plan of its own (jaxad.adaptive)
        manifest["mode"] = "adaptive"
    else:
        manifest["plan"] = make_plan(sweep)
    _write_json(manifest_path, manifest)
    return manifest


def _differences(old, new, prefix=""):
    """Plain-language list of the leaves that differ between two nested dicts."""
    changes = []
    for key in sorted(set(old) | set(new), key=str):
        path = f"{prefix}{key}"
        a, b = old.get(key, "<absent>"), new.get(key, "<absent>")
        if isinstance(a, dict) and isinstance(b, dict):
            nested = _differences(a, b, path + ".")
            if nested:
                changes.append(nested)
        elif json.loads(_canonical(a)) != json.loads(_canonical(b)):
            changes.append(f"{path} was {a!r}, now {b!r}")
    return "; ".join(changes[:6]) + ("; …" if len(changes) > 6 else "")


def stored_sweep(out) -> tuple[dict, Sweep]:
    """(manifest, `Sweep`) of the store `out`, re-parsed without the `TimeStepWarning` that
    parsing it first gave."""
    manifest = json.loads((Path(out) / "manifest.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TimeStepWarning)
        return manifest, parse_sweep(manifest["scene_text"])


_PROGRAMS_RUN = set()
"""`_program_key`s of the buckets whose chunk program this process has run (and compiled)."""


def _program_key(sweep, bucket):
    """What a bucket's compiled program depends on: the sweep, its dt, sizes and chunk size."""
    return _canonical([sweep.digest(), bucket])


def run_stored_chunk(out, index, progress=False):
    """Run chunk `index` of the store `out` unless it is done; returns its record (a dict with
    the wall and compile seconds). The unit of work of a Dask task. `progress`: the chunk's
    progress over steps (`run_chunk`)."""
    _listen_for_compiles()
    data, record = chunk_paths(out, index)
    if chunk_done(out, index):
        return json.loads(record.read_text())
    manifest, sweep = stored_sweep(out)
    started, compiled = time.perf_counter(), _COMPILE_SECONDS[0]
    checkpoint = Checkpoint(_checkpoint_path(out, index))
    dataset = run_chunk(sweep, manifest["plan"], index, progress, checkpoint)
    write_netcdf(dataset, data)
    info = {"bytes": data.stat().st_size, "sha256": _sha256(data),
            "cells": int(dataset.sizes["cell"]), "devices": jax.device_count(),
            "cell_seconds": int(dataset.sizes["cell"]) * sweep.scene.duration_s,
            "wall_time_s": time.perf_counter() - started,
            "compile_time_s": _COMPILE_SECONDS[0] - compiled,
            "resumed_share": checkpoint.resumed_share}
    _write_json(record, info)
    checkpoint.discard()
    plan = manifest["plan"]
    _PROGRAMS_RUN.add(_program_key(sweep, plan["buckets"][plan["chunks"][index]["bucket"]]))
    return info


WITHIN_CHUNK_LOG_INTERVAL_S = 60.0
"""Least time (s) between two lines of a running chunk's progress in a log (a file or a pipe);
on a terminal the line is rewritten at most every `jaxad.progress.TERMINAL_INTERVAL_S`."""


COMPILE_ESTIMATE_S = 15.0
"""Seconds to compile one capacity bucket's chunk program, in the time left until a compile
has been measured in this process: about 15 s for two species on this project's 2-core CPU
(the sweeps page's "capacity buckets"); after that, the median of those measured."""


class _Progress:
    """Progress over chunks on `stream`: one updating line on a terminal, plain lines
    otherwise. A line when a chunk starts (saying whether it compiles first) and one when it
    ends. Chunks and cells are counted against the whole plan, the chunks finished before this
    run included (`done_chunks`, `done_cells`: a resumed store), so that a resumed run's last
    chunk reads "2/2", not "1/1".

    The time left is the work left (`chunk_work`) at the seconds per unit of work measured
    without compile time, the median over the finished chunks (so that one chunk stretched by
    a suspended process does not inflate it; `jaxad.progress.Pacing` does the same within a
    chunk), plus the compiling still to come: one compile per capacity bucket not yet run in
    this process (`buckets`: the bucket of each chunk left, in the order they run), at the
    median compile time measured so far, or `COMPILE_ESTIMATE_S` before any. While a chunk
    runs, `within_chunk` reports its share of steps done (an E9 chunk runs for about an hour
    here). `clock`: `time.perf_counter` (replaceable for tests)."""

    def __init__(self, total_chunks, total_cells, total_work, stream, enabled,
                 clock=time.perf_counter, done_chunks=0, done_cells=0, buckets=()):
        self.total_chunks, self.total_cells, self.total_work = (total_chunks, total_cells,
                                                                total_work)
        self.stream, self.enabled, self.clock = stream, enabled, clock
        self.terminal = enabled and hasattr(stream, "isatty") and stream.isatty()
        self.start = clock()
        self.chunks, self.cells, self.work = done_chunks, done_cells, 0
        self.compile_seconds = 0.0
        self.seconds_per_work = []  # one per finished chunk, compile time excluded
        self.uncompiled = set(buckets)  # buckets whose program this process has not compiled
        self.compiles = []  # measured compile seconds of a bucket's first chunk here
        self.compiling = None  # the bucket the running chunk compiles, if it does

    def _write(self, line, last=False):
        if self.terminal:
            self.stream.write(f"\r{line:<110}" + ("\n" if last else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def compile_estimate_s(self):
        """Seconds one bucket's compile is expected to take (see the class docstring)."""
        return statistics.median(self.compiles) if self.compiles else COMPILE_ESTIMATE_S

    def _compiling_left_s(self):
        """Seconds of compiling still to come after the running chunk's."""
        return len(self.uncompiled - {self.compiling}) * self.compile_estimate_s()

    def chunk_started(self, cells, bucket=None):
        """Before a chunk of `cells` cells of capacity bucket `bucket` runs here."""
        self.compiling = bucket if bucket is not None and bucket in self.uncompiled else None
        if not self.enabled:
            return
        what = (f"compiling its program (~{self.compile_estimate_s():.0f} s), then running"
                if self.compiling is not None else "running")
        self._write(f"[jaxad sweep] chunk {self.chunks + 1}/{self.total_chunks} ({cells} "
                    f"cells): {what}; {self.clock() - self.start:.0f} s elapsed")

    def chunk_done(self, info, work, bucket=None):
        """After a chunk whose `run_stored_chunk` record is `info`, of cost `work` and capacity
        bucket `bucket`."""
        self.chunks += 1
        self.cells += info["cells"]
        self.work += work
        self.compile_seconds += info["compile_time_s"]
        if bucket is not None and bucket in self.uncompiled:
            self.uncompiled.discard(bucket)
            self.compiles.append(info["compile_time_s"])
        self.compiling = None
        run_here = work * (1.0 - info.get("resumed_share", 0.0))  # a resumed chunk's rest
        self.seconds_per_work.append(
            max(info["wall_time_s"] - info["compile_time_s"], 0.0) / max(run_here, 1e-12))
        if not self.enabled:
            return
        elapsed = self.clock() - self.start
        left = ((self.total_work - self.work) * statistics.median(self.seconds_per_work)
                + self._compiling_left_s())
        self._write(f"[jaxad sweep] chunk {self.chunks}/{self.total_chunks} "
                    f"({self.cells}/{self.total_cells} cells), {elapsed:.0f} s elapsed "
                    f"({self.compile_seconds:.0f} s compiling), ~{left:.0f} s left",
                    last=self.chunks == self.total_chunks)

    def within_chunk(self, work):
        """A `jaxad.simulate` progress callback `(done_steps, total_steps)` for the next chunk
        to finish, of cost `work`. Its first report only starts the clock (the first block of
        steps may include compiling); later ones print the chunk's share of steps done and the
        sweep's time left: this chunk's at its own pace, the rest at the finished chunks'
        seconds per unit of work (this chunk's while none has finished), and the compiling
        still to come."""
        pacing = Pacing(TERMINAL_INTERVAL_S if self.terminal else WITHIN_CHUNK_LOG_INTERVAL_S)

        def report(done_steps, total_steps):
            now = self.clock()
            if pacing.report(now, done_steps) or done_steps >= total_steps:
                return
            seconds_per_step = pacing.seconds_per_step()
            if seconds_per_step is None or not pacing.due(now):
                return
            seconds_per_work = (statistics.median(self.seconds_per_work)
                                if self.seconds_per_work else seconds_per_step * total_steps / work)
            left = ((total_steps - done_steps) * seconds_per_step
                    + (self.total_work - self.work - work) * seconds_per_work
                    + self._compiling_left_s())
            self._write(f"[jaxad sweep] chunk {self.chunks + 1}/{self.total_chunks}: "
                        f"{100 * done_steps / total_steps:.0f}% of its steps, "
                        f"{now - self.start:.0f} s elapsed, ~{left:.0f} s left")

        return report


def run(sweep, out, progress=True, scheduler=None, stream=None):
    """Run every chunk of `sweep` not yet in the store `out`, then assemble the dataset.

    `scheduler`: a Dask scheduler address, `dask.distributed.Client` or cluster object (such as
    dask-jobqueue's `SLURMCluster`) to run one chunk per task; default: here, one chunk after
    another. Returns `assemble(out)`. An adaptive sweep (`[sweep] mode = "adaptive"`) runs
    its rounds instead and returns their dataset (`jaxad.adaptive.run`).
    """
    if sweep.mode == "adaptive":
        from . import adaptive

        return adaptive.run(sweep, out, progress=progress, scheduler=scheduler, stream=stream)
    stream = sys.stderr if stream is None else stream
    manifest = open_store(sweep, out)
    header = (f"[jaxad sweep] {sweep.cells} cells ({sweep.points} points × {sweep.seeds} "
              "seeds)")
    run_chunks(sweep, out, manifest["plan"], progress, scheduler, stream, header)
    return assemble(out)


def run_chunks(sweep: Sweep, out, plan: dict, progress=True, scheduler=None, stream=None,
               header: str = "[jaxad sweep]") -> None:
    """Run every chunk of `plan` not yet done in the store `out` (whose manifest holds `plan`
    and the text of `sweep`), with progress on `stream` after the line's start `header`;
    `scheduler` as `run`'s."""
    stream = sys.stderr if stream is None else stream
    manifest = {"plan": plan}
    chunks = manifest["plan"]["chunks"]
    pending = [i for i in range(len(chunks)) if not chunk_done(out, i)]
    work = dict(zip(pending, chunk_work(sweep, manifest["plan"], pending), strict=True))
    done_cells = sum(len(chunks[i]["cells"]) for i in range(len(chunks)) if i not in work)
    bar = _Progress(len(chunks), sum(len(chunk["cells"]) for chunk in chunks),
                    sum(work.values()), stream, progress, done_chunks=len(chunks) - len(pending),
                    done_cells=done_cells,
                    buckets=[chunks[i]["bucket"] for i in pending if _program_key(
                        sweep, plan["buckets"][chunks[i]["bucket"]]) not in _PROGRAMS_RUN])
    if progress:
        stream.write(f"{header} in {len(chunks)} chunks of "
                     f"{len(manifest['plan']['buckets'])} capacity bucket(s); "
                     f"{len(chunks) - len(pending)} already done\n")
    if scheduler is None:
        for index in pending:
            bucket = chunks[index]["bucket"]
            bar.chunk_started(len(chunks[index]["cells"]), bucket)
            within = bar.within_chunk(work[index]) if progress else False
            bar.chunk_done(run_stored_chunk(out, index, within), work[index], bucket)
    else:
        _run_on_dask(scheduler, out, work, bar,
                     {index: chunks[index]["bucket"] for index in pending})


def _run_on_dask(scheduler, out, work, bar, buckets):
    """Run the chunks `work` names (index: cost) as one Dask task each, reporting to `bar`
    (`buckets`: index → capacity bucket)."""
    from dask.distributed import Client, as_completed

    if not isinstance(scheduler, Client):  # an address, or a cluster object
        scheduler = getattr(scheduler, "scheduler_address", scheduler)
    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        futures = {client.submit(run_stored_chunk, str(out), index, pure=False): index
                   for index in work}
        for future in as_completed(futures):
            index = futures[future]
            bar.chunk_done(future.result(), work[index], buckets[index])
    finally:
        if client is not scheduler:
            client.close()


def _stored_time_steps(manifest, sweep):
    """The time step (s) every grid point ran (C order over the axes), as the store's plan and
    identity recorded it, not as today's default rule would choose it: a store keeps the dt of
    the rule it ran (docs/results/studies.md, "Time step rules")."""
    ran = manifest["identity"]["resolved"]["static"]["dt_s"]
    buckets = manifest["plan"]["buckets"]
    time_steps = np.full(sweep.points, np.nan)
    for chunk in manifest["plan"]["chunks"]:
        # plans written before time-step groups have no "dt_s": they ran the sweep's one dt
        points = np.asarray(chunk["cells"], np.int64) // sweep.seeds
        time_steps[points] = buckets[chunk["bucket"]].get("dt_s", ran)
    return time_steps


def axis_coordinates(axis):
    """The dataset coordinates of one axis: its values along its dimension; for the cases, the
    case number along `case`, each key's values along it (named as an axis of that key would
    be) and the cases' names."""
    if not isinstance(axis, CaseAxis):
        return {axis.name: (axis.name, np.asarray(axis.values))}
    coords = {"case": ("case", np.arange(len(axis.values), dtype=np.int32),
                       {"units": "1", "long_name": "case number ([sweep] cases)"})}
    for column, (path, unit, doc) in enumerate(zip(axis.paths, axis.units, axis.docs,
                                                   strict=True)):
        name = path.removeprefix("species.").replace(".", "_")
        coords[name] = ("case", np.array([case[column] for case in axis.values]),
                        {"units": unit, "long_name": doc, "scene_key": path})
    if any(axis.labels):
        coords["case_name"] = ("case", np.array(axis.labels, dtype=object),
                               {"long_name": "case name"})
    return coords


def assemble(out, partial=False):
    """The store's results as one `xarray.Dataset`: dimensions = the sweep's axes, `seed`
    (and `velocity_ratio_bin`, `time_s` where recorded); coordinates with units; the scene
    text, sweep hash and the jaxad version that ran it in attrs. Every chunk must be complete,
    unless `partial`.

    It reads the store as it was run and does not check it against today's code, so it also
    assembles a store that `run` would refuse to resume (one an earlier default dt rule ran:
    `time_step_s` and `dt_s` are the dt it ran). The attr `simulated_cell_seconds` is the
    simulated time of the cells read (cells × `duration_s`). It never writes to the store, so
    it may read one that a sweep is still running.

    `partial`: read the chunks finished so far, for a look at a long sweep before it ends.
    The cells of the others are NaN in every per-cell variable (integer ones become float64),
    `finished` (int8 0/1 per cell) says which cells ran, and the attrs `cells_finished` and
    `cells_total` count them. Raises `SceneError` if `out` holds no store, if a chunk is
    missing (not `partial`) or if none has finished (`partial`)."""
    import xarray as xr

    if not (Path(out) / "manifest.json").is_file():
        raise SceneError(f"{out} holds no sweep store (no manifest.json); run the sweep first")
    manifest, sweep = stored_sweep(out)
    if manifest.get("mode") == "adaptive":
        from . import adaptive

        return adaptive.assemble(out)
    parts = []
    for index in range(len(manifest["plan"]["chunks"])):
        if chunk_done(out, index, delete_incomplete=False):
            with xr.open_dataset(chunk_paths(out, index)[0], engine="scipy") as part:
                parts.append(part.load())
        elif not partial:
            raise SceneError(f"{out}: chunk {index} is missing or damaged; rerun the sweep "
                             "(or read the finished chunks with partial=True)")
    if not parts:
        raise SceneError(f"{out}: no chunk has finished yet")
    cells = xr.concat(parts, dim="cell").sortby("cell")
    cells_run = len(cells["cell"])
    if partial:
        cells_finished = len(cells["cell"])
        cells = cells.assign(finished=("cell", np.ones(cells_finished, np.int8)))
        cells = cells.reindex(cell=np.arange(sweep.cells), fill_value={"finished": 0})
        cells["finished"].attrs.update(units="1", long_name="the cell's chunk has finished")
    if not np.array_equal(cells["cell"].values, np.arange(sweep.cells)):
        raise SceneError(f"{out}: the chunks do not cover every cell once; delete the store")
    dataset = grid_dataset(sweep, manifest, cells, _stored_time_steps(manifest, sweep),
                           cells_run)
    if partial:
        dataset.attrs.update(cells_finished=cells_finished, cells_total=sweep.cells)
    return dataset


def grid_dataset(sweep, manifest, cells, time_steps, cells_run):
    """The per-cell dataset `cells` (over `cell`, every cell of the grid in order) laid out
    over the axes and `seed`, with coordinates, `time_step_s` (`time_steps`, s, per point)
    and the attrs of `assemble` (`cells_run`: how many cells ran, for
    `simulated_cell_seconds`)."""
    import xarray as xr

    names = [axis.name for axis in sweep.axes] + ["seed"]
    grid = (*sweep.shape, sweep.seeds)
    variables = {
        name: ((*names, *variable.dims[1:]),
               variable.values.reshape(grid + variable.shape[1:]), variable.attrs)
        for name, variable in cells.data_vars.items()
    }
    coords = {}
    for axis in sweep.axes:
        coords.update(axis_coordinates(axis))
    coords["seed"] = ("seed", sweep.seed_values().astype(np.int32))
    coords.update({name: cells[name] for name in cells.coords if name != "cell"})
    dataset = xr.Dataset(variables, coords=coords)
    for axis in sweep.axes:
        if not isinstance(axis, CaseAxis):
            dataset[axis.name].attrs.update(units=axis.unit, long_name=axis.doc,
                                            scene_key=axis.path,
                                            spacing="log" if axis.log else "linear")
    dataset["seed"].attrs.update(long_name="random seed (jaxad.simulate)", units="1")
    dataset["time_step_s"] = (names[:-1], time_steps.reshape(sweep.shape),
                              {"units": "s", "long_name": "time step the point ran"})
    dataset.attrs.update(
        title="jaxad sweep", scene_text=sweep.text, sweep_hash=manifest["sweep_hash"],
        jaxad_version=manifest["identity"].get("jaxad_version", __version__),
        duration_s=sweep.scene.duration_s,
        axes=" ".join(names[:-1]), scene_keys=" ".join(axis.path for axis in sweep.axes),
        simulated_cell_seconds=cells_run * sweep.scene.duration_s)
    ran = time_steps[np.isfinite(time_steps)]
    if len(ran) and np.all(ran == ran[0]):
        dataset.attrs["dt_s"] = float(ran[0])
    dataset.attrs["pause_window_s"] = float(sweep.scene.static.pause_window_steps
                                            * sweep.scene.static.dt_s)
    return dataset

