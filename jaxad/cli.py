"""Simulate a leukocyte rolling and sticking in shear flow (adhesive dynamics) and print its
statistics; fit its rates to measured rolling velocities.

    jaxad simulate SCENE.toml [--json] [--trajectory OUT.csv] [--seed N] [--quiet]
    jaxad simulate two_receptor          (a shipped scene, by name)
    jaxad scene-keys                     (every scene key, its default and allowed range)
    jaxad fit DATA.csv --scene SCENE.toml --parameter KEY:LOW:HIGH[:START] … [--out DIR]
        [--estimator differences|spsa|pathwise|annealed|straight-through|control-variate]
        [--quick] [--duration S] [--seeds N] [--steps N] [--restarts N] …
    jaxad sweep SCENE.toml --out DIR [--scheduler ADDRESS]   (a [sweep] grid, resumable)
    jaxad diagram [--quick] [--out DIR]  (the two-receptor state diagram: PNG + netCDF)

Exit codes: 0 success, 2 bad input (the message names the key and the allowed range), 1 an
invalid run: non-finite values, a step limited by the gap guard, or unresolved bond overflow.
"""

import argparse
import csv
import json
import sys
import time
from pathlib import Path

from . import __version__
from .scene import (
    SceneError,
    example_scene_path,
    load_scene,
    schema_table,
    shipped_scene_names,
)


def _write_trajectory(result, path):
    trajectory = result.trajectory
    columns = ["time_s", "distance_um", "tip_gap_um",
               *[key for key in trajectory if key.startswith("bonds_")]]
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        for row in zip(*(trajectory[c] if c == "time_s" else trajectory[c][0] for c in columns),
                       strict=True):
            writer.writerow([f"{value:.9g}" for value in row])


def _simulate(arguments):
    from .analysis import summary
    from .simulate import simulate

    scene = load_scene(arguments.scene)
    if arguments.seed is not None:
        scene = scene.replace(seed=arguments.seed)
    if arguments.trajectory and "trajectory" not in scene.static.effects:
        stride = max(1, round(1e-3 / scene.static.dt_s))
        scene = scene.with_static(effects=scene.static.effects | {"trajectory"},
                                  trajectory_stride_steps=stride)
    result = simulate(scene, progress=not arguments.quiet)
    report = summary(result)
    if arguments.trajectory:
        _write_trajectory(result, arguments.trajectory)
        report["trajectory_csv"] = str(arguments.trajectory)
    if arguments.json:
        print(json.dumps(report))
    elif not report["valid"]:
        _print_invalid(scene, report)
    else:
        print(f"scene                  {scene.source}")
        print(f"time step              {scene.static.dt_s:g} s")
        print(f"mean velocity          {report['mean_velocity_um_per_s']:.4g} µm/s")
        print(f"hydrodynamic velocity  {report['hydrodynamic_velocity_um_per_s']:.4g} µm/s (V_H)")
        print(f"V/V_H                  {report['velocity_ratio']:.4g}")
        print(f"state                  {report['state']}")
        print(f"paused fraction        {report['paused_fraction']:.3f}")
        for name, value in report["mean_bonds"].items():
            print(f"mean bonds {name:<11} {value:.3f} (max {report['max_bonds'][name]})")
        print(f"overflow               {report['overflow']} "
              f"(capacity growths: {report['capacity_growths']}, "
              f"capacity {report['capacity']})")
        if arguments.trajectory:
            print(f"trajectory             {arguments.trajectory}")
    return 0 if report["valid"] else 1


def _print_invalid(scene, report):
    """The text report of a run that went non-finite, needed the gap guard or lost bonds."""
    from .step import FLAG_GAP_GUARD

    print(f"scene                  {scene.source}")
    print(f"state                  {report['state']} (no statistics: the run is invalid)")
    if report["first_nonfinite_step"] >= 0:
        step = report["first_nonfinite_step"]
        print(f"non-finite state       from step {step} (t = {(step + 1) * scene.static.dt_s:.6g}"
              " s); see docs/design/stability.md")
    if report["flags"] & FLAG_GAP_GUARD:
        print("gap guard              a step was limited: dt is beyond the integrator's "
              "stability (docs/design/stability.md)")
    if report["overflow"]:
        print(f"overflow               bonds lost: capacity {report['capacity']} after "
              f"{report['capacity_growths']} growths")


def _fit_parameter(text):
    from .fit import FitError, FitParameter

    parts = text.split(":")
    try:
        name, low, high, *start = parts
        low, high = float(low), float(high)
        start = float(start[0]) if start else (low * high) ** 0.5
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--parameter {text!r} is not NAME:LOW:HIGH[:START] with numbers") from None
    try:
        return FitParameter(name, start, low, high)
    except FitError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _fit_out(path):
    """The output folder, created and checked writable before anything runs."""
    import os

    out = Path(path)
    if out.exists() and not out.is_dir():
        raise OSError(f"--out {out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    if not os.access(out, os.W_OK):
        raise OSError(f"--out {out}: the folder is not writable")
    return out


def _fit_data(arguments):
    """(FitData, parameters) from the command line: a general CSV on --scene, or E10 rows."""
    from . import fit
    from .fitdata import is_rolling_data

    parameters = tuple(arguments.parameter or ())
    if is_rolling_data(arguments.data):
        if arguments.scene:
            raise fit.DataError(f"{arguments.data}: E10 genotype rows carry E10's scene; drop "
                                "--scene, or write the data in the general format (scene-key "
                                "columns, docs/guide/fitting.md)")
        rows = fit.load_rolling_data(arguments.data)
        skipped = fit.map_rows(rows)[1]
        if skipped:
            print("jaxad fit: rows not used: " + "; ".join(
                f"line {line}: {reason}" for line, reason in skipped.items()), file=sys.stderr)
        return (fit.from_genotype_rows(rows, source=str(arguments.data)),
                parameters or fit.E10_PARAMETERS)
    if not arguments.scene:
        raise fit.DataError(f"{arguments.data}: a general data file needs --scene SCENE.toml, "
                            "the scene each row sets its keys in")
    if not parameters:
        raise fit.FitError("name at least one --parameter KEY:LOW:HIGH[:START], e.g. "
                           "species.integrin.kf0_per_s:10:1000:100")
    return fit.load_data(arguments.data, arguments.scene), parameters


def _fit(arguments):
    from . import fit, plot

    settings = fit.settings_from_options(arguments, fit.QUICK if arguments.quick
                                         else fit.Settings())
    data, parameters = _fit_data(arguments)
    out = _fit_out(arguments.out)
    progress = (None if arguments.quiet
                else fit.progress_printer("jaxad fit", settings, time.perf_counter()))
    report = fit.fit(data, parameters, settings, progress=progress)
    plot.save(plot.fit_figure(report), out / "fit.png")
    plot.save(plot.loss_curve(report), out / "loss.png")
    report["figures"] = [str(out / "fit.png"), str(out / "loss.png")]
    (out / "fit.json").write_text(json.dumps(report, indent=1))
    print(json.dumps(report))
    return 0


def _sweep_outcome(dataset, out, name):
    """Label states, write `out/name.nc` atomically, print a summary; returns (data, code)."""
    from .analysis import label_states, state_counts
    from .step import FLAG_NONFINITE
    from .sweep import write_netcdf

    data = label_states(dataset)
    path = Path(out) / f"{name}.nc"
    write_netcdf(data, path)
    states = data["point_state"].values.ravel()
    counts = ", ".join(f"{count} {state}" for state, count in state_counts(states).items())
    overflow = int(data["overflow"].values.sum())
    nonfinite = int(((data["flags"].values & FLAG_NONFINITE) != 0).sum())
    print(f"points                 {states.size} ({counts})")
    print(f"cells with overflow    {overflow}; with non-finite values {nonfinite}")
    print(f"dataset                {path}")
    return data, (1 if overflow or nonfinite else 0)


def _sweep(arguments):
    from .sweep import load_sweep, run

    sweep = load_sweep(arguments.scene)
    out = Path(arguments.out)
    dataset = run(sweep, out, progress=not arguments.quiet, scheduler=arguments.scheduler)
    return _sweep_outcome(dataset, out, "sweep")[1]


DIAGRAM_OUT = Path("jaxad-output") / "diagram"


def _diagram(arguments):
    from . import plot
    from .sweep import load_sweep, run

    default = "state_diagram_quick" if arguments.quick else "state_diagram"
    path = Path(arguments.scene) if arguments.scene else example_scene_path(default)
    sweep = load_sweep(path)
    if len(sweep.axes) != 2:
        raise SceneError(f"{path}: a state diagram needs exactly two [sweep] axes, "
                         f"found {len(sweep.axes)}")
    out = Path(arguments.out)
    # one store per version of the scene, so that an edited grid starts afresh
    store = out / "store" / f"{path.stem}-{sweep.digest()[:12]}"
    dataset = run(sweep, store, progress=not arguments.quiet)
    data, code = _sweep_outcome(dataset, out, "state_diagram")
    x, y = (axis.name for axis in sweep.axes)
    scene = sweep.scene
    title = (f"Adhesive states in shear flow at {dict(scene.values)['shear_rate_per_s']:g} 1/s"
             f"\n({scene.duration_s:g} s per run, {sweep.seeds} seeds per point)")
    plot.save(plot.state_map(data, x, y, title=title), out / "state_diagram.png")
    print(f"figure                 {out / 'state_diagram.png'}")
    return code


def build_parser():
    parser = argparse.ArgumentParser(
        prog="jaxad", description=" ".join(__doc__.split("\n\n")[0].split()),
        epilog="Exit codes: 0 success, 2 bad input, 1 an invalid run (non-finite values, a "
               "step limited by the gap guard, or unresolved bond overflow). Scene keys: "
               "`jaxad scene-keys`.",
    )
    parser.add_argument("--version", action="version", version=f"jaxad {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("simulate", help="run one scene and print its statistics")
    run.add_argument("scene", help="scene TOML file, or the name of a shipped scene ("
                                   + ", ".join(shipped_scene_names()) + ")")
    run.add_argument("--json", action="store_true", help="print one JSON object")
    run.add_argument("--trajectory", metavar="OUT.csv", help="write x(t), gap and bonds every "
                     "scene.trajectory_interval_s (1 ms, to whole steps)")
    run.add_argument("--seed", type=int, help="override scene.seed")
    run.add_argument("--quiet", action="store_true", help="no progress on stderr")
    commands.add_parser("scene-keys", help="print every scene and [sweep] key with default and "
                                           "range")
    sweep = commands.add_parser("sweep", help="run a scene's [sweep] grid into a resumable "
                                              "store and write DIR/sweep.nc")
    sweep.add_argument("scene", help="scene TOML file with a [sweep] table, or a shipped name")
    sweep.add_argument("--out", required=True, metavar="DIR",
                       help="store folder; rerunning into it resumes")
    sweep.add_argument("--scheduler", metavar="ADDRESS",
                       help="Dask scheduler address: run one chunk per task "
                            "(docs/guide/cluster.md)")
    sweep.add_argument("--quiet", action="store_true", help="no progress on stderr")
    diagram = commands.add_parser("diagram", help="the two-receptor state diagram (selectin × "
                                                  "ICAM-1): state_diagram.png and .nc")
    diagram.add_argument("--quick", action="store_true",
                         help="a coarse grid, 4 seeds × 1.5 s (a few minutes on 2 cores)")
    diagram.add_argument("--out", default=str(DIAGRAM_OUT), metavar="DIR",
                         help=f"output folder (default {DIAGRAM_OUT})")
    diagram.add_argument("--scene", metavar="FILE",
                         help="another sweep scene with two axes (default: the shipped "
                              "state_diagram[_quick].toml)")
    diagram.add_argument("--quiet", action="store_true", help="no progress on stderr")
    fitting = commands.add_parser(
        "fit", help="fit scene keys to measured mean rolling velocities (JSON on stdout)")
    fitting.add_argument("data", help="CSV: scene-key columns, mean_velocity_um_per_s, "
                                      "sem_um_per_s (optional paused_fraction, "
                                      "paused_fraction_sem, weight, label); or E10's genotype "
                                      "rows (the format of jaxad/data/in_vivo_rolling.csv)")
    fitting.add_argument("--scene", metavar="SCENE.toml",
                         help="the scene each row sets its keys in (a file or a shipped "
                              "scene's name); required for the general format")
    fitting.add_argument("--quick", action="store_true", help="short runs, few steps (minutes)")
    fitting.add_argument("--out", default="jaxad-output/fit",
                         help="folder for fit.json, fit.png (data against fit), loss.png")
    from . import fit

    fit.add_settings_options(fitting, fit.Settings())
    fitting.add_argument("--parameter", action="append", type=_fit_parameter,
                         metavar="KEY:LOW:HIGH[:START]",
                         help="a scene key to fit in the box [LOW, HIGH], from START (default "
                              "the geometric mean), e.g. species.integrin.kf0_per_s:10:1000:100 "
                              "(repeatable; required for general data; E10 rows default to "
                              "E10's three)")
    fitting.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return parser


def main(argv=None):
    from .fit import DataError, FitError

    parser = build_parser()
    arguments = parser.parse_args(argv)
    try:
        if arguments.command == "scene-keys":
            from .sweep import options_table

            print(schema_table())
            print(options_table())
            return 0
        if arguments.command == "fit":
            return _fit(arguments)
        if arguments.command == "sweep":
            return _sweep(arguments)
        if arguments.command == "diagram":
            return _diagram(arguments)
        if arguments.seed is not None and not 0 <= arguments.seed < 2**31:
            raise SceneError(f"--seed = {arguments.seed} is out of range; allowed [0, 2147483647]")
        return _simulate(arguments)
    except (SceneError, DataError, FitError) as error:
        print(f"jaxad: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"jaxad: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())



