"""E1: sample trajectories of the three adhesive states (docs/results/studies.md).

(selectin, ICAM-1) = (1, 0), (10, 0), (10, 4) /µm², k_f0,int = 1000 1/s, G = 100 1/s, other
parameters at the defaults (docs/design/overview.md). Several seeds per point. Writes
`e1_trajectories.png` (x(t) of every seed) and `e1_trajectories.nc` (trajectories and per-seed
statistics, with units) into the `--out` folder (default `jaxad-output/e1`), and prints V/V_H (mean
± standard error over seeds) and the state of each point.

    python experiments/e1_trajectories.py [--quick] [--seeds 8] [--duration 10] [--out DIR]

`--quick` simulates 0.2 s with 4 seeds (CI).
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from jaxad.analysis import classify, standard_error  # noqa: E402
from jaxad.scene import parse_scene  # noqa: E402
from jaxad.simulate import simulate  # noqa: E402

POINTS = ((1.0, 0.0), (10.0, 0.0), (10.0, 4.0))


def scene_for(selectin, icam, duration):
    return parse_scene(f"""
[scene]
duration_s = {duration}
effects = ["gravity", "repulsion", "slip_on_rate", "trajectory"]
trajectory_interval_s = {max(1e-3, duration / 500)}
[species.selectin]
wall_density_per_um2 = {selectin}
[species.integrin]
wall_density_per_um2 = {icam}
kf0_per_s = 1000.0
""")


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated s per run")
    parser.add_argument("--out", default="jaxad-output/e1",
                        help="output folder (default jaxad-output/e1, created if missing)")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return parser


def main(argv=None):
    arguments = build_parser().parse_args(argv)
    seeds, duration = (4, 0.2) if arguments.quick else (arguments.seeds, arguments.duration)
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    figure, (axis, zoom) = plt.subplots(1, 2, figsize=(12, 4.5),
                                        gridspec_kw={"width_ratios": [1.4, 1]})
    datasets = []
    for number, (selectin, icam) in enumerate(POINTS):
        result = simulate(scene_for(selectin, icam, duration), seeds=np.arange(seeds),
                          progress=not arguments.quiet)
        ratio = result.velocity_ratio
        mean, error = ratio.mean(), standard_error(ratio)
        state = classify(mean)
        label = f"selectin {selectin:g}, ICAM-1 {icam:g} /µm²: V/V_H = {mean:.3g} ± {error:.2g}"
        print(f"{label} ({state})")
        trajectory = result.trajectory
        for seed in range(seeds):
            if seed < 3:  # a closer look at a few runs: pauses, and the arrests of firm adhesion
                window = trajectory["time_s"] <= min(duration, 2.0)
                zoom.plot(trajectory["time_s"][window],
                          trajectory["distance_um"][seed][window]
                          - trajectory["distance_um"][seed][0], color=f"C{number}", lw=0.8)
            axis.plot(trajectory["time_s"], trajectory["distance_um"][seed],
                      color=f"C{number}", lw=0.8, label=label if seed == 0 else None)
        datasets.append(xr.Dataset(
            {
                "distance_um": (("seed", "time_s"), trajectory["distance_um"],
                                {"units": "um", "long_name": "distance travelled"}),
                "velocity_ratio": ("seed", ratio, {"units": "1", "long_name": "V / V_H"}),
                "mean_bonds_selectin": ("seed", result.mean_bonds["selectin"]),
                "mean_bonds_integrin": ("seed", result.mean_bonds["integrin"]),
                "paused_fraction": ("seed", result.paused_fraction),
            },
            coords={"seed": np.arange(seeds), "time_s": trajectory["time_s"],
                    "selectin_per_um2": selectin, "icam_per_um2": icam},
        ).expand_dims("point"))
    axis.set_xlabel("time (s)")
    axis.set_ylabel("distance x (µm)")
    axis.set_title("Sample trajectories of the three states (G = 100 1/s)")
    axis.legend(fontsize=8)
    zoom.set_yscale("symlog", linthresh=1.0)
    zoom.set_xlabel("time (s)")
    zoom.set_ylabel("distance from the first sample (µm, log above 1 µm)")
    zoom.set_title("The first 2 s of three runs each: stop and go")
    figure.tight_layout()
    figure.savefig(out / "e1_trajectories.png", dpi=120)
    combined = xr.concat(datasets, dim="point", coords="different", compat="equals")
    combined.to_netcdf(out / "e1_trajectories.nc")
    print(f"wrote {out / 'e1_trajectories.png'} and {out / 'e1_trajectories.nc'}")


if __name__ == "__main__":
    main()
