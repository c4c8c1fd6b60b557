"""What the adaptive sweep would run on a full grid's lattice, replayed from the grid's store:
its share of the grid's simulated cell-seconds, its rounds, and its boundaries against the
grid's 68% bands at every x value. Nothing is simulated: a cell's result depends only on its
parameters and seed, so the adaptive rules (`jaxad.analysis.refine.replay`) read the cells
they would run from the grid's store.

    python benchmarks/adaptive_replay.py STORE --x SELECTIN_DIM --y ICAM_DIM
        [--start-stride 8] [--start-seeds 3] [--error-rate 0.05] [--refine-uncertain]

Prints one JSON object: the options, `cells` and `grid_cells`, `cost_ratio`, `rounds`, the
number of boundary values compared and of those that agree, and the rows that do not.
Example (the committed E2 store):

    python benchmarks/adaptive_replay.py results/studies/e2_run/store/e2_state_diagram \\
        --x selectin_wall_density_per_um2 --y integrin_wall_density_per_um2
"""

import argparse
import json
import time

from jaxad import adaptive, analysis, sweep


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("store", help="a complete grid sweep store")
    parser.add_argument("--x", required=True, help="dimension name of the map's x axis")
    parser.add_argument("--y", required=True, help="dimension name the boundaries cross")
    parser.add_argument("--start-stride", type=int, default=8)
    parser.add_argument("--start-seeds", type=int, default=None,
                        help="seeds of a new point (default min(3, the store's seeds))")
    parser.add_argument("--error-rate", type=float, default=0.05)
    parser.add_argument("--refine-uncertain", action="store_true")
    arguments = parser.parse_args(argv)
    started = time.perf_counter()
    full = analysis.label_states(sweep.assemble(arguments.store))
    chosen = {"start_stride": arguments.start_stride, "error_rate": arguments.error_rate,
              "refine_uncertain": arguments.refine_uncertain}
    if arguments.start_seeds is not None:
        chosen["start_seeds"] = arguments.start_seeds
    data = analysis.label_states(adaptive.replayed(full, arguments.x, arguments.y, **chosen))
    rows = adaptive.compare(data, full, arguments.x, arguments.y)
    crossings = [row for row in rows if row["grid"] is not None or row["adaptive"] is not None]
    print(json.dumps({
        "store": arguments.store, "options": chosen,
        "cells": data.attrs["cells_run"], "grid_cells": int(full["velocity_ratio"].size),
        "cost_ratio": data.attrs["simulated_cell_seconds"] / full.attrs["simulated_cell_seconds"],
        "rounds": data.attrs["rounds"],
        "points_run": int((data["seeds_run"].values > 0).sum()),
        "points_uncertain": int(data["uncertain"].values.sum()),
        "boundary_values": len(crossings),
        "agree": sum(row["agrees"] for row in crossings),
        "disagreeing": [row for row in crossings if not row["agrees"]],
        "wall_time_s": time.perf_counter() - started,
    }, indent=1))


if __name__ == "__main__":
    main()
