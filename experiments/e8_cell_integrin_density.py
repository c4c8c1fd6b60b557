"""E8: effect of the sphere-side β2-integrin density, 0, 1, 2, 4 /µm², with ICAM-1 in excess
(1000 /µm² on the wall, so the cell side limits integrin formation) and selectin 15 /µm²
(docs/results/studies.md), other parameters at the defaults of docs/design/overview.md (k_f0,int =
1000 1/s, G = 100 1/s).

Writes `e8_cell_integrin_density.png` (trajectories, window-velocity distributions, paused
fraction with 68% bootstrap bands) and `e8_cell_integrin_density.nc`, and prints V/V_H and the
paused fraction (mean ± standard error over seeds) at each density. `--quick`: 2 seeds × 0.2 s.

    python experiments/e8_cell_integrin_density.py [--quick] [--seeds 4] [--duration 10]
        [--out DIR] [--from-store]
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from studies import trajectory_main  # noqa: E402

BODY = """[species.selectin]
wall_density_per_um2 = 15.0
[species.integrin]
wall_density_per_um2 = 1000.0
limiting = "cell"
"""


def main(argv=None):
    return trajectory_main(
        argv, __doc__, "e8_cell_integrin_density", BODY,
        "species.integrin.cell_density_per_um2", "[0, 1, 2, 4]",
        "selectin 15 /µm², ICAM-1 1000 /µm²",
        "Effect of β2-integrin density on the cell, ICAM-1 in excess")


if __name__ == "__main__":
    main()
