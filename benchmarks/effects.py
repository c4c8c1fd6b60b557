"""What simulating only the scene's effects saves (docs/design/overview.md, "Scenes"), measured in
one run.

Prints one JSON object with cell-steps per second (batch 256, float32, capacity 64) for:
- `selectin_only`: the selectin species alone;
- `selectin_plus_idle_integrin`: the same plus an integrin species whose on rate is 0, so the
  physics is identical but the step carries a second species' arrays;
- `with_trajectory`: selectin alone, recording a trajectory every 10 steps;
- `no_gravity_no_repulsion`: selectin alone, effects = [] (a test configuration);
and the ratios to `selectin_only`.

    python benchmarks/effects.py [--steps 2000] [--cells 256]
"""

import argparse
import json

import numpy as np

from jaxad.scene import parse_scene
from jaxad.simulate import simulate

SELECTIN = "[species.selectin]\nwall_density_per_um2 = 100.0\n"
VARIANTS = {
    "selectin_only": ('["gravity", "repulsion"]', SELECTIN),
    "selectin_plus_idle_integrin": ('["gravity", "repulsion"]',
                                    SELECTIN + "[species.integrin]\nkf0_per_s = 0.0\n"
                                    "wall_density_per_um2 = 100.0\n"),
    "with_trajectory": ('["gravity", "repulsion", "trajectory"]', SELECTIN),
    "no_gravity_no_repulsion": ("[]", SELECTIN),
}


DT_S = 1e-5
"""Time step (s) of every case, fixed so that `--steps` are steps and a trajectory sample is
every 10 of them, whatever the default dt (`jaxad.scene.default_dt_s`)."""


def rate(effects, species, steps, cells):
    scene = parse_scene(f"""
[scene]
duration_s = {steps * DT_S}
dt_s = {DT_S}
capacity = 64
chunk_steps = {steps}
effects = {effects}
trajectory_interval_s = 1e-4
{species}""")
    seeds = np.arange(cells)
    simulate(scene, seeds=seeds, progress=False)
    best = min(simulate(scene, seeds=seeds, progress=False).wall_time_s for _ in range(2))
    return cells * scene.total_steps / best


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--cells", type=int, default=256)
    arguments = parser.parse_args(argv)
    rates = {name: rate(*variant, arguments.steps, arguments.cells)
             for name, variant in VARIANTS.items()}
    baseline = rates["selectin_only"]
    print(json.dumps({"cell_steps_per_second": rates,
                      "ratio_to_selectin_only": {k: v / baseline for k, v in rates.items()}},
                     indent=1))


if __name__ == "__main__":
    main()
