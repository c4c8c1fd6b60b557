"""What a bond-capacity overflow costs: growth in place against a run sized right from the start.

The cells are dense, firm two-receptor points like E2's densest bucket (selectin 37–52,
ICAM-1 52–100 /µm², k_f0,int 100 1/s, 4 seeds each, the calibrated defaults otherwise). Each
line runs the same cells and seeds once, in this process, after `jax.clear_caches()`, so that
every line pays its own compilations (growth compiles one program per size it passes):

- `sized`: `jaxad.simulate`'s automatic sizes (twice the molecules of a full contact disk, the
  scene's capacity raised out of the way);
- `grown_from_64`, `grown_from_16`: started at 64 (the default capacity, which E2's densest
  cells outgrow) or 16 slots with the same sizes otherwise (`fixed_sizes`), grown in place
  where a cell overflows (`jaxad.simulate`, "Overflow").

Printed per line: wall seconds (compilations included), the final capacity, the growths, the
most bonds a cell held, and, against `sized`, the largest relative difference in V/V_H and
whether every cell's peak bond count is the same: growth must change the cost, not the result
(up to float rounding of sums over slots). `wall_ratio` is each line's wall time over
`sized`'s, measured in this run.

Before growth in place (2026-12-15) the host reran the overflowed cells from t = 0 in a batch
of their own: on 64 cells of E2's chunk 10 × 1 s from 64 slots that took 81.8 s against 46.5 s
grown in place and 38.2 s sized right, with identical V/V_H (docs/design/algorithms.md, item 4).

    python benchmarks/overflow_growth.py [--quick] [--duration 1.0]
"""

import argparse
import dataclasses
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))

import jax  # noqa: E402
import numpy as np  # noqa: E402
from accuracy_cost import machine  # noqa: E402

from jaxad import sweep  # noqa: E402
from jaxad.simulate import MAX_CAPACITY, simulate, sized_static  # noqa: E402

SELECTIN_PER_UM2 = (37.3, 51.8)
ICAM_PER_UM2 = (51.8, 72.0, 100.0)
SEEDS = 4


def sweep_for(duration_s, quick):
    """The benchmark's cells as a sweep (points in C order, `SEEDS` seeds each)."""
    selectin, icam = (SELECTIN_PER_UM2[-1:], ICAM_PER_UM2[-1:]) if quick else (
        SELECTIN_PER_UM2, ICAM_PER_UM2)
    return sweep.parse_sweep(f"""
[scene]
duration_s = {duration_s}
dt_s = 1e-5
[species.selectin]
[species.integrin]
kf0_per_s = 100.0
[sweep]
seeds = {SEEDS}
species.selectin.wall_density_per_um2 = {list(selectin)}
species.integrin.wall_density_per_um2 = {list(icam)}
""")


def cells_for(grid):
    """Parameters and seeds of every cell of `grid` (cell = point · seeds + seed index, as in
    `jaxad.sweep`)."""
    cells = np.arange(grid.cells)
    return (sweep.point_parameters(grid, cells // grid.seeds),
            grid.scene.seed + cells % grid.seeds)


def run_line(scene, parameters, seeds, start_capacity):
    jax.clear_caches()
    if start_capacity is None:
        sized, fixed = scene.with_static(capacity=MAX_CAPACITY), False
    else:
        automatic = sized_static(scene, parameters)
        sized = scene.replace(static=dataclasses.replace(automatic, capacity=start_capacity))
        fixed = True
    started = time.perf_counter()
    result = simulate(sized, parameters, seeds, fixed_sizes=fixed)
    wall = time.perf_counter() - started
    return result, wall


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one point, 0.05 s (a test)")
    parser.add_argument("--duration", type=float, default=1.0, help="simulated seconds")
    arguments = parser.parse_args(argv)
    duration = 0.05 if arguments.quick else arguments.duration
    grid = sweep_for(duration, arguments.quick)
    scene = grid.scene
    parameters, seeds = cells_for(grid)
    lines, reference = {}, None
    for name, start in (("sized", None), ("grown_from_64", 64), ("grown_from_16", 16)):
        result, wall = run_line(scene, parameters, seeds, start)
        peaks = np.maximum(*result.max_bonds.values())
        line = dict(wall_s=round(wall, 2), capacity=int(result.capacity.max()),
                    growths_triggered=int(result.reruns.sum()),
                    overflow_cells=int(result.overflow.sum()), max_bonds=int(peaks.max()))
        if reference is None:
            reference = (result.velocity_ratio, peaks, wall)
        else:
            line["velocity_ratio_max_relative_difference"] = float(np.max(
                np.abs(result.velocity_ratio - reference[0]) / np.abs(reference[0])))
            line["peak_bonds_identical"] = bool(np.array_equal(peaks, reference[1]))
        line["wall_ratio"] = round(wall / reference[2], 3)
        lines[name] = line
    print(json.dumps(dict(machine=machine(), cells=len(seeds), simulated_s=duration,
                          lines=lines), indent=1))
    return lines


if __name__ == "__main__":
    main()
