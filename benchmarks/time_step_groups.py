"""A sweep over shear rate with each rate at its own dt, against one dt; prints one JSON object.

The sweep: the two-receptor scene on the calibrated defaults, selectin 10 /µm², ICAM-1 0 and
4 /µm², G = 100, 400 and 1000 1/s. It runs twice in this process:
- `grouped`: the default, each shear rate at the measured rule's dt, min(5e-5 s, 5e-3 s / G):
  5e-5, 1.25e-5 and 5e-6 s (`jaxad.sweep`, "Time step");
- `one_dt`: the largest rate's rule dt (5e-6 s) everywhere, which every shear sweep ran
  before the time-step groups.

Both run chunks of one shear rate's cells (`chunk_cells` = 2 × seeds), so that the batch size,
which sets the cost per cell-step at small batches, is the same in both. For each: steady wall
seconds (compile excluded), compile seconds (0 for a program this process already compiled:
one_dt's is grouped's 5e-6 s one) and cell-steps, per chunk and in all, and the ratios
one_dt / grouped. Per point, V/V_H (seed mean ± standard error) in both and the
difference in combined standard errors: the rule keeps each dt's bias within 2% of the
converged value (docs/results/accuracy.md, "Defaults"), so the two agree to 2% plus seed noise.

    python benchmarks/time_step_groups.py [--seeds 8] [--duration 1.0] [--quick]
"""

import argparse
import json
import platform
import tempfile
from pathlib import Path

import numpy as np

from jaxad import sweep
from jaxad.scene import default_dt_s

SCENE = """[scene]
duration_s = {duration}
{dt_line}[species.selectin]
wall_density_per_um2 = 10.0
[species.integrin]
[sweep]
seeds = {seeds}
chunk_cells = {chunk_cells}
flow.shear_rate_per_s = [100, 400, 1000]
species.integrin.wall_density_per_um2 = [0, 4]
"""


def measure(text):
    """Run the sweep `text` in a fresh store; its costs and per-point V/V_H."""
    parsed = sweep.parse_sweep(text)
    with tempfile.TemporaryDirectory() as out:
        data = sweep.run(parsed, out, progress=False)
        records = [json.loads(p.read_text()) for p in sorted(Path(out).glob("chunks/*.json"))]
        plan = json.loads((Path(out) / "manifest.json").read_text())["plan"]
    chunks = []
    for chunk, record in zip(plan["chunks"], records, strict=True):
        bucket = plan["buckets"][chunk["bucket"]]
        chunks.append({"dt_s": bucket["dt_s"], "steady_s": record["wall_time_s"]
                       - record["compile_time_s"], "cell_steps": bucket["chunk_size"]
                       * round(parsed.scene.duration_s / bucket["dt_s"])})
    ratio = data["velocity_ratio"]
    return {
        "steady_s": sum(chunk["steady_s"] for chunk in chunks),
        "compile_s": sum(r["compile_time_s"] for r in records),
        "cell_steps": sum(chunk["cell_steps"] for chunk in chunks),
        "chunks": chunks,
        "programs": len(plan["buckets"]),
        "time_step_s": data["time_step_s"].values.tolist(),
        "velocity_ratio": ratio.mean("seed").values.tolist(),
        "velocity_ratio_se": (ratio.std("seed", ddof=1) / np.sqrt(ratio.sizes["seed"])
                              ).values.tolist(),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--duration", type=float, default=1.0, help="simulated seconds")
    parser.add_argument("--quick", action="store_true", help="2 seeds × 0.02 s")
    arguments = parser.parse_args(argv)
    seeds, duration = (2, 0.02) if arguments.quick else (arguments.seeds, arguments.duration)
    runs = {name: measure(SCENE.format(duration=duration, seeds=seeds, dt_line=dt_line,
                                       chunk_cells=2 * seeds))
            for name, dt_line in (("grouped", ""), ("one_dt", f"dt_s = {default_dt_s(1000.0)}\n"))}
    grouped, one = runs["grouped"], runs["one_dt"]
    difference = (np.array(grouped["velocity_ratio"]) - np.array(one["velocity_ratio"]))
    combined = np.hypot(np.array(grouped["velocity_ratio_se"]), np.array(one["velocity_ratio_se"]))
    report = {
        "machine": platform.machine(), "seeds": seeds, "duration_s": duration,
        "axes": {"shear_rate_per_s": [100, 400, 1000], "icam_per_um2": [0, 4]},
        **runs,
        "ratios_one_dt_over_grouped": {
            "cell_steps": one["cell_steps"] / grouped["cell_steps"],
            "steady_s": one["steady_s"] / grouped["steady_s"]},
        "velocity_ratio_difference_in_standard_errors": np.divide(
            difference, combined, out=np.zeros_like(difference), where=combined > 0).tolist(),
    }
    print(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    main()
