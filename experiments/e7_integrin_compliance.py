"""E7: the E2 boundaries (V/V_H = 0.02 and 0.5 on selectin × ICAM-1 density) at integrin
reactive compliance γ_int = 0.4, 1.0, 4.0 Å, for k_f0,int = 1000 and 10 1/s
(docs/results/studies.md); other parameters at the defaults of docs/design/overview.md
(G = 100 1/s).

Writes `e7_integrin_compliance.png` (the boundaries of the six families overlaid, 68% bootstrap
bands over seeds) and `e7_integrin_compliance.nc`, and prints each boundary with its band.
`--quick`: a 3 × 4 density grid, 2 seeds × 0.2 s; full: 0 and 1–100 /µm² (15 log points).

    python experiments/e7_integrin_compliance.py [--quick] [--seeds 4] [--duration 10]
        [--out DIR] [--from-store | --partial]
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from studies import LOG_GRID_FULL, boundary_main  # noqa: E402


def main(argv=None):
    return boundary_main(
        argv, __doc__, "e7_integrin_compliance", "[species.selectin]\n[species.integrin]\n",
        [("species.integrin.gamma_angstrom", "[0.4, 1.0, 4.0]", "[0.4, 1.0, 4.0]"),
         ("species.integrin.kf0_per_s", "[10, 1000]", "[10, 1000]")],
        ("species.selectin.wall_density_per_um2", "[1, 10, 30]", LOG_GRID_FULL),
        ("species.integrin.wall_density_per_um2", "[0, 1, 4, 10]", LOG_GRID_FULL),
        "State boundaries for three integrin reactive compliances")


if __name__ == "__main__":
    main()
