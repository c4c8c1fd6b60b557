"""The `[sweep.adaptive]` options of an adaptive sweep (`jaxad.adaptive`), checked before
anything runs: `options` validates a sweep's table against `OPTIONS` (declared with the map, in
`jaxad.analysis.lattice`) and gives the axis indices of the map.
"""

import dataclasses
from typing import Protocol

from ..analysis.lattice import OPTIONS
from ..parameters import SceneError, check
from .axes import Axis, CaseAxis

__all__ = ["OPTIONS", "AdaptiveSweep", "Options", "options"]


class AdaptiveSweep(Protocol):
    """What `options` reads of a `jaxad.sweep.Sweep` (which parses the `[sweep]` table with
    it, so this module names no `Sweep`)."""

    mode: str
    axes: tuple[Axis | CaseAxis, ...]
    seeds: int
    adaptive: tuple[tuple[str, object], ...]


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


def options(sweep: AdaptiveSweep) -> Options:
    """The adaptive options of a sweep, checked before anything runs.

    Arguments: `sweep` a `jaxad.sweep.Sweep` (or anything with its `AdaptiveSweep` fields).
    Returns: the `Options`. Raises: `SceneError` naming the key and its allowed values."""
    given = dict(sweep.adaptive)
    unknown = sorted(set(given) - set(OPTIONS))
    if unknown:
        raise SceneError(f"unknown key sweep.adaptive.{unknown[0]}; allowed: "
                         + ", ".join(OPTIONS))
    if sweep.mode != "adaptive":
        raise SceneError('[sweep.adaptive] needs [sweep] mode = "adaptive"')
    if any(isinstance(axis, CaseAxis) for axis in sweep.axes):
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
