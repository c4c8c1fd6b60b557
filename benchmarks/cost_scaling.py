"""How the cost of a run grows: with batch size, capacity, simulated duration and effects.

The scene is the calibrated selectin-only rolling scene (selectin 10 /µm², G 100 1/s,
implicit, dt 1e-5 s, float32). Every figure is the wall time of a second, compiled call of
`jaxad.simulate` (a one-chunk call compiles first), as cell-steps per second and wall seconds
per simulated cell-second, next to the roofline probe (`step_roofline.roofline`) at the same
batch and slots, run right after it in this process. Lines of the printed JSON object:

- `batch`: 1, 4, 16, …, 4096 cells, automatic capacity;
- `capacity`: 16, 64 and 256 bond slots, fixed (`fixed_sizes`), 256 cells;
- `duration`: 0.05 … 0.4 s, 64 cells, with and without a trajectory (one sample per ms); each
  in its own subprocess, so that its peak resident memory (`ru_maxrss`, JAX's CPU buffers
  included) is its own: without a trajectory it must stay flat, and wall time grow linearly;
- `effects`: 256 cells: the scene as is; with an integrin species (ICAM-1 4 /µm²); with a
  trajectory; without slip_on_rate.

Writes `cost_scaling.json` and `cost_scaling.png` to `--out`.

    python benchmarks/cost_scaling.py [--quick] [--out DIR] [--steps 1000]
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(__file__))

import jax  # noqa: E402
import numpy as np  # noqa: E402
from accuracy_cost import CHUNK_STEPS, machine, use_compilation_cache  # noqa: E402
from step_roofline import roofline  # noqa: E402

from jaxad.scene import parse_scene  # noqa: E402
from jaxad.simulate import simulate, sized_static  # noqa: E402

DT_S = 1e-5
SELECTIN = "[species.selectin]\nwall_density_per_um2 = 10.0\n"
INTEGRIN = "[species.integrin]\nwall_density_per_um2 = 4.0\n"
EFFECTS = {
    "selectin_only": ('["gravity", "repulsion", "slip_on_rate"]', SELECTIN),
    "two_species": ('["gravity", "repulsion", "slip_on_rate"]', SELECTIN + INTEGRIN),
    "with_trajectory": ('["gravity", "repulsion", "slip_on_rate", "trajectory"]', SELECTIN),
    "without_slip_on_rate": ('["gravity", "repulsion"]', SELECTIN),
    "with_tether_extraction": ('["gravity", "repulsion", "slip_on_rate", "tether_extraction"]',
                               SELECTIN),
}


def scene_for(steps, effects=EFFECTS["selectin_only"][0], species=SELECTIN):
    return parse_scene(f"""
[scene]
duration_s = {steps * DT_S}
dt_s = {DT_S}
chunk_steps = {CHUNK_STEPS}
effects = {effects}
trajectory_interval_s = 1e-3
{species}""")


def timed(scene, cells, capacity=None, probes=None):
    """Cost of a second call of `scene` on `cells` cells (capacity fixed if given)."""
    seeds = np.arange(cells)
    fixed = capacity is not None
    if fixed:
        static = sized_static(scene, scene.parameters())
        scene = scene.with_static(capacity=capacity, chunk_steps=static.chunk_steps,
                                  max_formations_per_step=static.max_formations_per_step,
                                  events_per_chunk=static.events_per_chunk)
    simulate(scene.replace(duration_s=min(scene.duration_s, CHUNK_STEPS * DT_S)), seeds=seeds,
             fixed_sizes=fixed)
    result = simulate(scene, seeds=seeds, fixed_sizes=fixed)
    cell_steps = cells * scene.total_steps / result.wall_time_s
    row = dict(cells=cells, capacity=int(result.capacity.max()),
               reruns=int(result.capacity_growths.max()),
               wall_s=result.wall_time_s, cell_steps_per_s=cell_steps,
               wall_s_per_simulated_cell_s=result.wall_time_s / (cells * scene.duration_s))
    if probes is not None:
        slots = row["capacity"] * len(scene.static.species_names)
        key = (cells, slots)
        if key not in probes:
            probes[key] = roofline(cells, slots, max(200, 200_000 // cells))
        row["roofline_cell_steps_per_s"] = max(probes[key]() for _ in range(2))
        row["fraction_of_roofline"] = cell_steps / row["roofline_cell_steps_per_s"]
    print(json.dumps(row), file=sys.stderr, flush=True)
    return row


def duration_case(duration_s, trajectory, cells):
    """One duration case, run in this (sub)process: wall time and peak resident memory."""
    use_compilation_cache()
    effects = EFFECTS["with_trajectory" if trajectory else "selectin_only"][0]
    scene = scene_for(round(duration_s / DT_S), effects)
    row = timed(scene, cells)
    return dict(row, duration_s=duration_s, trajectory=trajectory,
                peak_rss_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def duration_line(durations, cells):
    rows = []
    for trajectory in (False, True):
        for duration in durations:
            output = subprocess.run(
                [sys.executable, __file__, "--case", str(duration), str(int(trajectory)),
                 str(cells)], capture_output=True, text=True, check=True).stdout
            rows.append(json.loads(output.strip().splitlines()[-1]))
    return rows


def linearity(rows):
    """Least-squares slope of log(wall) against log(duration), without a trajectory (1:
    linear), and the ratio of the largest to the smallest peak memory, per trajectory flag."""
    plain = [r for r in rows if not r["trajectory"]]
    slope = np.polyfit(np.log([r["duration_s"] for r in plain]),
                       np.log([r["wall_s"] for r in plain]), 1)[0]
    memory = {}
    for flag in (False, True):
        peaks = [r["peak_rss_mib"] for r in rows if r["trajectory"] == flag]
        memory["with_trajectory" if flag else "without_trajectory"] = max(peaks) / min(peaks)
    return dict(log_wall_against_log_duration_slope=float(slope),
                peak_memory_ratio_largest_to_smallest=memory)


def plot(report, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 4, figsize=(17, 3.8))
    batch, capacity = report["batch"], report["capacity"]
    axes[0].plot([r["cells"] for r in batch], [r["cell_steps_per_s"] for r in batch], "o-",
                 label="jaxad")
    axes[0].plot([r["cells"] for r in batch], [r["roofline_cell_steps_per_s"] for r in batch],
                 "--", color="grey", label="roofline probe")
    axes[0].set(xscale="log", yscale="log", xlabel="batch (cells)",
                ylabel="cell-steps per second", title="Throughput against batch size")
    axes[1].plot([r["capacity"] for r in capacity],
                 [r["cell_steps_per_s"] for r in capacity], "o-", label="jaxad")
    axes[1].plot([r["capacity"] for r in capacity],
                 [r["roofline_cell_steps_per_s"] for r in capacity], "--", color="grey",
                 label="roofline probe")
    axes[1].set(xscale="log", yscale="log", xlabel="bond slots per species (capacity)",
                ylabel="cell-steps per second",
                title=f"Against capacity ({capacity[0]['cells']} cells)")
    memory = axes[2].twinx()
    for flag, style in ((False, "-"), (True, ":")):
        rows = [r for r in report["duration"] if r["trajectory"] == flag]
        label = "with trajectory" if flag else "no trajectory"
        axes[2].plot([r["duration_s"] for r in rows], [r["wall_s"] for r in rows], "o" + style,
                     color="tab:blue", label=f"wall time, {label}")
        memory.plot([r["duration_s"] for r in rows], [r["peak_rss_mib"] for r in rows],
                    "s" + style, color="tab:red", label=f"peak memory, {label}")
    axes[2].set(xlabel="simulated duration (s)", ylabel="wall time (s)",
                title=f"Against duration ({report['duration'][0]['cells']} cells)")
    memory.set_ylabel("peak resident memory (MiB)", color="tab:red")
    memory.legend(fontsize=6, loc="lower right")
    effects = report["effects"]
    axes[3].bar(range(len(effects)), [r["cell_steps_per_s"] for r in effects.values()])
    axes[3].set_xticks(range(len(effects)), [k.replace("_", " ") for k in effects],
                       rotation=20, fontsize=7)
    axes[3].set(ylabel="cell-steps per second",
                title=f"Effects ({next(iter(effects.values()))['cells']} cells)")
    for axis in axes[:3]:
        axis.legend(fontsize=6, loc="upper left")
    figure.suptitle("Cost scaling of the rolling scene (implicit, dt 1e-5 s, float32)",
                    fontsize=10)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="batches 1, 16, 256; capacities 16, 64; two short durations")
    parser.add_argument("--out", default="jaxad-output/cost_scaling")
    parser.add_argument("--steps", type=int, default=1000, help="steps per timed run")
    parser.add_argument("--case", nargs=3, help=argparse.SUPPRESS)
    arguments = parser.parse_args(argv)
    if arguments.case:
        duration, trajectory, cells = arguments.case
        print(json.dumps(duration_case(float(duration), bool(int(trajectory)), int(cells))))
        return None
    use_compilation_cache()
    started = time.perf_counter()
    quick = arguments.quick
    probes = {}
    scene = scene_for(arguments.steps)
    batches = (1, 16, 256) if quick else tuple(4**k for k in range(7))
    capacities = (16, 64) if quick else (16, 64, 256)
    effect_cells = 64 if quick else 256
    report = dict(
        machine=machine(), steps=arguments.steps, dt_s=DT_S,
        batch=[timed(scene, cells, probes=probes) for cells in batches],
        capacity=[timed(scene, effect_cells, capacity, probes) for capacity in capacities],
        duration=duration_line((0.01, 0.02) if quick else (0.05, 0.1, 0.2, 0.4),
                               16 if quick else 64),
        effects={name: timed(scene_for(arguments.steps, *variant), effect_cells, probes=probes)
                 for name, variant in EFFECTS.items()},
    )
    report["duration_scaling"] = linearity(report["duration"])
    selectin_only = report["effects"]["selectin_only"]["cell_steps_per_s"]
    report["effects_ratio_to_selectin_only"] = {
        name: row["cell_steps_per_s"] / selectin_only for name, row in report["effects"].items()}
    report["wall_s"] = time.perf_counter() - started
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "cost_scaling.json").write_text(json.dumps(report, indent=1))
    plot(report, out / "cost_scaling.png")
    print(json.dumps(report, indent=1))
    print(f"jax {jax.__version__}, total {report['wall_s']:.0f} s", file=sys.stderr)
    return report


if __name__ == "__main__":
    main()
