"""E10: in vivo rolling velocities of mouse neutrophils (docs/results/studies.md), at G = 1000 1/s.

    python experiments/e10_in_vivo.py [--quick] [--data CSV] [--out jaxad-output/e10]
        [fit settings, `jaxad.fit.SETTINGS_OPTIONS`: --duration 2 --seeds 16 --steps 30
        --restarts 1 --learning-rate 0.2 --estimator differences|spsa|pathwise|… …]

Model (`jaxad.fit.E10_SPECIES`): E-selectin γ = 0.18 Å, k_r0 = 2.4 1/s, k_f0 = 84 1/s;
activated integrin k_r0 = 0.1 1/s. The genotype rows are converted to the general data format
(`jaxad.fitdata.from_genotype_rows`: a knockout is a ligand density of 0). Steps:

1. CD18-/- (selectin bonds only): fit the selectin density to the CD18-/- rows.
2. Integrin k_f0 (box 10–1000 1/s) and γ: fitted to the E-selectin-/- rows (integrin bonds
   only) when the data have any. The shipped data have none (its header says why), so the
   integrin is then fitted to the wild-type rows with the selectin density of step 1 held fixed,
   and wild-type is a fit, not a prediction; the report says which.
3. Wild-type (both species) at the parameters of steps 1–2, no refit (exact kinetics).

Writes `e10.json` (fits with uncertainty, rows used and not used, wild-type prediction) and
`e10_velocities.png` (simulated vs measured with error bars) under `--out`; prints the JSON.
"""

import argparse
import dataclasses
import json
import time
from pathlib import Path

from jaxad import fit, fit_plots, plot


def _species_with(species_values, report):
    """`species_values` (scene keys per species) with the fitted species.NAME.KEY values."""
    values = {name: dict(fields) for name, fields in species_values.items()}
    for name, entry in report["fitted"].items():
        _, species, key = name.split(".")
        values.setdefault(species, {})[key] = entry["value"]
    return values


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs, few optimiser steps")
    parser.add_argument("--data", default=str(fit.DATA_PATH))
    parser.add_argument("--out", default="jaxad-output/e10")
    fit.add_settings_options(parser, fit.Settings())
    arguments = parser.parse_args(argv)
    settings = fit.settings_from_options(arguments, fit.QUICK if arguments.quick
                                         else fit.Settings())
    rows = fit.load_rolling_data(arguments.data)
    by_genotype = {g: [r for r in rows if r.genotype == g] for g in fit.GENOTYPE_SPECIES}
    if not by_genotype["CD18-/-"]:
        raise fit.FitError("E10 needs CD18-/- rows to fit the selectin density")
    started = time.perf_counter()
    selectin = fit.fit(by_genotype["CD18-/-"], (fit.E10_PARAMETERS[0],), settings,
                       progress=fit.progress_printer("e10: selectin density", settings, started))
    species = _species_with(fit.E10_SPECIES, selectin)
    integrin_rows = by_genotype["E-selectin-/-"] or by_genotype["wild-type"]
    integrin_source = "E-selectin-/-" if by_genotype["E-selectin-/-"] else "wild-type"
    integrin = fit.fit(integrin_rows, fit.E10_PARAMETERS[1:], settings, species,
                       progress=fit.progress_printer("e10: integrin k_f0 and γ", settings,
                                                      started))
    species = _species_with(species, integrin)
    prediction = fit.predict(by_genotype["wild-type"] or integrin_rows, settings, species)
    report = {
        "shear_rate_per_s": fit.E10_SHEAR_RATE_PER_S,
        "selectin_fit": selectin,
        "integrin_fit": integrin,
        "integrin_fitted_to": integrin_source,
        "wild_type_is_prediction": integrin_source == "E-selectin-/-",
        "wild_type": prediction,
        "rows_used": sorted({row["line"] for part in (selectin, integrin)
                             for row in part["measurements"]}),
        "rows_not_used": {str(r.line): f"{r.genotype} ({r.source})" for r in rows
                          if r.genotype not in ("CD18-/-", integrin_source)},
        "settings": {**dataclasses.asdict(settings), "seeds": list(settings.seeds)},
    }
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "e10.json").write_text(json.dumps(report, indent=1))
    plot.save(fit_plots.fit_bars({"measurements": selectin["measurements"] + prediction}),
              out / "e10_velocities.png")
    print(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    main()
