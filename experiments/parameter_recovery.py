"""Parameter recovery from exact-model targets the fit never saw (issue 35, item 2).

Two conditions at G = 100 1/s on the calibrated defaults (docs/design/model.md), written in the
general data format (`jaxad.fitdata`): ICAM-1 at 0 /µm² (selectin bonds only, E10's CD18-/-)
and at `ICAM_PER_UM2` (selectin and integrin bonds, wild-type). At the truth (`TRUTH`:
selectin density 10 /µm², integrin k_f0 30 1/s, where the wild-type cell rolls and its velocity
depends on both) the **exact** model gives each condition's mean velocity and standard error over
`--target-seeds` seeds from `TARGET_SEED_OFFSET` on, which the fit's seeds (0, 1, …) never see.
`jaxad.fit.fit` then fits the case's parameters from its starts with the given estimator
(default: the default, `jaxad.fit.DEFAULT_ESTIMATOR`) and settings (default `jaxad.fit.Settings()`):

- `--case two` (the default): both parameters at once, from 2.5× and 10× too high (25 /µm²,
  300 1/s);
- `--case kf0`: the integrin k_f0 alone, from 10× too high (300 1/s), the selectin density at
  its truth.

Criterion (`RECOVERY_TOLERANCE`): every fitted parameter within 15% of the truth, the truth
inside its 95% interval (a 68% interval misses the truth one run in three even for a perfect
fitter; both are reported). The fitted values, intervals, relative errors and verdicts are
printed as JSON and written to `parameter_recovery_CASE.json` with a figure of the parameter
paths (`parameter_recovery_CASE.png`) under `--out`.

Before the fit it reports the design's precision (`design_precision`): σ of each ln θ at the
truth, from the exact model's sensitivities on the fit's seeds and the targets' sems, and the
chance that even a perfect fitter lands within the tolerance. `--design-only` stops there
(minutes, not hours), and `--icam` moves the wild-type condition, to choose a design that can
meet the criterion before running one that cannot.

    python experiments/parameter_recovery.py [--case two|kf0] [--quick] [--target-seeds 32]
        [--icam 2] [--design-only]
        [--out jaxad-output/parameter_recovery] [fit settings: --estimator E --duration 2
        --seeds 16 --steps 30 --learning-rate 0.2 --final-learning-rate 0.02 …]
"""

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

from jaxad import fit, uncertainty

SHEAR_RATE_PER_S = 100.0
ICAM_PER_UM2 = 2.0
"""Wild-type's ICAM-1 density (/µm²): between E2's firm-adhesion boundaries at selectin
10 /µm² for k_f0,int 10 and 100 1/s (6.3 and 0.94 /µm², docs/results/studies.md), so the wild-type
cell rolls at the truth and its velocity falls with k_f0."""

DENSITY, KF0 = "species.selectin.wall_density_per_um2", "species.integrin.kf0_per_s"
TRUTH = {DENSITY: 10.0, KF0: 30.0}
BOX = {DENSITY: (1.0, 100.0), KF0: (10.0, 1000.0)}
CASES = {"two": {DENSITY: 25.0, KF0: 300.0}, "kf0": {KF0: 300.0}}
"""The truth, the boxes (scene units: /µm² and 1/s; k_f0's is E10's) and each case's starts."""

RECOVERY_TOLERANCE = 0.15
"""Each parameter recovered within 15% of the truth."""

TARGET_SEED_OFFSET = 1000
"""The targets' seeds start here, so that the fit's seeds (0, 1, …) never see their noise."""

QUICK = dataclasses.replace(fit.Settings(), duration_s=0.05, seeds=(0, 1), steps=2,
                            bootstrap=20)
QUICK_TARGET_SEEDS = 2


def document(values):
    """The base scene: G = 100 1/s, both species, the parameters not fitted at `values`."""
    return {"flow": {"shear_rate_per_s": SHEAR_RATE_PER_S},
            "species": {"selectin": {"wall_density_per_um2": values[DENSITY]},
                        "integrin": {"wall_density_per_um2": ICAM_PER_UM2,
                                     "kf0_per_s": values[KF0]}}}


def conditions(icam=ICAM_PER_UM2):
    """(label, ICAM-1 /µm²) of each condition: selectin only, and wild-type at `icam`."""
    return (("ICAM-1 0 (selectin only)", 0.0), (f"ICAM-1 {icam:g} (wild-type)", icam))


CONDITIONS = conditions()


def targets(settings, seeds, icam=ICAM_PER_UM2):
    """Each condition's exact-model mean velocity and sem (µm/s) at `TRUTH` over `seeds`: a
    `FitData` on the base scene at the truth, its measured values the simulated ones."""
    placeholders = tuple(fit.Measurement(
        settings=(("species.integrin.wall_density_per_um2", density),), velocity_um_per_s=1.0,
        velocity_sem_um_per_s=1.0, label=label, row=row)
        for row, (label, density) in enumerate(conditions(icam), start=1))
    data = fit.FitData(document(TRUTH), placeholders, "<exact model at the truth>")
    predicted = fit.predict(data, dataclasses.replace(settings, seeds=tuple(seeds)))
    return tuple(dataclasses.replace(m, velocity_um_per_s=p["simulated_um_per_s"],
                                     velocity_sem_um_per_s=p["simulated_sem_um_per_s"])
                 for m, p in zip(placeholders, predicted, strict=True))


def summary(report, case):
    """Truth, start, fitted value, intervals, relative error and verdicts per parameter."""
    out = {}
    for name, start in CASES[case].items():
        entry, truth = report["fitted"][name], TRUTH[name]
        error = entry["value"] / truth - 1.0
        inside = {level: entry[f"interval_{level}"][0] <= truth <= entry[f"interval_{level}"][1]
                  for level in ("68", "95")}
        out[name] = {"truth": truth, "start": start, "fitted": entry["value"],
                     "optimiser_point": report["optimiser_point"][name],
                     "interval_68": entry["interval_68"], "interval_95": entry["interval_95"],
                     "bootstrap_95": entry["bootstrap_95"], "relative_error": error,
                     "within_tolerance": abs(error) <= RECOVERY_TOLERANCE,
                     "truth_in_interval_68": inside["68"], "truth_in_interval_95": inside["95"]}
    return out


def design_precision(case, settings, measured):
    """How closely the targets `measured` can pin each parameter of `case`, before any fit: the
    exact model's Gauss–Newton σ of ln θ at the truth on the fit's seeds
    (`jaxad.uncertainty.analyse`), and the chance that a fitter which finds the χ² minimum
    lands within `RECOVERY_TOLERANCE` of the truth, Φ(ln 1.15 / σ) − Φ(ln 0.85 / σ) (the error
    in ln θ taken as N(0, σ²)). Returns {parameter: {log_sigma_at_truth,
    chance_within_tolerance}}."""
    names = list(CASES[case])
    parameters = tuple(fit.FitParameter(name, TRUTH[name], *BOX[name]) for name in names)
    problem = fit.Problem(fit.FitData(document(TRUTH), measured, "<exact-model targets>"),
                          parameters, settings)
    analysis = uncertainty.analyse(problem, problem.log_start, "exact", settings.temperature,
                                   replicates=0)
    out = {}
    for name in names:
        sigma = analysis["fitted"][name]["log_sigma"]
        normal = [0.5 * (1 + math.erf(math.log(1 + sign * RECOVERY_TOLERANCE)
                                      / (sigma * math.sqrt(2)))) for sign in (1, -1)]
        out[name] = {"log_sigma_at_truth": sigma,
                     "chance_within_tolerance": normal[0] - normal[1]}
    return out


def recover(case="two", settings=None, target_seeds=32, progress=None, icam=ICAM_PER_UM2,
            design_only=False):
    """Targets at the truth (wild-type at ICAM-1 `icam`), then the fit of `case` with
    `settings` (default `jaxad.fit.Settings()`): the JSON-ready result, with the design's
    precision at the truth (`design_precision`). `design_only`: no fit, only that."""
    settings = fit.Settings() if settings is None else settings
    started = time.perf_counter()
    measured = targets(settings, range(TARGET_SEED_OFFSET, TARGET_SEED_OFFSET + target_seeds),
                       icam)
    design = design_precision(case, settings, measured)
    header = {"case": case, "icam_per_um2": icam, "target_seeds": target_seeds,
              "targets": [{"label": m.label, "mean_um_per_s": m.velocity_um_per_s,
                           "sem_um_per_s": m.velocity_sem_um_per_s} for m in measured],
              "design": design}
    if design_only:
        return {**header, "wall_s": time.perf_counter() - started}
    starts = CASES[case]
    parameters = tuple(fit.FitParameter(name, start, *BOX[name])
                       for name, start in starts.items())
    data = fit.FitData(document({**TRUTH, **starts}), measured, "<exact-model targets>")
    report = fit.fit(data, parameters, settings, progress=progress)
    verdicts = summary(report, case)
    return {**header, "estimator": settings.estimator, "shear_rate_per_s": SHEAR_RATE_PER_S,
            "recovery": verdicts,
            "recovered": all(v["within_tolerance"] and v["truth_in_interval_95"]
                             for v in verdicts.values()),
            "tolerance": RECOVERY_TOLERANCE, "wall_s": time.perf_counter() - started,
            "fit": report}


def figure(result, out):
    """The parameter paths (log scale) and the loss against optimiser step."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    report, names = result["fit"], list(CASES[result["case"]])
    panels = plt.subplots(1, len(names) + 1, figsize=(4.6 * (len(names) + 1), 4))[1]
    for panel, name in zip(panels, names, strict=False):
        history = report["parameter_history"][name]
        panel.plot(history, marker="o", label="Adam (best start)")
        panel.plot([len(history)], [report["fitted"][name]["value"]], marker="*",
                   markersize=12, color="C3", linestyle="none",
                   label=f"after {len(report['polish'])} Gauss–Newton polish step(s)")
        panel.axhline(TRUTH[name], color="k", linestyle="--", label="truth")
        low, high = report["fitted"][name]["interval_95"]
        panel.axhspan(low, high, color="C0", alpha=0.15, label="95% interval")
        panel.set_yscale("log")
        panel.set_xlabel("optimiser step")
        panel.set_ylabel(name.removeprefix("species."))
        panel.legend(fontsize=8)
    panels[-1].plot(report["loss_history"], marker="o")
    panels[-1].set_yscale("log")
    panels[-1].set_xlabel("optimiser step")
    panels[-1].set_ylabel("loss (χ² per row)")
    plt.suptitle(f"Recovering known parameters from exact-model velocities "
                 f"({result['estimator']})")
    plt.tight_layout()
    plt.savefig(out / f"parameter_recovery_{result['case']}.png", dpi=120)
    plt.close()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", choices=tuple(CASES), default="two")
    parser.add_argument("--quick", action="store_true", help="a pipeline check (a minute)")
    parser.add_argument("--target-seeds", type=int, default=32)
    parser.add_argument("--out", default="jaxad-output/parameter_recovery")
    parser.add_argument("--icam", type=float, default=ICAM_PER_UM2,
                        help=f"the wild-type condition's ICAM-1 /µm² (default {ICAM_PER_UM2:g})")
    parser.add_argument("--design-only", action="store_true",
                        help="only the targets and the design's precision at the truth, no fit")
    fit.add_settings_options(parser, fit.Settings())
    arguments = parser.parse_args(argv)
    settings = fit.settings_from_options(arguments, QUICK if arguments.quick else fit.Settings())
    target_seeds = QUICK_TARGET_SEEDS if arguments.quick else arguments.target_seeds
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    result = recover(arguments.case, settings, target_seeds, progress=fit.progress_printer(
        f"parameter recovery ({arguments.case})", settings, time.perf_counter()),
        icam=arguments.icam, design_only=arguments.design_only)
    name = f"parameter_recovery_{arguments.case}" + ("_design" if arguments.design_only else "")
    (out / f"{name}.json").write_text(json.dumps(result, indent=2))
    if arguments.design_only:
        print(json.dumps(result, indent=2))
        return result
    figure(result, out)
    print(json.dumps({key: result[key] for key in ("recovery", "recovered", "targets",
                                                   "design", "wall_s")}, indent=2))
    return result


if __name__ == "__main__":
    main()
