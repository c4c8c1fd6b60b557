"""E3: effect of ICAM-1 density, 0, 1, 2, 4 /µm², at selectin 10 /µm² (docs/results/studies.md),
other parameters at the defaults of docs/design/overview.md (k_f0,int = 1000 1/s, G = 100 1/s).

Writes `e3_icam_density.png` (trajectories, window-velocity distributions, paused fraction with
68% bootstrap bands) and `e3_icam_density.nc`, and prints V/V_H and the paused fraction (mean ±
standard error over seeds) at each density. `--quick`: 2 seeds × 0.2 s.

    python experiments/e3_icam_density.py [--quick] [--seeds 4] [--duration 10] [--out DIR]
        [--from-store]
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from studies import trajectory_main  # noqa: E402


def main(argv=None):
    return trajectory_main(
        argv, __doc__, "e3_icam_density",
        "[species.selectin]\nwall_density_per_um2 = 10.0\n[species.integrin]\n",
        "species.integrin.wall_density_per_um2", "[0, 1, 2, 4]", "selectin 10 /µm²",
        "Effect of ICAM-1 density at selectin 10 /µm²")


if __name__ == "__main__":
    main()
