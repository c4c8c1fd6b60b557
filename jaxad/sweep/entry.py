"""The user's entry points, `run` and `assemble`, for either mode: a grid sweep runs every chunk
of its plan (`jaxad.sweep.execute`) and is assembled as a grid (`jaxad.sweep.assembly`); an
adaptive sweep (`[sweep] mode = "adaptive"`) runs and assembles its rounds
(`jaxad.sweep.rounds`).
"""

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from ..scene import SceneError
from . import rounds
from .assembly import assemble_grid
from .execute import run_chunks
from .spec import Sweep
from .store import open_store

if TYPE_CHECKING:  # xarray is imported where it is used
    import xarray as xr


def run(sweep: Sweep, out: str | Path, progress: bool = True, scheduler: object = None,
        stream: TextIO | None = None) -> "xr.Dataset":
    """Run every chunk of `sweep` not yet in the store `out`, then assemble the dataset.

    `scheduler`: a Dask scheduler address, `dask.distributed.Client` or cluster object (such as
    dask-jobqueue's `SLURMCluster`) to run one chunk per task; default: here, one chunk after
    another. An adaptive sweep (`[sweep] mode = "adaptive"`) runs its rounds instead and
    returns their dataset (`jaxad.adaptive.run`).

    Arguments: `sweep` the sweep; `out` the store's folder; `progress` whether to show the
    progress line over chunks, on `stream` (None: stderr); `scheduler` as above.
    Returns: `assemble(out)`.
    """
    if sweep.mode == "adaptive":
        return rounds.run(sweep, out, progress=progress, scheduler=scheduler, stream=stream)
    stream = sys.stderr if stream is None else stream
    manifest = open_store(sweep, out)
    header = (f"[jaxad sweep] {sweep.cells} cells ({sweep.points} points × {sweep.seeds} "
              "seeds)")
    run_chunks(sweep, out, manifest["plan"], progress, scheduler, stream, header)
    return assemble(out)


def assemble(out: str | Path, partial: bool = False) -> "xr.Dataset":
    """The store's results as one `xarray.Dataset`: dimensions = the sweep's axes, `seed`
    (and `velocity_ratio_bin`, `time_s` where recorded); coordinates with units; the scene
    text, sweep hash and the jaxad version that ran it in attrs. Every chunk must be complete,
    unless `partial`. An adaptive sweep's store gives the dataset of its finished rounds
    (`jaxad.adaptive.assemble`; `partial` does not apply).

    It reads the store as it was run and does not check it against today's code, so it also
    assembles a store that `run` would refuse to resume (one an earlier default dt rule ran:
    `time_step_s` and `dt_s` are the dt it ran). The attr `simulated_cell_seconds` is the
    simulated time of the cells read (cells × `duration_s`). It never writes to the store, so
    it may read one that a sweep is still running.

    `partial`: read the chunks finished so far, for a look at a long sweep before it ends.
    The cells of the others are NaN in every per-cell variable (integer ones become float64),
    `finished` (int8 0/1 per cell) says which cells ran, and the attrs `cells_finished` and
    `cells_total` count them.

    Arguments: `out` the store's folder; `partial` as above.
    Returns: the dataset.
    Raises: `SceneError` if `out` holds no store, if a chunk is missing (not `partial`) or if
    none has finished (`partial`)."""
    path = Path(out) / "manifest.json"
    if not path.is_file():
        raise SceneError(f"{out} holds no sweep store (no manifest.json); run the sweep first")
    if json.loads(path.read_text()).get("mode") == "adaptive":
        return rounds.assemble(out)
    return assemble_grid(out, partial)
