"""A sweep's axes: a numeric scene key over a list or a range of values (`Axis`), or points
picked by hand (`CaseAxis`, `[sweep] cases`), each value checked by the scene's own rules
before anything runs; and the settings of a grid point (C order over the axes).
"""

import dataclasses
import itertools
import json
import math
from collections.abc import Sequence

import numpy as np

from ..scene import SCHEMA, SPECIES_SCHEMA, Key, Scene, SceneError
from ..state import RUNTIME_SETTINGS, SPECIES
from .document import RANGE_KEYS, flatten, parse_point, set_path, without_sweep

STATIC_SECTIONS = ("scene", "analysis")
"""Tables whose keys change the compiled program or the run length: never an axis, except the
runtime settings among them (`jaxad.state.RUNTIME_SETTINGS`, such as
analysis.pause_threshold_um_per_s), which are values of each cell."""
SHEAR_RATE_PATH = "flow.shear_rate_per_s"
"""The shear rate's scene key, whose axis sets each point's dt (`jaxad.sweep`, "Time step")."""


def dimension_name(path: str) -> str:
    """The dataset dimension (or coordinate) of the scene key `path`: without "species." and
    with "." → "_" (species.selectin.wall_density_per_um2 → selectin_wall_density_per_um2)."""
    return path.removeprefix("species.").replace(".", "_")


CASES_KEY = "cases"
"""`[sweep] cases = [{...}, ...]` (or `[[sweep.cases]]` tables): points picked by hand, each a
table of scene keys with numbers (dotted or nested) and an optional `name`."""


@dataclasses.dataclass(frozen=True)
class Axis:
    """One sweep axis: a scene key `path`, its increasing `values` (in the scene's units), and
    whether they are log-spaced (`log`, used by analysis and plots)."""

    path: str
    values: tuple[float, ...]
    log: bool
    unit: str
    doc: str

    @property
    def name(self) -> str:
        """Dimension name (`dimension_name` of the path)."""
        return dimension_name(self.path)


@dataclasses.dataclass(frozen=True)
class CaseAxis:
    """The sweep's list of cases (`[sweep] cases`): each case sets the scene keys `paths` to its
    own `values` (a tuple per case, in `paths` order), so the cases are points picked by hand
    rather than a grid. `labels` names each case ("" where a case has no `name`); `units` and
    `docs` describe each path."""

    paths: tuple[str, ...]
    values: tuple[tuple[float, ...], ...]
    labels: tuple[str, ...]
    units: tuple[str, ...]
    docs: tuple[str, ...]
    name = "case"
    path = "case"
    log = False

    def settings(self, index: int) -> dict[str, float]:
        """{path: value} (scene units) of case `index`."""
        return dict(zip(self.paths, self.values[index], strict=True))


def axis_key(path: str, scene: Scene) -> Key:
    """The schema `Key` of a sweepable path.

    Arguments: `path` a dotted scene key; `scene` the base scene (which species it has).
    Returns: the key's `Key`.
    Raises: `SceneError` saying why the path cannot be swept."""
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
    elif parts[0] in STATIC_SECTIONS and len(parts) == 2 and parts[1] not in RUNTIME_SETTINGS:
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


def axis_values(path: str, value: list | dict) -> tuple[list[float], bool]:
    """An axis's values from its list or range table.

    Arguments: `path` the axis's scene key (for messages); `value` a list of numbers or a
    range table (`RANGE_KEYS`), in the key's scene unit.
    Returns: `(values, log-spaced)`.
    Raises: `SceneError` for an empty, non-increasing or malformed axis."""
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


def make_axis(path: str, value: list | dict, document: dict, scene: Scene) -> Axis:
    """An `Axis` whose every value passes the scene's own checks without changing the compiled
    program.

    Arguments: `path` the scene key; `value` its list or range table; `document` the sweep's
    parsed TOML; `scene` its base scene.
    Returns: the `Axis`. Raises: `SceneError` naming the path and the allowed range."""
    key = axis_key(path, scene)
    values, log = axis_values(path, value)
    base = without_sweep(document)
    for number in values:  # every value through the scene's own checks, before anything runs
        set_path(base, path, number)
        refuse_unless_same_program(base, scene, f"axis {path}",
                                   f"{path} changes the compiled program; it cannot be swept")
    return Axis(path=path, values=tuple(values), log=log, unit=key.unit, doc=key.doc)


def refuse_unless_same_program(point_document: dict, scene: Scene, where: str,
                               changed: str) -> None:
    """Parse one point's document with the scene's own checks, and refuse it if it would
    compile another program than the base scene's.

    Arguments: `point_document` the point's scene document; `scene` the base scene; `where`
    and `changed` the `[sweep]` entry named by the error of a failed check and of a changed
    program.
    Raises: `SceneError`."""
    try:
        point = parse_point(point_document)
    except SceneError as error:
        raise SceneError(f"[sweep] {where}: {error}") from None
    if point.static != scene.static:
        raise SceneError(f"[sweep] {changed}")


def case_axis(value: list, document: dict, scene: Scene) -> CaseAxis:
    """The `CaseAxis` of `[sweep] cases`: every case sets the same numeric, sweepable keys and
    passes the scene's own checks without changing the compiled program.

    Arguments: `value` the list of case tables; `document` the sweep's parsed TOML; `scene` its
    base scene.
    Returns: the `CaseAxis`. Raises: `SceneError` naming the case and key."""
    if not isinstance(value, list) or not value or not all(isinstance(c, dict) for c in value):
        raise SceneError("[sweep] cases must be a non-empty list of tables, e.g. cases = "
                         "[{species.selectin.wall_density_per_um2 = 10}, ...]")
    settings, labels = [], []
    for number, case in enumerate(value):
        name = case.get("name", "")
        if not isinstance(name, str):
            raise SceneError(f"[sweep] case {number}: name must be a string, got {name!r}")
        fields = {path: v for path, v in flatten({k: v for k, v in case.items()
                                                   if k != "name"})}
        if not fields:
            raise SceneError(f"[sweep] case {number} sets no scene key")
        for path, v in fields.items():
            axis_key(path, scene)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise SceneError(f"[sweep] case {number}: {path} must be a finite number, got "
                                 f"{v!r}")
        if settings and set(fields) != set(settings[0]):
            raise SceneError(f"[sweep] case {number} sets {sorted(fields)}, but case 0 sets "
                             f"{sorted(settings[0])}; every case must set the same keys")
        settings.append(fields)
        labels.append(name)
    paths = tuple(settings[0])
    base = without_sweep(document)
    for number, fields in enumerate(settings):
        point = json.loads(json.dumps(base))
        for path, v in fields.items():
            set_path(point, path, float(v))
        refuse_unless_same_program(point, scene, f"case {number}",
                                   f"case {number} changes the compiled program")
    keys = [axis_key(path, scene) for path in paths]
    return CaseAxis(paths=paths,
                    values=tuple(tuple(float(f[path]) for path in paths) for f in settings),
                    labels=tuple(labels), units=tuple(k.unit for k in keys),
                    docs=tuple(k.doc for k in keys))


def point_settings(axes: Sequence[Axis | CaseAxis], point: int) -> dict[str, float]:
    """The scene keys one grid point sets (`Sweep.point_values`).

    Arguments: `axes` the sweep's axes; `point` the point's index, C order over the axes.
    Returns: {path: value} in scene units."""
    shape = tuple(len(axis.values) for axis in axes)
    values = {}
    for axis, index in zip(axes, np.unravel_index(point, shape), strict=True):
        if isinstance(axis, CaseAxis):
            values.update(axis.settings(index))
        else:
            values[axis.path] = axis.values[index]
    return values


def refuse_repeated_keys(axes: Sequence[Axis | CaseAxis]) -> None:
    """Raise `SceneError` if two axes (or an axis and the cases) set the same key."""
    seen = set()
    for axis in axes:
        for path in (axis.paths if isinstance(axis, CaseAxis) else (axis.path,)):
            if path in seen:
                raise SceneError(f"[sweep] {path} is set by two axes (or by an axis and the "
                                 "cases); set each key once")
            seen.add(path)
