"""E2: the two-receptor state diagram, selectin × ICAM-1 wall density, at k_f0,int = 1000, 100
and 10 1/s (docs/results/studies.md), other parameters at the defaults of docs/design/overview.md
(G = 100 1/s).

Writes `e2_state_diagram.png` (the map at k_f0,int = 1000 1/s, then the firm-adhesion and the
no-adhesion boundaries of the three k_f0,int overlaid, with 68% bootstrap bands over seeds) and
`e2_state_diagram.nc` (the labelled sweep), and prints each boundary with its band.

    python experiments/e2_state_diagram.py [--quick] [--seeds 4] [--duration 10] [--out DIR]
        [--from-store] [--adaptive]

Full mode: densities 0 and 1–100 /µm² (15 log points), 4 seeds × 10 s. `--quick`: 4 × 4
densities, 2 seeds × 0.2 s.

`--adaptive` maps the same lattice adaptively (`jaxad.adaptive`: up to `--seeds` seeds per
point, a start every 8th lattice point, refined where states differ) into
`OUT/store/e2_state_diagram_adaptive`, and writes `e2_state_diagram_adaptive.png` and `.nc`.
When `OUT/store/e2_state_diagram` holds the full grid of the same lattice, seeds and duration,
it also prints a table of every boundary at every selectin density against the grid's 68% band
and the two runs' simulated cell-seconds, and writes it to `e2_adaptive_comparison.json`.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import matplotlib.pyplot as plt  # noqa: E402
from studies import (  # noqa: E402
    LOG_GRID_FULL,
    boundary_families,
    compare_with_grid,
    parse,
    run,
    runs_described,
    save,
    scene_text,
)

from jaxad import plot  # noqa: E402
from jaxad.analysis import FIRM_ADHESION_RATIO, NO_ADHESION_RATIO  # noqa: E402

STUDY = "e2_state_diagram"
SELECTIN, ICAM = "selectin_wall_density_per_um2", "integrin_wall_density_per_um2"
ON_RATE = "integrin_kf0_per_s"
ADAPTIVE = ('mode = "adaptive"\n', '[sweep.adaptive]\nx = "species.selectin.wall_density_per_um2"'
            '\ny = "species.integrin.wall_density_per_um2"\n')
"""The lines an adaptive E2 adds to its [sweep] table, and its [sweep.adaptive] table."""


def _adaptive_option(parser):
    parser.add_argument("--adaptive", action="store_true",
                        help="map the lattice adaptively (up to --seeds seeds per point) and "
                             "compare with the full grid's store in OUT when there is one")


def main(argv=None):
    arguments, out = parse(__doc__.splitlines()[0], STUDY, argv, add_options=_adaptive_option)
    selectin = "[0, 1, 10, 30]" if arguments.quick else LOG_GRID_FULL
    icam = "[0, 1, 4, 10]" if arguments.quick else LOG_GRID_FULL
    mode, table = ADAPTIVE if arguments.adaptive else ("", "")
    text = scene_text(arguments.duration, arguments.seeds,
                      "[species.selectin]\n[species.integrin]\n",
                      f"{mode}species.integrin.kf0_per_s = [10, 100, 1000]\n"
                      f"species.selectin.wall_density_per_um2 = {selectin}\n"
                      f"species.integrin.wall_density_per_um2 = {icam}\n{table}")
    study = f"{STUDY}_adaptive" if arguments.adaptive else STUDY
    data = run(text, out, study, arguments.from_store)
    figure, axes = plt.subplots(1, 3, figsize=(21, 5.4))
    plot.state_map(data.sel({ON_RATE: 1000.0}), SELECTIN, ICAM, ax=axes[0],
                   title="Adhesive states, integrin on rate 1000 1/s")
    levels = (FIRM_ADHESION_RATIO, NO_ADHESION_RATIO)
    boundary_families(data, [ON_RATE], SELECTIN, ICAM, levels, axes[1:])
    save(figure, out, study,
         f"Two-receptor state diagram ({runs_described(data)}, shear rate 100 1/s)")
    if arguments.adaptive:
        compare_with_grid(data, out / "store" / STUDY, [ON_RATE], SELECTIN, ICAM, levels,
                          out / "e2_adaptive_comparison.json")
    return data


if __name__ == "__main__":
    main()
