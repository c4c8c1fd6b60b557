"""A store's results as one `xarray.Dataset` laid out over the sweep's axes and `seed`, with
coordinates, units, the dt each point ran and the attrs that say what ran (`assemble_grid`).
"""

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..scene import SceneError
from .axes import Axis, CaseAxis, dimension_name
from .spec import Sweep
from .store import chunk_done, read_chunk, stored_sweep

if TYPE_CHECKING:  # xarray is imported where it is used
    import xarray as xr


def stored_time_steps(plans: list[dict], sweep: Sweep) -> np.ndarray:
    """The time step (s) every grid point ran (C order over the axes; NaN where none of
    `plans` runs it), as the store's plans recorded it, not as today's default rule would
    choose it: a store keeps the dt of the rule it ran (docs/results/studies.md, "Time step
    rules"). `plans`: the grid store's plan, or the plans of an adaptive store's rounds."""
    time_steps = np.full(sweep.points, np.nan)
    for plan in plans:
        for chunk in plan["chunks"]:
            points = np.asarray(chunk["cells"], np.int64) // sweep.seeds
            time_steps[points] = plan["buckets"][chunk["bucket"]]["dt_s"]
    return time_steps


def axis_coordinates(axis: Axis | CaseAxis) -> dict:
    """The dataset coordinates of one axis.

    Arguments: `axis` an `Axis` or the `CaseAxis`.
    Returns: name → (dimension, values, attrs): an axis's values along its dimension; for the
    cases, the case number along `case`, each key's values along it (named as an axis of that
    key would be) and the cases' names."""
    if not isinstance(axis, CaseAxis):
        return {axis.name: (axis.name, np.asarray(axis.values))}
    coords = {"case": ("case", np.arange(len(axis.values), dtype=np.int32),
                       {"units": "1", "long_name": "case number ([sweep] cases)"})}
    for column, (path, unit, doc) in enumerate(zip(axis.paths, axis.units, axis.docs,
                                                   strict=True)):
        name = dimension_name(path)
        coords[name] = ("case", np.array([case[column] for case in axis.values]),
                        {"units": unit, "long_name": doc, "scene_key": path})
    if any(axis.labels):
        coords["case_name"] = ("case", np.array(axis.labels, dtype=object),
                               {"long_name": "case name"})
    return coords


def assemble_grid(out: str | Path, partial: bool = False) -> "xr.Dataset":
    """A grid sweep's store as one `xarray.Dataset`, as `jaxad.sweep.assemble` describes it
    (which checks that `out` holds a store, and hands an adaptive sweep's to
    `jaxad.sweep.rounds.assemble`).

    Arguments: `out` the store's folder; `partial` whether to read the chunks finished so far
    (the others' cells NaN, `finished` says which ran).
    Returns: the dataset.
    Raises: `SceneError` if a chunk is missing (not `partial`) or if none has finished
    (`partial`)."""
    import xarray as xr

    manifest, sweep = stored_sweep(out)
    parts = []
    for index in range(len(manifest["plan"]["chunks"])):
        if chunk_done(out, index, delete_incomplete=False):
            parts.append(read_chunk(out, index))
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
    dataset = grid_dataset(sweep, manifest, cells, stored_time_steps([manifest["plan"]], sweep),
                           cells_run)
    if partial:
        dataset.attrs.update(cells_finished=cells_finished, cells_total=sweep.cells)
    return dataset


def grid_dataset(sweep: Sweep, manifest: dict, cells: "xr.Dataset", time_steps: np.ndarray,
                 cells_run: int) -> "xr.Dataset":
    """A per-cell dataset laid out over the axes and `seed`.

    Arguments: `sweep` the sweep; `manifest` its store's; `cells` the per-cell dataset over
    `cell`, every cell of the grid in order; `time_steps` the dt (s) per point; `cells_run`
    how many cells ran (for `simulated_cell_seconds`).
    Returns: the dataset with coordinates, `time_step_s` and the attrs of `assemble`."""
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
        jaxad_version=manifest["identity"]["jaxad_version"],
        duration_s=sweep.scene.duration_s,
        axes=" ".join(names[:-1]), scene_keys=" ".join(axis.path for axis in sweep.axes),
        simulated_cell_seconds=cells_run * sweep.scene.duration_s)
    ran = time_steps[np.isfinite(time_steps)]
    if len(ran) and np.all(ran == ran[0]):
        dataset.attrs["dt_s"] = float(ran[0])
    dataset.attrs["pause_window_s"] = float(sweep.scene.static.pause_window_steps
                                            * sweep.scene.static.dt_s)
    return dataset
