"""E6: the E2 boundaries (V/V_H = 0.02 and 0.5 on selectin × ICAM-1 density) at shear rates
G = 100, 400, 1000 1/s, for k_f0,int = 1000 and 10 1/s (docs/results/studies.md); other parameters
at the defaults (docs/design/overview.md).

Writes `e6_shear_rate.png` (the boundaries of the six families overlaid, 68% bootstrap bands over
seeds) and `e6_shear_rate.nc`, and prints each boundary with its band.
`--quick`: a 3 × 4 density grid, 2 seeds × 0.2 s; full: 0 and 1–100 /µm² (15 log points).
dt in full mode: the measured 2% rule at each shear rate (`jaxad.sweep`, "Time step"), 5e-5,
1.25e-5 and 5e-6 s with implicit Euler, 5e-5, 3.75e-5 and 1.5e-5 s with `--integrator pade` (the
run in docs/results/studies.md); `--quick` keeps 1e-5 s (`studies.QUICK_DT_S`).

    python experiments/e6_shear_rate.py [--quick] [--seeds 4] [--duration 10]
        [--integrator pade] [--out DIR] [--from-store | --partial]
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from studies import LOG_GRID_FULL, boundary_main  # noqa: E402


def main(argv=None):
    return boundary_main(
        argv, __doc__, "e6_shear_rate", "[species.selectin]\n[species.integrin]\n",
        [("flow.shear_rate_per_s", "[100, 400, 1000]", "[100, 400, 1000]"),
         ("species.integrin.kf0_per_s", "[10, 1000]", "[10, 1000]")],
        ("species.selectin.wall_density_per_um2", "[1, 10, 30]", LOG_GRID_FULL),
        ("species.integrin.wall_density_per_um2", "[0, 1, 4, 10]", LOG_GRID_FULL),
        "State boundaries at three shear rates")


if __name__ == "__main__":
    main()
