"""A sweep's chunks on a Dask cluster: one task per pending chunk, each writing into the same
store (`jaxad.sweep.run(..., scheduler=...)`; docs/guide/cluster.md).
"""

from collections.abc import Callable, Mapping
from pathlib import Path

from ..progress import SweepProgress


def run_on_dask(scheduler: object, task: Callable[[str, int], dict], out: str | Path,
                work: Mapping[int, float], bar: SweepProgress, buckets: Mapping[int, int]
                ) -> None:
    """Run each pending chunk of a store as one Dask task, reporting each record to `bar`.

    Arguments: `scheduler` an address, a `dask.distributed.Client` or a cluster object (a
    client made here is closed at the end); `task` called as `task(str(out), index)`
    (`jaxad.sweep.run_stored_chunk`), it returns the chunk's record; `out` the store's folder;
    `work` chunk index → cost (cell-steps) of the chunks to run; `bar` the
    `jaxad.progress.SweepProgress`; `buckets` chunk index → capacity bucket."""
    from dask.distributed import Client, as_completed

    if not isinstance(scheduler, Client):  # an address, or a cluster object
        scheduler = getattr(scheduler, "scheduler_address", scheduler)
    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        futures = {client.submit(task, str(out), index, pure=False): index for index in work}
        for future in as_completed(futures):
            index = futures[future]
            bar.chunk_done(future.result(), work[index], buckets[index])
    finally:
        if client is not scheduler:
            client.close()
