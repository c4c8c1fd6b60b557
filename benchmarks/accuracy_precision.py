"""What float64 buys and costs: float32 against float64 at the default time step, paired per
seed (JSON).

Both precisions draw a seed's events from the same float32 uniforms
(`jaxad.simulate.EVENT_UNIFORM_DTYPE`), so a float32 run and the float64 run of the same seed
share their noise, and their per-seed difference measures the precision's own effect far more
tightly than two independent means would. For each reference scene of `accuracy_cost.py`
(rolling, boundary, firm, high shear) at its default dt (`jaxad.scene.default_dt_s`: 5e-5 s
at G = 100 1/s, 1e-5 s when results/accuracy/precision_paired.json was measured; 5e-6 s at
1000 1/s, 2e-6 s then), it runs float32 on `--seeds` seeds and float64 on their
first half (`accuracy_cost.FLOAT64_SEED_SHARE`), each for `--duration` s, and prints:

- the paired bias of float32 against float64 (% of the float64 mean) of mean V/V_H, paused
  fraction, mean bonds and mean bond lifetime, with its 95% CI and, for comparison, the CI of
  two independent means;
- the wall seconds per simulated cell-second of each precision and their ratio, measured in
  this process one after the other (the machine's load affects both alike).

About 10 minutes on the 2-core machine at the defaults (32 seeds × 1 s).

    python benchmarks/accuracy_precision.py [--seeds 32] [--duration 1.0] [--out FILE]
"""

import argparse
import json
import os
import platform
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

import accuracy_cost  # noqa: E402
from accuracy_report import STATISTICS  # noqa: E402

from jaxad.analysis import paired_bias  # noqa: E402
from jaxad.scene import default_dt_s  # noqa: E402


def compare(runner, scene, duration_s):
    """Per-statistic paired difference float32 − float64 and the cost of each, for one
    reference scene at its default dt."""
    dt = default_dt_s(scene.shear_rate_per_s)
    records = {precision: runner.run(scene, accuracy_cost.Setting(dt_s=dt, precision=precision),
                                     duration_s)
               for precision in ("float32", "float64")}
    double = records["float64"]["statistics"]
    single = records["float32"]["statistics"]
    difference = {}
    for name in STATISTICS:
        bias = paired_bias(single[name][:len(double[name])], double[name])
        scale = abs(float(np.nanmean(double[name])))
        difference[name] = {"bias_percent": 100 * bias["relative_bias"],
                            "ci_percent": 100 * bias["relative_ci"],
                            "unpaired_ci_percent": (100 * bias["unpaired_ci"] / scale
                                                    if scale else None),
                            "pairs": bias["pairs"]}
    cost = {precision: record["cost"]["wall_s_per_simulated_cell_s"]
            for precision, record in records.items()}
    return {"description": scene.description, "dt_s": dt,
            "invalid_cells": {p: r["invalid_cells"] for p, r in records.items()},
            "float32_minus_float64": difference,
            "wall_s_per_simulated_cell_s": cost,
            "float64_cost_ratio": cost["float64"] / cost["float32"]}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=32, help="float32 seeds (float64: half)")
    parser.add_argument("--duration", type=float, default=1.0, help="simulated s per run")
    parser.add_argument("--out", help="also write the JSON to this file")
    arguments = parser.parse_args(argv)
    if arguments.seeds < 4 or arguments.duration <= 0:
        parser.error("--seeds must be at least 4 (float64 pairs need 2) and --duration > 0")
    runner = accuracy_cost.Runner(arguments.seeds, lambda message: print(message, file=sys.stderr))
    scenes = accuracy_cost.reference_scenes(1.2)
    report = {"machine": platform.processor() or platform.machine(),
              "cpu_count": os.cpu_count(), "seeds": arguments.seeds,
              "float64_seeds": max(2, round(accuracy_cost.FLOAT64_SEED_SHARE * arguments.seeds)),
              "duration_s": arguments.duration,
              "scenes": {scene.name: compare(runner, scene, arguments.duration)
                         for scene in scenes}}
    text = json.dumps(report, indent=1)
    print(text)
    if arguments.out:
        with open(arguments.out, "w") as handle:
            handle.write(text + "\n")
    return report


if __name__ == "__main__":
    main()
