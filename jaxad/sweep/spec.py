"""The `[sweep]` spec: its options, the validated `Sweep` (base scene, axes, options, the dt
of each point) and the parser that checks every axis before anything runs.
"""

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import tomllib

from .. import __version__
from ..checkpoint import canonical_json
from ..parameters import check, describe
from ..scene import (
    SCHEMA,
    Key,
    Scene,
    SceneError,
    default_dt_s,
    dt_above_rule,
    read_scene_text,
)
from ..state import RUNTIME_SETTINGS
from .adaptive_options import OPTIONS as ADAPTIVE_OPTIONS
from .adaptive_options import options as adaptive_options
from .axes import (
    CASES_KEY,
    SHEAR_RATE_PATH,
    Axis,
    CaseAxis,
    axis_values,
    case_axis,
    make_axis,
    point_settings,
    refuse_repeated_keys,
)
from .document import flatten, parse_point, set_path, without_sweep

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
"""`[sweep.adaptive]`: the options of an adaptive sweep (`ADAPTIVE_OPTIONS`,
`jaxad.sweep.adaptive_options`)."""


def options_table() -> str:
    """The `[sweep]` keys as Markdown table rows (the format of `jaxad.scene.schema_table`).

    Returns: the rows, one a line."""
    rows = [f"| sweep.{name} | {key.default!r} | {describe(key)} | {key.doc} |"
            for name, key in OPTIONS.items()]
    rows += [f"| sweep.adaptive.{name} | {key.default!r} | {describe(key)} | {key.doc} |"
             for name, key in ADAPTIVE_OPTIONS.items()]
    rows.append("| sweep.SECTION.KEY | — | a strictly increasing list, or {log_from, to, points}"
                " or {from, to, points}, optional with_zero | an axis: any numeric key outside "
                "[scene] and [analysis] |")
    return "\n".join(rows)


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A validated sweep: the base scene, its parsed TOML document (with `scene.dt_s` filled in
    where the module docstring's time-step rule chose it), the axes and options.
    `time_step_by_shear_rate`: each point runs the rule's dt at its own shear rate rather than
    the document's (module docstring, "Time step"). `seeds` per point, `chunk_cells`,
    `capacity_buckets` and `memory_limit_gb` as the `[sweep]` keys (`OPTIONS`); `mode` "grid"
    or "adaptive"."""

    scene: Scene
    document: dict
    text: str
    axes: tuple[Axis | CaseAxis, ...]
    seeds: int
    chunk_cells: int
    capacity_buckets: int
    memory_limit_gb: float
    time_step_by_shear_rate: bool = False
    mode: str = "grid"
    adaptive: tuple[tuple[str, object], ...] = ()
    """The `[sweep.adaptive]` table as (key, value) pairs (`jaxad.sweep.adaptive_options`)."""

    @property
    def shape(self) -> tuple[int, ...]:
        """The grid's shape: the number of values of each axis."""
        return tuple(len(axis.values) for axis in self.axes)

    @property
    def points(self) -> int:
        """The number of grid points."""
        return math.prod(self.shape)

    @property
    def cells(self) -> int:
        """The number of cells, points × seeds."""
        return self.points * self.seeds

    def seed_values(self) -> np.ndarray:
        """The seeds every point runs: scene.seed + 0, 1, …, seeds − 1."""
        return self.scene.seed + np.arange(self.seeds)

    def point_values(self, point: int) -> dict[str, float]:
        """{scene key: value} (scene units) that grid point `point` (C order over the axes)
        sets."""
        return point_settings(self.axes, point)

    def point_document(self, point: int) -> dict:
        """The scene document of grid point `point` (C order over the axes), with the dt it
        runs."""
        document = without_sweep(self.document)
        values = self.point_values(point)
        for path, value in values.items():
            set_path(document, path, value)
        if self.time_step_by_shear_rate:
            document["scene"]["dt_s"] = default_dt_s(values[SHEAR_RATE_PATH],
                                                      self.scene.static.integrator)
        return document

    def point_time_steps(self) -> np.ndarray:
        """The time step (s) every grid point runs, C order over the axes."""
        if not self.time_step_by_shear_rate:
            return np.full(self.points, self.scene.static.dt_s)
        return np.array([default_dt_s(self.point_values(point)[SHEAR_RATE_PATH],
                                      self.scene.static.integrator)
                         for point in range(self.points)])

    def scene_at(self, dt_s: float) -> Scene:
        """The base scene with time step `dt_s` (s): one time-step group's scene."""
        if dt_s == self.scene.static.dt_s:
            return self.scene
        document = without_sweep(self.document)
        document["scene"]["dt_s"] = dt_s
        return parse_point(document)

    def digest(self) -> str:
        """SHA-256 (hex) over the parsed document, the resolved values and the jaxad version."""
        return hashlib.sha256(canonical_json(self.identity()).encode()).hexdigest()

    def identity(self) -> dict:
        """What a store must match to be resumed: document, resolved values, version."""
        identity = {"document": self.document, "resolved": _resolved(self.scene),
                    "jaxad_version": __version__}
        if self.time_step_by_shear_rate:
            identity["time_step_by_shear_rate"] = True
        return identity


def _resolved(scene) -> dict:
    """The parsed scene as JSON-ready values: run length, seed, static config, values."""
    static = dataclasses.asdict(scene.static)
    static["effects"] = sorted(static["effects"])
    if not static["species_capacities"]:
        # a scene file never sets it (sizing does): left out, so that the hashes of the stores
        # made before the field existed still match
        del static["species_capacities"]
    # the runtime settings are hashed where they were when the committed stores were made, in
    # the static config, so that those stores' hashes still match
    static.update((name, value) for name, value in scene.values if name in RUNTIME_SETTINGS)
    values = tuple(pair for pair in scene.values if pair[0] not in RUNTIME_SETTINGS)
    return {"duration_s": scene.duration_s, "seed": scene.seed, "static": static,
            "values": json.loads(canonical_json(values))}


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep scene file, or a shipped one by name (`jaxad.scene.load_scene`
    explains the lookup).

    Arguments: `path` a file's path or a shipped scene's name.
    Returns: the `Sweep`. Raises: `SceneError` before anything runs."""
    text, source = read_scene_text(path)
    return parse_sweep(text, source=source)


def parse_sweep(text: str, source: str = "<string>") -> Sweep:
    """Validate a scene text with a `[sweep]` table.

    Arguments: `text` the TOML; `source` where it came from (messages).
    Returns: the `Sweep`. Raises: `SceneError` naming the first bad key."""
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SceneError(f"{source}: not valid TOML: {error}") from None
    table = document.get("sweep")
    if not isinstance(table, dict):
        raise SceneError(f"{source}: a sweep needs a [sweep] table naming at least one axis, "
                         "e.g. species.selectin.wall_density_per_um2 = [1, 10]")
    entries = [(path, value) for path, value in flatten(table) if path not in OPTIONS
               and path.split(".")[0] != ADAPTIVE_TABLE]
    cases = [value for path, value in entries if path == CASES_KEY]
    shear_rates = [value for path, value in entries if path == SHEAR_RATE_PATH]
    shear_rates += [case["flow"]["shear_rate_per_s"] for case in
                    (cases[0] if cases and isinstance(cases[0], list) else [])
                    if isinstance(case, dict) and isinstance(case.get("flow"), dict)
                    and "shear_rate_per_s" in case["flow"]]
    filled = _with_sweep_time_step(document, shear_rates)
    scene = parse_point(without_sweep(filled), source=source)  # [scene] is a table past here
    rule_chose_dt = "dt_s" not in document.get("scene", {}) and "dt_s" in filled.get("scene", {})
    by_shear_rate = rule_chose_dt and "trajectory" not in scene.static.effects
    document = filled
    options = {name: check(f"sweep.{name}", key, table.get(name, key.default))
               for name, key in OPTIONS.items()}
    adaptive = table.get(ADAPTIVE_TABLE, {})
    if not isinstance(adaptive, dict):
        raise SceneError("[sweep] adaptive must be a table of options ([sweep.adaptive])")
    if not entries:
        raise SceneError("[sweep] names no axis; add one such as "
                         "species.integrin.wall_density_per_um2 = [0, 1, 2, 4]")
    axes = tuple(case_axis(value, document, scene) if path == CASES_KEY
                 else make_axis(path, value, document, scene) for path, value in entries)
    refuse_repeated_keys(axes)
    rates = [value for point in range(math.prod(len(axis.values) for axis in axes))
             for path, value in point_settings(axes, point).items() if path == SHEAR_RATE_PATH]
    dt_above_rule(scene.static.dt_s, max(rates or [scene.value_dict()["shear_rate_per_s"]]),
                  stacklevel=2, integrator=scene.static.integrator)
    parsed = Sweep(scene=scene, document=document, text=text, axes=axes,
                   time_step_by_shear_rate=by_shear_rate, adaptive=tuple(adaptive.items()),
                   **options)
    if parsed.mode == "adaptive" or adaptive:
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
        largest = max(max(axis_values(SHEAR_RATE_PATH, rate)[0]) if isinstance(
            rate, (list, dict)) else float(rate) for rate in shear_rates)
    except (SceneError, TypeError, ValueError):  # left to the axis and case checks
        return document
    if largest <= 0:  # out of range: left to the point checks, which name the bad value
        return document
    integrator = scene_table.get("integrator", SCHEMA["scene"]["integrator"].default)
    return {**document, "scene": {**scene_table, "dt_s": default_dt_s(largest, integrator)}}
