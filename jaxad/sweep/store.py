"""The hashed store of a sweep: `DIR/manifest.json` (scene text, hash, identity, plan), each
finished chunk as `DIR/chunks/chunk-NNNNN.nc` plus its record `chunk-NNNNN.json` (size and
SHA-256), written atomically; a chunk counts as done only when both match (`jaxad.sweep`,
"Store").
"""

import hashlib
import json
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..checkpoint import canonical_json, replace_atomically
from ..scene import SceneError, TimeStepWarning
from .plan import make_plan
from .spec import Sweep, parse_sweep

if TYPE_CHECKING:  # xarray is imported where it is used
    import xarray as xr

STORE_FORMAT = 2
"""Version of the store's layout, in every manifest. Format 2 names the growth count of each
cell `capacity_growths` in the chunk files; format 1 named it `reruns` (`read_chunk` reads
both)."""
READABLE_STORE_FORMATS = (1, 2)
"""Formats this code resumes and assembles."""

class StoreMismatch(SceneError):
    """A store folder holds another sweep's results."""


def chunk_paths(out: str | Path, index: int) -> tuple[Path, Path]:
    """`(netCDF file, JSON record)` of chunk `index` in the store folder `out`."""
    base = Path(out) / "chunks" / f"chunk-{index:05d}"
    return base.with_suffix(".nc"), base.with_suffix(".json")


def checkpoint_path(out: str | Path, index: int) -> Path:
    """Where chunk `index` of the store `out` saves its state while it runs
    (`jaxad.checkpoint`): an interrupted chunk resumes from it instead of from its start."""
    return chunk_paths(out, index)[0].with_suffix(".checkpoint")


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of the file `path`, read in blocks of 1 MiB."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_netcdf(dataset: "xr.Dataset", path: str | Path) -> None:
    """Write `dataset` to `path` (netCDF3 through scipy) atomically: temporary file + rename."""
    replace_atomically(path, lambda p: dataset.to_netcdf(p, engine="scipy"))


def write_json(path: str | Path, value: object) -> None:
    """Write `value` as JSON to `path` atomically (`jaxad.checkpoint.replace_atomically`)."""
    replace_atomically(path, lambda p: Path(p).write_text(json.dumps(value, indent=1)))


def chunk_done(out: str | Path, index: int, delete_incomplete: bool = True) -> bool:
    """Whether chunk `index` is complete in the store: its record exists and the netCDF file's
    size and SHA-256 match it. A chunk that is not complete is deleted (rerun, never merged),
    unless `delete_incomplete` is false: a reader (`assemble`) leaves alone a chunk that a
    running sweep may be writing."""
    data, record = chunk_paths(out, index)
    try:
        expected = json.loads(record.read_text())
        complete = (data.stat().st_size == expected["bytes"]
                    and file_sha256(data) == expected["sha256"])
    except (OSError, ValueError, KeyError, TypeError):
        complete = False
    if not complete and delete_incomplete:
        for path in (record, data):
            path.unlink(missing_ok=True)
    return complete


def open_store(sweep: Sweep, out: str | Path) -> dict:
    """Create the store folder `out` for `sweep`, or check that it holds this sweep.

    Returns: the manifest (with the plan). Raises: `StoreMismatch` naming what changed."""
    out = Path(out)
    manifest_path = out / "manifest.json"
    if manifest_path.exists():
        manifest = json.loads(manifest_path.read_text())
        if manifest.get("format") not in READABLE_STORE_FORMATS:
            raise StoreMismatch(f"{out} is a store of format {manifest.get('format')!r}, which "
                                f"this jaxad does not read ({READABLE_STORE_FORMATS}); use "
                                "another --out folder")
        if manifest.get("sweep_hash") != sweep.digest():
            raise StoreMismatch(
                f"{out} holds a different sweep, so it cannot be resumed: "
                + _differences(manifest.get("identity", {}), sweep.identity()) + ". "
                + _not_resumed_advice(out))
        if "plan" in manifest:
            check_planned_time_steps(manifest["plan"], sweep.point_time_steps(), out)
        return manifest
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    manifest = {"format": STORE_FORMAT, "sweep_hash": sweep.digest(), "scene_text": sweep.text,
                "identity": json.loads(canonical_json(sweep.identity()))}
    if sweep.mode == "adaptive":  # each round has a plan of its own (jaxad.adaptive)
        manifest["mode"] = "adaptive"
    else:
        manifest["plan"] = make_plan(sweep)
    write_json(manifest_path, manifest)
    return manifest


def planned_time_steps(plan: dict) -> list[float]:
    """The distinct time steps (s) a grid store's `plan` runs, ascending ([] for no buckets)."""
    return sorted({float(bucket["dt_s"]) for bucket in plan.get("buckets", ())})


def _distinct(time_steps: np.ndarray) -> list[float]:
    """The distinct values of `time_steps` (s), ascending."""
    return sorted(set(np.asarray(time_steps).tolist()))


def plan_runs_time_steps(plan: dict, time_steps: np.ndarray) -> bool:
    """Whether `plan` runs exactly the distinct time steps of `time_steps` (s, one per point,
    as `Sweep.point_time_steps`); True for a plan without buckets."""
    planned, given = planned_time_steps(plan), _distinct(time_steps)
    return not planned or (len(planned) == len(given)
                           and bool(np.allclose(planned, given, rtol=1e-9, atol=0)))


def check_planned_time_steps(plan: dict, time_steps: np.ndarray, out: Path,
                             folder: Path | None = None) -> None:
    """Refuse the store `out` if the `plan` of its manifest (or of its adaptive round in
    `folder`) does not run the time steps today's dt rule gives its points, `time_steps` (s,
    one per point or cell). Over a shear-rate axis the sweep's hash holds only the base scene's
    dt (the smallest), so a rule that moves only the others (a new cap) would otherwise resume
    the store at its old dt under the new rule's name.
    Raises: `StoreMismatch` naming both sets of dt."""
    if not plan_runs_time_steps(plan, time_steps):
        shown = lambda values: [float(f"{v:.6g}") for v in values]  # noqa: E731
        raise StoreMismatch(
            f"{folder or out} was planned with dt_s {shown(planned_time_steps(plan))} s, and "
            f"today's dt rule gives its points {shown(_distinct(time_steps))} s, so it cannot be "
            "resumed. "
            + _not_resumed_advice(out))


def _not_resumed_advice(out: Path) -> str:
    """What to do with a store that cannot be resumed."""
    return (f"Use another --out folder, or delete {out} to start over; to read its results as "
            "they were run, use jaxad.sweep.assemble (a study: --from-store).")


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
        elif json.loads(canonical_json(a)) != json.loads(canonical_json(b)):
            changes.append(f"{path} was {a!r}, now {b!r}")
    return "; ".join(changes[:6]) + ("; …" if len(changes) > 6 else "")


def stored_sweep(out: str | Path) -> tuple[dict, Sweep]:
    """`(manifest, Sweep)` of the store folder `out`, re-parsed without the `TimeStepWarning`
    that parsing it first gave."""
    manifest = json.loads((Path(out) / "manifest.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TimeStepWarning)
        return manifest, parse_sweep(manifest["scene_text"])


def read_chunk(out: str | Path, index: int) -> "xr.Dataset":
    """Chunk `index` of the store `out` as an `xarray.Dataset` over `cell`, loaded (the file
    closed), its variables named as `STORE_FORMAT`'s (a format-1 chunk's `reruns` read as
    `capacity_growths`)."""
    import xarray as xr

    with xr.open_dataset(chunk_paths(out, index)[0], engine="scipy") as part:
        part = part.load()
    return part.rename({"reruns": "capacity_growths"}) if "reruns" in part else part
