"""The high-shear scene of `accuracy_cost.py` at small dt: where its bias reaches 2% (JSON).

Runs the `high_shear` reference scene (selectin 100 /µm², G = 1000 1/s) with the implicit
integrator in float32 at dt 1e-6 (the paired reference), 2e-6, 3e-6, 5e-6 and 1e-5 s,
`--seeds` (32) × 1 s, and prints the per-seed paired bias (% of the reference, with its 95% CI)
of mean V/V_H, mean bonds and mean bond lifetime, and the wall seconds per simulated
cell-second. About 4 minutes on the 2-core machine when quiet at 32 seeds, 4 at 64. Written to
complete accuracy_cost.py's dt range at high shear (docs/results/accuracy.md). `--shear-rate` and
`--time-steps` run the same densities at another shear rate and dts (the first dt is the
reference), to check the rule dt·G = 3e-3 between its two measured ends.

    python benchmarks/accuracy_high_shear.py [--seeds 32] [--out FILE]
    python benchmarks/accuracy_high_shear.py --shear-rate 400 --time-steps 1e-6 7.5e-6 1.5e-5
"""

import argparse
import dataclasses
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))

import accuracy_cost  # noqa: E402

TIME_STEPS_S = (1e-6, 2e-6, 3e-6, 5e-6, 1e-5)
STATISTICS = ("velocity_ratio", "mean_bonds", "mean_lifetime_s")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=32)
    parser.add_argument("--out", help="also write the JSON to this file")
    parser.add_argument("--shear-rate", type=float, default=1000.0, help="G (1/s)")
    parser.add_argument("--time-steps", type=float, nargs="+", default=TIME_STEPS_S,
                        help="dts (s), the first the paired reference")
    parser.add_argument("--integrator", default="implicit", choices=("implicit", "pade"),
                        help="the integrator of every dt, the reference's too")
    arguments = parser.parse_args(argv)
    runner = accuracy_cost.Runner(arguments.seeds,
                                  lambda message: print(message, file=sys.stderr))
    scene = next(s for s in accuracy_cost.reference_scenes(1.2) if s.name == "high_shear")
    if arguments.shear_rate != scene.shear_rate_per_s:
        scene = dataclasses.replace(
            scene, name=f"shear_{arguments.shear_rate:g}", shear_rate_per_s=arguments.shear_rate,
            description=f"selectin {scene.selectin:g} /µm², G {arguments.shear_rate:g} 1/s")
    records = {dt: runner.run(scene, accuracy_cost.Setting(dt_s=dt,
                                                           integrator=arguments.integrator), 1.0)
               for dt in arguments.time_steps}
    accuracy_cost.print_json(
        {"scene": scene.description, "integrator": arguments.integrator,
         "reference_dt_s": arguments.time_steps[0],
         "seeds": arguments.seeds, "duration_s": 1.0,
         "by_dt_s": accuracy_cost.bias_by_dt(records, STATISTICS)}, arguments.out)


if __name__ == "__main__":
    main()
