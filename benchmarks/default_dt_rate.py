"""Simulated cell-seconds per wall second at the default time step (issue 8's target: ≥ 100).

The scenes set no dt_s, so each runs at the measured 2% rule dt = min(5e-5 s, 5e-3 s / G)
(`jaxad.scene.default_dt_s`): the calibrated selectin-only rolling scene (selectin 10 /µm²,
implicit, float32, automatic capacity) at G = 100 1/s (dt 5e-5 s) and at G = 1000 1/s
(dt 5e-6 s), and the high-shear reference scene of docs/results/accuracy.md (selectin 100 /µm²,
G = 1000 1/s). Each figure is the wall time of a second call of `jaxad.simulate` over `--steps`
steps of `--cells` cells (the first call, one chunk, compiles; host loop, reducers and transfers
included), as simulated cell-seconds per wall second and cell-steps per second.

In the same run, the classic algorithm (`jaxad.reference`, one cell, explicit Euler) on the
rolling scene at G = 100 1/s at `REFERENCE_DT_S`, the largest explicit dt whose V/V_H bias
stays under 2% there (docs/results/accuracy.md, "Implicit against explicit"): both sides of
`speed_up_at_equal_error` are then within issue 8's 2%, and its target is ≥ 1000×. The
reference's figure is the wall time of its time loop for `--reference-seconds`.

    python benchmarks/default_dt_rate.py [--cells 256] [--steps 20000] [--reference-seconds 0.05]
"""

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

from accuracy_cost import machine  # noqa: E402
from reference_rate import reference_rate  # noqa: E402

from jaxad.scene import parse_scene  # noqa: E402
from jaxad.simulate import simulate  # noqa: E402

SCENES = {
    "rolling, G 100": (10.0, 100.0),
    "rolling, G 1000": (10.0, 1000.0),
    "high shear (selectin 100), G 1000": (100.0, 1000.0),
}
"""Name: (selectin density on the wall in 1/µm², wall shear rate G in 1/s)."""

TARGET_CELL_SECONDS_PER_WALL_SECOND = 100.0
"""Issue 8's goal for the calibrated rolling scene at the chosen defaults, batch 256."""

REFERENCE_DT_S = 1e-6
"""Explicit Euler's largest dt (s) with |bias of V/V_H| + CI ≤ 2% on the rolling scene at
G = 100 1/s (docs/results/accuracy.md, `benchmarks/accuracy_cost.py`), also the validator's
limit for explicit (`jaxad.scene.DT_LIMIT_S`)."""

TARGET_SPEED_UP_AT_EQUAL_ERROR = 1000.0
"""Issue 8's goal against the reference implementation at equal error, batched."""


def scene_for(selectin, shear_rate):
    """The calibrated defaults with selectin only, at `selectin` /µm² and G = `shear_rate` 1/s."""
    return parse_scene(f"[flow]\nshear_rate_per_s = {shear_rate}\n"
                       f"[species.selectin]\nwall_density_per_um2 = {selectin}\n")


def rate(selectin, shear_rate, cells, steps):
    """Cost of `steps` default-dt steps of `cells` cells of the scene (selectin, G)."""
    scene = scene_for(selectin, shear_rate)
    dt = scene.static.dt_s
    scene = scene.replace(duration_s=steps * dt)
    seeds = np.arange(cells)
    simulate(scene.replace(duration_s=min(steps, scene.static.chunk_steps) * dt), seeds=seeds,
             progress=False)
    result = simulate(scene, seeds=seeds, progress=False)
    wall = result.wall_time_s
    return dict(selectin_per_um2=selectin, shear_rate_per_s=shear_rate, dt_s=dt, cells=cells,
                steps=scene.total_steps, capacity=int(result.capacity.max()),
                velocity_ratio=float(np.mean(result.velocity_ratio)), wall_s=wall,
                cell_seconds_per_wall_second=cells * scene.total_steps * dt / wall,
                cell_steps_per_second=cells * scene.total_steps / wall,
                invalid_cells=int(np.sum(~result.valid)))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, default=256, help="batch size")
    parser.add_argument("--steps", type=int, default=20000, help="timed steps per scene")
    parser.add_argument("--reference-seconds", type=float, default=0.05,
                        help="simulated seconds of the reference's one cell (default 0.05)")
    arguments = parser.parse_args(argv)
    rows = {}
    for name, (selectin, shear_rate) in SCENES.items():
        rows[name] = rate(selectin, shear_rate, arguments.cells, arguments.steps)
        print(json.dumps({name: rows[name]}), file=sys.stderr, flush=True)
    reference = reference_rate(scene_for(*SCENES["rolling, G 100"]), arguments.reference_seconds,
                               dt_s=REFERENCE_DT_S)
    print(json.dumps({"reference": reference}), file=sys.stderr, flush=True)
    speed_up = (rows["rolling, G 100"]["cell_seconds_per_wall_second"]
                / reference["simulated_cell_seconds_per_second"])
    print(json.dumps({"machine": machine(), "scenes": rows,
                      "target_cell_seconds_per_wall_second":
                          TARGET_CELL_SECONDS_PER_WALL_SECOND,
                      "reference_at_equal_error": reference,
                      "speed_up_at_equal_error": speed_up,
                      "target_speed_up_at_equal_error": TARGET_SPEED_UP_AT_EQUAL_ERROR},
                     indent=1))


if __name__ == "__main__":
    started = time.perf_counter()
    main()
    print(f"total {time.perf_counter() - started:.0f} s", file=sys.stderr)
