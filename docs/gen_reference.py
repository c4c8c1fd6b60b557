"""Write the site's reference pages at build time (run by mkdocs-gen-files, see mkdocs.yml).

Nothing here is copied by hand: the scene keys come from `jaxad.scene.schema_table()` and
`jaxad.sweep.options_table()` (what `jaxad scene-keys` prints), the command line from
`jaxad.cli.build_parser()`, and the Python API pages are mkdocstrings directives that read
the docstrings of the installed sources.
"""

import argparse
import os

import mkdocs_gen_files

# argparse wraps help text to the terminal's width; fix it so the page does not depend on it
os.environ["COLUMNS"] = "100"

from jaxad import LAYERS, cli, scene, sweep  # noqa: E402

API_MODULES = {
    "scene": "Scenes: the TOML description of one experiment, validated.",
    "timestep": "The time-step rules: each integrator's limit, the 2% rule, the step bounds.",
    "simulate": "Running a batch of cells: `simulate`, `SimulationResult`, sizing and growth.",
    "sweep": "Grids of scenes, the resumable store, Dask.",
    "adaptive": "Adaptive boundary mapping: rounds on a grid's lattice, into a store.",
    "analysis": "States, seed statistics, boundaries and bands, paired comparisons.",
    "analysis.refine": "The adaptive map's decisions: start points, seeds, searches, brackets.",
    "analysis.partial_lattice": "A partly run lattice: its field, resampled means, boundaries.",
    "plot": "Figures: state maps, boundaries, trajectories, distributions, pause curves.",
    "fit_plots": "Figures of a fit: data against fit, bars per measurement, the loss curve.",
    "fit": "Fitting scene keys to measured velocities: settings, the optimiser, the report.",
    "fitdata": "The fit's data: the general CSV format, E10's genotype rows as a preset.",
    "fitsettings": "A fit's run settings, the estimators' names, their command-line options.",
    "fitproblem": "The fit's model: fitted scene keys, batched rows, the χ².",
    "estimators": "Gradient estimators: differences, SPSA, pathwise, annealed, "
                  "straight-through, control variate.",
    "uncertainty": "Curvature intervals, identified combinations, the bootstrap over seeds.",
    "differentiable": "Whole runs as one checkpointed scan, for gradients.",
    "presets": "Model presets and conventions: the calibrated, literal and previous models.",
    "parameters": "The declarations of the physical parameters, and what is made of them.",
    "state": "The equinox modules: parameters, cell state, bond arrays, reducers.",
    "step": "The pure step, composed from the scene's effects.",
    "formation_phase": "The step's formation phase: rate, events, placement in free slots.",
    "integrators": "Time integrators of the motion: explicit, implicit Euler and Padé.",
    "kinetics_modes": "Kinetics modes: exact thresholds and their smoothed relaxation.",
    "pauses": "The pause statistic: window velocity, hard or smoothed paused indicator.",
    "validation": "Checks of input given in Python.",
    "checkpoint": "Checkpoints inside a running chunk.",
    "reference": "The classic serial algorithm, the oracle and baseline.",
    "reference_state": "The classic algorithm's state, constants and run statistics.",
    "numerics": "Compensated sums, the 6×6 solve, safe square roots.",
    "units": "Units and physical constants.",
    "published": "The source's published states, marked on `jaxad diagram`'s map.",
    "physics.hydrodynamics": "Goldman–Cox–Brenner and Brenner mobility functions.",
    "physics.resistance_tables": "The resistance functions' tables, built once at import.",
    "physics.kinetics": "Bell off rate, Dembo on rate, the slip factor.",
    "physics.forces": "Bond geometry, loads and stiffness; repulsion; gravity; tethers.",
    "physics.formation": "Formation over the contact disk in closed form, and its sampler.",
}


def scene_keys_page():
    return "\n".join([
        "# Scene keys",
        "",
        "Every key a scene file may set, with its default, its allowed range and its meaning.",
        "This page is generated when the site is built, from `jaxad.scene.schema_table()` and",
        "`jaxad.sweep.options_table()`; `jaxad scene-keys` prints the same tables.",
        "Units are in the key's name or in the range column (µm, s, pN unless stated).",
        "",
        "## Scene",
        "",
        scene.schema_table(),
        "",
        "## Sweep",
        "",
        "The `[sweep]` table turns a scene into a grid (see the guide's "
        "[sweeps page](../guide/sweeps.md)).",
        "",
        "| key | default | allowed | meaning |",
        "|---|---|---|---|",
        sweep.options_table(),
        "",
    ])


def _subcommands(parser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices
    return {}


def cli_page():
    parser = cli.build_parser()
    lines = [
        "# Command line",
        "",
        "The `jaxad` command's help text, generated from `jaxad.cli.build_parser()` when the",
        "site is built. Exit codes: 0 success, 2 bad input (the message names the key and the",
        "allowed range), 1 an invalid run (non-finite values, a step limited by the gap guard,",
        "or unresolved bond overflow).",
        "",
        "```text",
        parser.format_help().rstrip(),
        "```",
    ]
    for name, sub in _subcommands(parser).items():
        lines += ["", f"## jaxad {name}", "", "```text", sub.format_help().rstrip(), "```"]
    return "\n".join(lines) + "\n"


def api_pages():
    index = [
        "# Python API",
        "",
        "Generated from the docstrings by mkdocstrings. Layers, bottom to top (`jaxad.LAYERS`;"
        " a module imports only its own layer and those below it): "
        + " → ".join(", ".join(f"`{name}`" for name in layer) for layer in LAYERS) + ".",
        "",
        "| module | what it holds |",
        "|---|---|",
    ]
    for module, what in API_MODULES.items():
        page = f"reference/api/{module}.md"
        with mkdocs_gen_files.open(page, "w") as handle:
            handle.write(f"# jaxad.{module}\n\n::: jaxad.{module}\n")
        index.append(f"| [`jaxad.{module}`]({module}.md) | {what} |")
    with mkdocs_gen_files.open("reference/api/index.md", "w") as handle:
        handle.write("\n".join(index) + "\n")


with mkdocs_gen_files.open("reference/scene-keys.md", "w") as handle:
    handle.write(scene_keys_page())
with mkdocs_gen_files.open("reference/cli.md", "w") as handle:
    handle.write(cli_page())
api_pages()
