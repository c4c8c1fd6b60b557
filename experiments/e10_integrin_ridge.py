"""E10's integrin ridge: which integrin on rates k_f0 and reactive compliances γ make wild-type
cells roll at the measured in vivo velocities (E10 of docs/results/studies.md, G = 1000 1/s).

E10 fits the integrin's k_f0 and γ to one velocity. The shipped data have no E-selectin-/- row,
so that velocity is wild-type's, and one velocity cannot fix two parameters: the fit's
curvature has a zero eigenvalue (docs/results/gradients.md, "E10"). This map shows the ridge the fit
moves along, the (k_f0, γ) pairs at which wild-type's simulated mean velocity equals each
wild-type row's.

Scene: wild-type (selectin and integrin bonds, `jaxad.fit.GENOTYPE_SPECIES`) with E10's
constants (`jaxad.fit.E10_SPECIES`: E-selectin γ 0.18 Å, k_r0 2.4 1/s, k_f0 84 1/s; integrin
k_r0 0.1 1/s), the selectin wall density of E10's first step (`--selectin-density`, default
`SELECTIN_DENSITY_PER_UM2`) and ICAM-1 at its default 4 /µm², at the default dt (5e-6 s at
1000 1/s). Swept: integrin k_f0 10–3162 1/s (11 log points; E10's box is 10–1000 1/s) × γ
0.01–1 Å (7 log points), 4 seeds × 1 s (the length of the fits it explains). `--quick`: a
3 × 3 grid, 2 seeds × 0.05 s.

Writes `e10_integrin_ridge.png` (the velocity map with the level sets at the wild-type rows'
velocities and their 68% bootstrap bands over seeds, and E10's 1-s fit marked) and
`e10_integrin_ridge.nc`, and prints each level set. The level sets are of the seeds'
geometric-mean velocity (`jaxad.analysis.boundary`); the fit's loss uses the arithmetic mean.

    python experiments/e10_integrin_ridge.py [--quick] [--seeds 4] [--duration 1] [--out DIR]
        [--from-store] [--selectin-density 60]
"""

import sys
from pathlib import Path

import tomllib

sys.path.insert(0, str(Path(__file__).resolve().parent))

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from studies import crossing_text, parse, run, runs_described, save, scene_text  # noqa: E402

from jaxad import fit, plot  # noqa: E402
from jaxad.analysis import boundary  # noqa: E402

STUDY = "e10_integrin_ridge"
ON_RATE, COMPLIANCE = "integrin_kf0_per_s", "integrin_gamma_angstrom"
SELECTIN_DENSITY_PER_UM2 = 60.0
"""E10's first step at 1 s (8 seeds): the selectin density fitted to the CD18-/- rows, 60.0
[56.8, 63.4] /µm² (docs/results/gradients.md, "E10")."""
FIT_AT_1_S = (0.077, 541.0)
"""E10's integrin fit at 1 s × 4 seeds, (γ in Å, k_f0 in 1/s), from a start of (0.39, 100)
(docs/results/gradients.md, "E10"; results/e10/e10_1s_integrin_after_noise_fix.json)."""


def _table(name, values):
    fields = "".join(f"{key} = {value}\n" for key, value in values.items())
    return f"[species.{name}]\n{fields}"


def main(argv=None):
    arguments, out = parse(
        __doc__.splitlines()[0], STUDY, argv, quick_duration=0.05, duration=1.0,
        add_options=lambda parser: parser.add_argument(
            "--selectin-density", type=float, default=SELECTIN_DENSITY_PER_UM2,
            help="selectin wall density (1/µm²), E10's first step (default: its 1-s fit)"))
    density = arguments.selectin_density
    selectin = {**fit.E10_SPECIES["selectin"], "wall_density_per_um2": density}
    body = (f"[flow]\nshear_rate_per_s = {fit.E10_SHEAR_RATE_PER_S}\n"
            + _table("selectin", selectin) + _table("integrin", fit.E10_SPECIES["integrin"]))
    on_rates = ("{log_from = 10, to = 1000, points = 3}" if arguments.quick
                else "{log_from = 10, to = 3162.3, points = 11}")
    compliances = ("{log_from = 0.01, to = 1, points = 3}" if arguments.quick
                   else "{log_from = 0.01, to = 1, points = 7}")
    data = run(scene_text(arguments.duration, arguments.seeds, body,
                          f"species.integrin.kf0_per_s = {on_rates}\n"
                          f"species.integrin.gamma_angstrom = {compliances}\n"),
               out, STUDY, arguments.from_store)
    rows = [row for row in fit.load_rolling_data() if row.genotype == "wild-type"]
    levels = {f"wild-type, {' '.join(row.source.split()[:4])}": row.mean_um_per_s
              for row in rows}
    free = float(data["hydrodynamic_velocity_um_per_s"].mean())
    for label, velocity in levels.items():
        found = boundary(data, velocity / free, COMPLIANCE, ON_RATE)
        text = "; ".join(f"{float(g):.3g} Å: {crossing_text(found, i)}"
                         for i, g in enumerate(found[COMPLIANCE].values))
        print(f"{label} ({velocity:g} µm/s): integrin on rate (1/s) at γ = {text}")
    figure, ax = plt.subplots(figsize=(7.6, 6.2))
    plot.velocity_map(data, COMPLIANCE, ON_RATE, levels, ax=ax,
                      title="Wild-type rolling velocity against the integrin's kinetics")
    ax.plot(np.log10(FIT_AT_1_S[0]), np.log10(FIT_AT_1_S[1]), "w*", ms=12,
            label="E10's fit at 1 s")
    ax.axhline(np.log10(1000.0), color="darkgrey", lw=1.2, ls=":",
               label="top of E10's on-rate range")
    ax.legend(fontsize=7, loc="lower left")
    ran = tomllib.loads(data.attrs["scene_text"])["species"]["selectin"]  # as the store ran
    save(figure, out, STUDY, f"E10: selectin {ran['wall_density_per_um2']:g} /µm², ICAM-1 "
                             f"4 /µm², shear rate {fit.E10_SHEAR_RATE_PER_S:g} 1/s "
                             f"({runs_described(data)})")
    return data


if __name__ == "__main__":
    main()
