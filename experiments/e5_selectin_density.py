"""E5: effect of selectin density, 1, 10, 30, 60 /µm², at ICAM-1 1 /µm² (docs/results/studies.md),
other parameters at the defaults of docs/design/overview.md (k_f0,int = 1000 1/s, G = 100 1/s).

Writes `e5_selectin_density.png` (trajectories, window-velocity distributions, paused fraction
with 68% bootstrap bands) and `e5_selectin_density.nc`, and prints V/V_H and the paused
fraction (mean ± standard error over seeds) at each density. `--quick`: 2 seeds × 0.2 s.

    python experiments/e5_selectin_density.py [--quick] [--seeds 4] [--duration 10] [--out DIR]
        [--from-store]
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from studies import trajectory_main  # noqa: E402


def main(argv=None):
    return trajectory_main(
        argv, __doc__, "e5_selectin_density",
        "[species.selectin]\n[species.integrin]\nwall_density_per_um2 = 1.0\n",
        "species.selectin.wall_density_per_um2", "[1, 10, 30, 60]", "ICAM-1 1 /µm²",
        "Effect of selectin density at ICAM-1 1 /µm²")


if __name__ == "__main__":
    main()
