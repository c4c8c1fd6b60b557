"""A sweep's TOML document: its scene without `[sweep]`, keys set by dotted path, the point
scenes parsed without a warning each, and the `[sweep]` table's entries by dotted path.
"""

import json
import warnings

from ..scene import TimeStepWarning, parse_scene

RANGE_KEYS = {"log_from", "from", "to", "points", "with_zero"}
"""The keys of a range table (`{log_from = 1, to = 100, points = 12}`)."""


def without_sweep(document: dict) -> dict:
    """A deep copy of `document` without its `[sweep]` table: the base scene's document."""
    copy = json.loads(json.dumps(document))
    copy.pop("sweep", None)
    return copy


def set_path(document: dict, path: str, value) -> None:
    """Set the dotted scene key `path` (such as "flow.shear_rate_per_s") of `document` to
    `value`, creating tables on the way."""
    *tables, key = path.split(".")
    for table in tables:
        document = document.setdefault(table, {})
    document[key] = value


def parse_point(document: dict, source: str = "<string>"):
    """`parse_scene` without its per-point `TimeStepWarning`: `parse_sweep` warns once, at the
    sweep's largest shear rate."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TimeStepWarning)
        return parse_scene(document, source=source)


def flatten(table: dict, prefix: str = ""):
    """(dotted path, value) of every entry of `table`, nested tables walked into, range tables
    (`RANGE_KEYS`) kept whole."""
    for key, value in table.items():
        path = prefix + key
        if isinstance(value, dict) and not (set(value) & RANGE_KEYS):
            yield from flatten(value, path + ".")
        else:
            yield path, value
