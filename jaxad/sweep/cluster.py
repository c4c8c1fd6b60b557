"""A sweep's chunks on a Dask cluster: one task per pending chunk, each writing into the same
store (`jaxad.sweep.run(..., scheduler=...)`; docs/guide/cluster.md).
"""


def run_on_dask(scheduler, task, out, work: dict, bar, buckets: dict) -> None:
    """Run `task(str(out), index)` (`jaxad.sweep.run_stored_chunk`) as one Dask task per chunk
    `work` names (index: cost), reporting each record to `bar` (a
    `jaxad.progress.SweepProgress`; `buckets`: index → capacity bucket). `scheduler`: an
    address, a `dask.distributed.Client` or a cluster object; a client made here is closed
    at the end."""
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
