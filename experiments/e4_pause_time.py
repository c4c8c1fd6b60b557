"""E4: pause time: the percentage of time a cell is paused (window velocity below the pause
threshold, `[analysis]` keys) vs ICAM-1 density 0–5 /µm² at selectin 10 /µm², and vs selectin
density 1–60 /µm² at ICAM-1 = 1 and 3 /µm² (docs/results/studies.md); other parameters at the
defaults of docs/design/overview.md (k_f0,int = 1000 1/s, G = 100 1/s).

Writes `e4_pause_time.png` (two panels of curves with 68% bootstrap bands over seeds) and
`e4_pause_time_icam.nc`, `e4_pause_time_selectin.nc`, and prints each point's paused
percentage (mean ± standard error). `--quick`: 2 seeds × 0.2 s.

    python experiments/e4_pause_time.py [--quick] [--seeds 4] [--duration 10] [--out DIR]
        [--from-store]
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import matplotlib.pyplot as plt  # noqa: E402
from studies import parse, run, runs_described, save, scene_text  # noqa: E402

from jaxad import plot  # noqa: E402
from jaxad.analysis import seed_band  # noqa: E402

STUDY = "e4_pause_time"
SELECTIN, ICAM = "selectin_wall_density_per_um2", "integrin_wall_density_per_um2"


def _print(data, along, label):
    band = seed_band(data["paused_fraction"])
    for index, value in enumerate(data[along].values):
        print(f"{label}, {plot.axis_label(data[along]).split(' (')[0]} {value:g}: paused "
              f"{100 * float(band['mean'][index]):.1f} ± "
              f"{100 * float(band['standard_error'][index]):.1f} %")
    return band


def main(argv=None):
    arguments, out = parse(__doc__.splitlines()[0], STUDY, argv)
    species = "[species.selectin]\nwall_density_per_um2 = 10.0\n[species.integrin]\n"
    icam = run(scene_text(arguments.duration, arguments.seeds, species,
                          "species.integrin.wall_density_per_um2 = [0, 1, 2, 3, 4, 5]"),
               out, f"{STUDY}_icam", arguments.from_store)
    selectin = run(scene_text(arguments.duration, arguments.seeds, species,
                              "species.integrin.wall_density_per_um2 = [1, 3]\n"
                              "species.selectin.wall_density_per_um2 = [1, 3, 10, 30, 60]"),
                   out, f"{STUDY}_selectin", arguments.from_store)
    figure, (left, right) = plt.subplots(1, 2, figsize=(13, 4.6))
    plot.pause_curves([("selectin 10 /µm²", icam[ICAM].values, _print(icam, ICAM, "selectin 10"))],
                      plot.axis_label(icam[ICAM]), ax=left,
                      title="Time paused vs ICAM-1 density")
    curves = []
    for value in selectin[ICAM].values:
        member = selectin.sel({ICAM: value})
        label = f"ICAM-1 {value:g} /µm²"
        curves.append((label, member[SELECTIN].values, _print(member, SELECTIN, label)))
    plot.pause_curves(curves, plot.axis_label(selectin[SELECTIN]), ax=right,
                      title="Time paused vs selectin density")
    right.set_xscale("log")
    save(figure, out, STUDY, f"How long cells pause ({runs_described(icam)})")
    return icam, selectin


if __name__ == "__main__":
    main()
