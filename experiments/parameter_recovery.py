"""Parameter recovery at full length (issue 7, item 5): two parameters at once, from targets of
the exact model.

Two genotypes at G = 100 1/s on the calibrated defaults (docs/design/model.md), as in E10's mapping
(`jaxad.fit.GENOTYPE_SPECIES`): CD18-/- (selectin bonds only) and wild-type (selectin and
integrin bonds), with ICAM-1 at `ICAM_PER_UM2`. At the true parameters (`TRUTH`: selectin
density 10 /µm², integrin k_f0 30 1/s, where the wild-type cell rolls and its velocity depends
on both) the **exact** model (`jaxad.fit.predict`) gives each genotype's mean velocity and its
standard error over `--target-seeds` seeds that the fit never uses. `jaxad.fit.fit` then fits
both parameters at once from `START` (2.5× and 10× off), with the pathwise gradient of the
smoothed model on its own seeds (`--seeds`), or with `--estimator spsa` CRN-SPSA, or
`--estimator differences` CRN central differences, of the exact model; `--final-learning-rate`
decays Adam's step to it (cosine) by the last step. The fitted values, their 68% curvature
intervals, the relative errors and whether each interval holds the truth are printed as JSON
and written to `parameter_recovery.json` with a figure of the parameter paths
(`parameter_recovery.png`) under `--out`.

What limits the recovery is the targets' own noise: their standard error over seeds sets the
interval a perfect fitter would report (the curvature interval of `jaxad.fit`, which weights
each row by sem² + the fit's own noise²).

    python experiments/parameter_recovery.py [--quick] [--target-seeds 32]
        [--out jaxad-output/parameter_recovery] [fit settings: --duration 2 --seeds 16
        --steps 30 --restarts 1 --learning-rate 0.2 --final-learning-rate LR
        --estimator pathwise|spsa|differences --perturbation 0.1]
"""

import argparse
import dataclasses
import json
import time
from pathlib import Path

from jaxad import fit

SHEAR_RATE_PER_S = 100.0
ICAM_PER_UM2 = 2.0
"""Wild-type's ICAM-1 density (/µm²): between E2's firm-adhesion boundaries at selectin
10 /µm² for k_f0,int 10 and 100 1/s (6.3 and 0.94 /µm², docs/results/studies.md), so the wild-type
cell rolls at the truth and its velocity falls with k_f0 (0.054, 0.037, 0.014 V/V_H at k_f0
10, 30, 100 1/s; 8 seeds × 2 s)."""

TRUTH = {"selectin.density_per_um2": 10.0, "integrin.kf0_per_s": 30.0}
START = {"selectin.density_per_um2": 25.0, "integrin.kf0_per_s": 300.0}
BOX = {"selectin.density_per_um2": (1.0, 100.0), "integrin.kf0_per_s": (10.0, 1000.0)}
"""The true values, the starts and the boxes (scene units: /µm² and 1/s); the box of k_f0 is
E10's (10–1000 1/s)."""

RECOVERY_TOLERANCE = 0.15
"""Issue 7's criterion: each parameter recovered within 15%."""

TARGET_SEED_OFFSET = 1000
"""The targets' seeds start here, so that the fit's seeds (0, 1, …) never see their noise."""

DEFAULTS = fit.Settings(duration_s=2.0, seeds=tuple(range(16)), steps=30, restarts=1,
                        learning_rate=0.2)
"""The fit's settings (START is up to ln 10 = 2.3 from the truth in ln θ)."""

QUICK = dataclasses.replace(DEFAULTS, duration_s=0.05, seeds=(0, 1), steps=2)
QUICK_TARGET_SEEDS = 2


def species_values(values):
    """The genotypes' species entries (scene keys) at `values` (`TRUTH`'s keys)."""
    return {"selectin": {"wall_density_per_um2": values["selectin.density_per_um2"]},
            "integrin": {"wall_density_per_um2": ICAM_PER_UM2,
                         "kf0_per_s": values["integrin.kf0_per_s"]}}


def rows_of(groups):
    """Data rows (`jaxad.fit.Row`) with the targets' means and standard errors as measured."""
    return [fit.Row(number, "exact model at the truth", group["genotype"],
                    group["simulated_um_per_s"], group["simulated_sem_um_per_s"],
                    SHEAR_RATE_PER_S, "")
            for number, group in enumerate(groups, start=1)]


def targets(settings, seeds):
    """Each genotype's exact-model mean velocity and sem (µm/s) at `TRUTH` over `seeds`."""
    placeholders = [fit.Row(number, "placeholder", genotype, 1.0, None, SHEAR_RATE_PER_S, "")
                    for number, genotype in enumerate(("CD18-/-", "wild-type"), start=1)]
    groups = fit.predict(placeholders, dataclasses.replace(settings, seeds=tuple(seeds)),
                         species_values(TRUTH))
    return [{key: value for key, value in group.items() if key != "rows"} for group in groups]


def summary(report):
    """Truth, fitted value, 68% interval, relative error and verdicts per parameter."""
    out = {}
    for name, truth in TRUTH.items():
        entry = report["fitted"][name]
        low, high = entry["interval_68"]
        error = entry["value"] / truth - 1.0
        out[name] = {"truth": truth, "start": START[name], "fitted": entry["value"],
                     "interval_68": entry["interval_68"], "relative_error": error,
                     "within_tolerance": abs(error) <= RECOVERY_TOLERANCE,
                     "truth_in_interval_68": low <= truth <= high}
    return out


def figure(report, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = plt.subplots(1, len(TRUTH) + 1, figsize=(4.6 * (len(TRUTH) + 1), 4))[1]
    for panel, (name, truth) in zip(panels, TRUTH.items(), strict=False):
        path = report["parameter_history"][name]
        panel.plot(range(len(path)), path, marker="o", label="fit (best start)")
        panel.axhline(truth, color="k", linestyle="--", label="truth")
        low, high = report["fitted"][name]["interval_68"]
        panel.axhspan(low, high, color="C0", alpha=0.15, label="68% interval")
        panel.set_yscale("log")
        unit = "/µm²" if "density" in name else "1/s"
        panel.set_xlabel("optimiser step")
        panel.set_ylabel(f"{name.replace('_per_um2', '').replace('_per_s', '')} ({unit})")
        panel.legend(fontsize=8)
    panels[-1].plot(report["loss_history"], marker="o")
    panels[-1].set_yscale("log")
    panels[-1].set_xlabel("optimiser step")
    panels[-1].set_ylabel("loss (mean squared standardised residual)")
    plt.suptitle("Recovering two known parameters from exact-model velocities")
    plt.tight_layout()
    plt.savefig(out / "parameter_recovery.png", dpi=120)
    plt.close()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a pipeline check (seconds)")
    parser.add_argument("--target-seeds", type=int, default=32)
    parser.add_argument("--out", default="jaxad-output/parameter_recovery")
    fit.add_settings_options(parser, DEFAULTS)
    arguments = parser.parse_args(argv)
    settings = fit.settings_from_options(arguments, QUICK if arguments.quick else DEFAULTS)
    if arguments.quick:
        arguments.target_seeds = QUICK_TARGET_SEEDS
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    target_groups = targets(settings, range(TARGET_SEED_OFFSET,
                                            TARGET_SEED_OFFSET + arguments.target_seeds))
    parameters = tuple(fit.FitParameter(name, START[name], *BOX[name]) for name in TRUTH)

    report = fit.fit(rows_of(target_groups), parameters, settings, species_values(START),
                     progress=fit.progress_printer("parameter recovery", settings, started))
    result = {
        "shear_rate_per_s": SHEAR_RATE_PER_S, "icam_per_um2": ICAM_PER_UM2,
        "targets": target_groups, "target_seeds": arguments.target_seeds,
        "recovery": summary(report), "tolerance": RECOVERY_TOLERANCE,
        "wall_s": time.perf_counter() - started, "fit": report,
    }
    (out / "parameter_recovery.json").write_text(json.dumps(result, indent=2))
    figure(report, out)
    print(json.dumps({key: result[key] for key in ("recovery", "targets", "wall_s")}, indent=2))
    return result


if __name__ == "__main__":
    main()
