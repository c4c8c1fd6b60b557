"""A sweep's TOML document: its scene without `[sweep]`, keys set by dotted path, the point
scenes parsed without a warning each, and the `[sweep]` table's entries by dotted path.
"""

import json
import warnings
from collections.abc import Iterator

from ..scene import Scene, TimeStepWarning, parse_scene

RANGE_KEYS = {"log_from", "from", "to", "points", "with_zero"}
"""The keys of a range table (`{log_from = 1, to = 100, points = 12}`)."""


def without_sweep(document: dict) -> dict:
    """The base scene's document.

    Arguments: `document` a sweep's parsed TOML (JSON-serializable).
    Returns: a deep copy without its `[sweep]` table."""
    copy = json.loads(json.dumps(document))
    copy.pop("sweep", None)
    return copy


def set_path(document: dict, path: str, value: object) -> None:
    """Set a dotted scene key of a document in place, creating tables on the way.

    Arguments: `document` a parsed scene; `path` the key, such as "flow.shear_rate_per_s";
    `value` its new value (scene units)."""
    *tables, key = path.split(".")
    for table in tables:
        document = document.setdefault(table, {})
    document[key] = value


def parse_point(document: dict, source: str = "<string>") -> Scene:
    """`parse_scene` without its per-point `TimeStepWarning`: `parse_sweep` warns once, at the
    sweep's largest shear rate.

    Arguments: as `jaxad.scene.parse_scene`'s. Returns: the point's `Scene`."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TimeStepWarning)
        return parse_scene(document, source=source)


def flatten(table: dict, prefix: str = "") -> Iterator[tuple[str, object]]:
    """The entries of a nested table by dotted path.

    Arguments: `table` the table (such as `[sweep]`); `prefix` prepended to every path.
    Returns: an iterator of (dotted path, value) of every entry, nested tables walked into,
    range tables (`RANGE_KEYS`) kept whole."""
    for key, value in table.items():
        path = prefix + key
        if isinstance(value, dict) and not (set(value) & RANGE_KEYS):
            yield from flatten(value, path + ".")
        else:
            yield path, value
