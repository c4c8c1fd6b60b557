"""E9: the neutrophil-activation state diagram: β2-integrin density on the cell × k_f0,int
(10–1000 1/s), with selectin 40 /µm² and ICAM-1 1000 /µm² (in excess, so the cell side limits
integrin formation), at G = 100 and 1000 1/s and γ_int = 0.4, 1.0, 4.0 Å (docs/results/studies.md).

Writes `e9_activation_diagram.png` (the V/V_H = 0.02 and 0.5 boundaries along the integrin
density for each k_f0,int, one curve per (G, γ_int), 68% bootstrap bands over seeds) and
`e9_activation_diagram.nc`, and prints each boundary with its band. `--quick`: 3 on rates × 4
densities, 2 seeds × 0.2 s; full: k_f0,int 10–1000 (9 log points) × 0 and 1–100 /µm².
dt in full mode: the measured 2% rule at each shear rate (`jaxad.sweep`, "Time step"), 5e-5 s at
100 and 5e-6 s at 1000 1/s with implicit Euler, 5e-5 and 1.5e-5 s with `--integrator pade`
(the run in docs/results/studies.md); `--quick` keeps 1e-5 s (`studies.QUICK_DT_S`).

    python experiments/e9_activation_diagram.py [--quick] [--seeds 4] [--duration 10]
        [--integrator pade] [--out DIR] [--from-store | --partial]
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from studies import LOG_GRID_FULL, boundary_main  # noqa: E402

BODY = """[species.selectin]
wall_density_per_um2 = 40.0
[species.integrin]
wall_density_per_um2 = 1000.0
limiting = "cell"
"""


def main(argv=None):
    return boundary_main(
        argv, __doc__, "e9_activation_diagram", BODY,
        [("flow.shear_rate_per_s", "[100, 1000]", "[100, 1000]"),
         ("species.integrin.gamma_angstrom", "[0.4, 1.0, 4.0]", "[0.4, 1.0, 4.0]")],
        ("species.integrin.kf0_per_s", "[10, 100, 1000]",
         "{log_from = 10, to = 1000, points = 9}"),
        ("species.integrin.cell_density_per_um2", "[0, 1, 10, 100]", LOG_GRID_FULL),
        "Activation state diagram: where integrin density and on rate arrest the cell")


if __name__ == "__main__":
    main()
