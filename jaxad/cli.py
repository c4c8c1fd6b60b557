"""Simulate a leukocyte rolling and sticking in shear flow (adhesive dynamics) and print its
statistics; fit its rates to measured rolling velocities.

    jaxad simulate SCENE.toml [--json] [--trajectory OUT.csv] [--seed N] [--quiet]
    jaxad simulate two_receptor          (a shipped scene, by name)
    jaxad scene-keys                     (every scene key, its default and allowed range)
    jaxad fit DATA.csv --scene SCENE.toml --parameter KEY:LOW:HIGH[:START] … [--out DIR]
        [--estimator differences|spsa|pathwise|annealed|straight-through|control-variate]
        [--quick] [--duration S] [--seeds N] [--steps N] [--restarts N] …
    jaxad sweep SCENE.toml --out DIR [--scheduler ADDRESS]   (a [sweep] grid, resumable)
    jaxad diagram [--quick] [--adaptive] [--out DIR]  (the two-receptor state diagram: PNG +
        netCDF; --adaptive maps its boundaries in rounds, running a fraction of the grid)

Exit codes: 0 success, 2 bad input (the message names the key and the allowed range, or the
output option whose path cannot be written: outputs are checked before anything runs), 1 an
invalid run: non-finite values, a step limited by the gap guard, or unresolved bond overflow;
130 interrupted (Ctrl-C; a sweep resumes when the same command is run again).
"""

import argparse
import csv
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from . import __version__
from .scene import (
    SCHEMA,
    SceneError,
    example_scene_path,
    load_scene,
    schema_table,
    shipped_scene_names,
)


class OutputError(ValueError):
    """An output path that cannot be written (the CLI's exit code 2), found before the run."""


def _output_file(option: str, path: str | Path) -> Path:
    """`path` (a file that `option` names), checked before anything runs: not a folder, in an
    existing folder that this process may write into, and writable if it exists. Raises
    `OutputError` naming the option."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{option} {path}: is a folder; give a file name in it, such as "
                          f"{path / 'trajectory.csv'}")
    folder = path.parent
    if not folder.exists():
        raise OutputError(f"{option} {path}: the folder {folder} does not exist; create it "
                          "or give a path in an existing folder (nothing was run)")
    if not folder.is_dir():
        raise OutputError(f"{option} {path}: {folder} is a file, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {path}: cannot write into the folder {folder} "
                          "(permission denied)")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"{option} {path}: the file exists and cannot be written "
                          "(permission denied)")
    return path


def _output_folder(option: str, path: str | Path) -> Path:
    """`path` (a folder that `option` names), created with its parents if missing, before
    anything runs; raises `OutputError` naming the option if it is a file, lies under a file,
    or cannot be created or written into."""
    path = Path(path)
    blocking = next((part for part in (path, *path.parents) if part.exists()), None)
    if blocking is not None and not blocking.is_dir():
        where = "is an existing file" if blocking == path else f"lies under the file {blocking}"
        raise OutputError(f"{option} {path}: {where}, not a folder; give a folder (it is "
                          "created if missing)")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputError(f"{option} {path}: cannot create the folder "
                          f"({error.strerror or error})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {path}: cannot write into the folder (permission denied)")
    return path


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
    if arguments.trajectory:
        _output_file("--trajectory", arguments.trajectory)
    if arguments.trajectory and "trajectory" not in scene.static.effects:
        interval_s = SCHEMA["scene"]["trajectory_interval_s"].default
        stride = max(1, round(interval_s / scene.static.dt_s))
        scene = scene.with_static(effects=scene.static.effects | {"trajectory"},
                                  trajectory_stride_steps=stride)
    result = simulate(scene, progress=not arguments.quiet)
    report = summary(result)
    failed = None
    if arguments.trajectory:
        try:
            _write_trajectory(result, arguments.trajectory)
            report["trajectory_csv"] = str(arguments.trajectory)
        except OSError as error:  # checked before the run, so rare: print the statistics
            failed = OutputError(f"--trajectory {arguments.trajectory}: writing failed after "
                                 f"the run ({error.strerror or error}); its statistics are "
                                 "printed above")
    _print_report(arguments.json, scene, report)
    if failed:
        raise failed
    return 0 if report["valid"] else 1


def _print_report(as_json, scene, report):
    """The statistics of a `simulate` run on stdout: one JSON object, or text
    (`_print_invalid` for an invalid run)."""
    if as_json:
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
        if "trajectory_csv" in report:
            print(f"trajectory             {report['trajectory_csv']}")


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
    from . import fit, fit_plots, plot

    settings = fit.settings_from_options(arguments, fit.QUICK if arguments.quick
                                         else fit.Settings())
    data, parameters = _fit_data(arguments)
    out = _output_folder("--out", arguments.out)
    progress = (None if arguments.quiet
                else fit.progress_printer("jaxad fit", settings, time.perf_counter()))
    report = fit.fit(data, parameters, settings, progress=progress)
    report["figures"] = [str(out / "fit.png"), str(out / "loss.png")]
    try:
        (out / "fit.json").write_text(json.dumps(report, indent=1))
        plot.save(fit_plots.fit_figure(report), out / "fit.png")
        plot.save(fit_plots.loss_curve(report), out / "loss.png")
    except OSError as error:  # checked before the fit, so rare: the report still goes out
        print(json.dumps(report))
        raise OutputError(f"--out {out}: writing failed after the fit "
                          f"({error.strerror or error}); the report is on stdout") from None
    print(json.dumps(report))
    if arguments.quick and not arguments.quiet:
        print("[jaxad fit] --quick is a smoke test of the pipeline: its values are not a fit "
              "(run without --quick for one)", file=sys.stderr)
    return 0


def _sweep_outcome(dataset, out, name):
    """Label states, write `out/name.nc` atomically, print a summary; returns (data, code)."""
    import numpy as np

    from .analysis import label_states, state_counts
    from .step import FLAG_NONFINITE
    from .sweep import write_netcdf

    data = label_states(dataset)
    path = Path(out) / f"{name}.nc"
    write_netcdf(data, path)
    states = data["point_state"].values.ravel()
    counts = ", ".join(f"{count} {state}" for state, count in state_counts(states).items())
    overflow = int(np.nansum(data["overflow"].values))
    flags = np.nan_to_num(data["flags"].values).astype(np.int64)  # NaN: a cell not run
    nonfinite = int(((flags & FLAG_NONFINITE) != 0).sum())
    print(f"points                 {states.size} ({counts})")
    if data.attrs.get("sweep_mode") == "adaptive":
        run = int((data["seeds_run"].values > 0).sum())
        print(f"adaptive               {run} points run ({data.attrs['cells_run']} cells, "
              f"{data.attrs['simulated_cell_seconds']:g} cell-s: "
              f"{data.attrs['simulated_cell_seconds'] / data.attrs['grid_cell_seconds']:.1%} "
              f"of the full grid's) in {data.attrs['rounds']} rounds; the other points' "
              "states are interpolated")
    print(f"cells with overflow    {overflow}; with non-finite values {nonfinite}")
    print(f"dataset                {path}")
    return data, (1 if overflow or nonfinite else 0)


def _sweep(arguments):
    from .sweep import load_sweep, run

    sweep = load_sweep(arguments.scene)
    out = _output_folder("--out", arguments.out)
    dataset = run(sweep, out, progress=not arguments.quiet, scheduler=arguments.scheduler)
    return _sweep_outcome(dataset, out, "sweep")[1]


DIAGRAM_OUT = Path("jaxad-output") / "diagram"
"""`jaxad diagram`'s default output folder (relative to the working directory)."""


def _diagram(arguments):
    from . import plot
    from .sweep import load_sweep, run

    default = "state_diagram_quick" if arguments.quick else "state_diagram"
    path = Path(arguments.scene) if arguments.scene else example_scene_path(default)
    sweep = load_sweep(path)
    if arguments.adaptive:
        from .sweep import parse_sweep
        from .sweep.rounds import with_adaptive_mode

        sweep = parse_sweep(with_adaptive_mode(sweep.text), source=str(path))
    if len(sweep.axes) != 2:
        raise SceneError(f"{path}: a state diagram needs exactly two [sweep] axes, "
                         f"found {len(sweep.axes)}")
    out = _output_folder("--out", arguments.out)
    # one store per version of the scene, so that an edited grid starts afresh
    kind = "-adaptive" if sweep.mode == "adaptive" else ""
    store = out / "store" / f"{path.stem}{kind}-{sweep.digest()[:12]}"
    dataset = run(sweep, store, progress=not arguments.quiet)
    data, code = _sweep_outcome(dataset, out, "state_diagram")
    x, y = (axis.name for axis in sweep.axes)
    if sweep.mode == "adaptive":
        x, y = data.attrs["adaptive_x"], data.attrs["adaptive_y"]
    scene = sweep.scene
    seeds = (f"up to {sweep.seeds} seeds per point, adaptive" if sweep.mode == "adaptive"
             else f"{sweep.seeds} seeds per point")
    title = (f"Adhesive states in shear flow at {dict(scene.values)['shear_rate_per_s']:g} 1/s"
             f" ({scene.duration_s:g} s per run, {seeds})")
    points = _published_points(sweep)
    figure = plot.diagram_figure(data, x, y, title, points)
    figure.savefig(out / "state_diagram.png", dpi=130)
    print(f"figure                 {out / 'state_diagram.png'}")
    for point in points:
        here = _state_at(data, x, y, point)
        if here is not None:
            print(f"published ({point.selectin_per_um2:g}, {point.icam_per_um2:g}): "
                  f"{point.state:13s} here: {here:13s} ({point.statement})")
    return code


def _published_points(sweep):
    """The source's published states (`jaxad.published`) when the diagram is theirs: selectin ×
    ICAM-1 wall density at its shear rate and integrin on rate; otherwise none."""
    from .published import INTEGRIN_ON_RATE_PER_S, PUBLISHED_STATES, SHEAR_RATE_PER_S

    values = sweep.scene.value_dict()
    paths = [axis.path for axis in sweep.axes]
    integrin = values["species"].get("integrin", {})
    if (paths == ["species.selectin.wall_density_per_um2",
                  "species.integrin.wall_density_per_um2"]
            and values["shear_rate_per_s"] == SHEAR_RATE_PER_S
            and integrin.get("unstressed_on_rate_per_s") == INTEGRIN_ON_RATE_PER_S):
        return PUBLISHED_STATES
    return ()


def _state_at(data, x, y, point):
    """The diagram's state at a published point that lies on its grid, else None."""
    from .analysis import INVALID_CODE, STATES

    try:
        code = int(data["point_state"].sel({x: point.selectin_per_um2,
                                            y: point.icam_per_um2}))
    except KeyError:
        return None
    return "invalid" if code == INVALID_CODE else STATES[code]


def build_parser() -> argparse.ArgumentParser:
    """The `jaxad` command's parser: one subcommand each for simulate, scene-keys, sweep, diagram
    and fit (docs/reference/cli.md is generated from its help).

    Returns: the parser."""
    parser = argparse.ArgumentParser(
        prog="jaxad", description=" ".join(__doc__.split("\n\n")[0].split()),
        epilog="Exit codes: 0 success, 2 bad input (a scene key, an option, or an output "
               "path that cannot be written: checked before anything runs), 1 an invalid run "
               "(non-finite values, a step limited by the gap guard, or unresolved bond "
               "overflow), 130 interrupted (a sweep resumes when rerun). Scene keys: "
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
    diagram.add_argument("--adaptive", action="store_true",
                         help="map the boundaries adaptively: a coarse start, refined where "
                              "states differ, seeds added where a state is undecided "
                              "([sweep.adaptive], docs/guide/sweeps.md)")
    diagram.add_argument("--out", default=str(DIAGRAM_OUT), metavar="DIR",
                         help=f"output folder (default {DIAGRAM_OUT})")
    diagram.add_argument("--scene", metavar="FILE",
                         help="another sweep scene with two axes (default: the shipped "
                              "state_diagram[_quick].toml)")
    diagram.add_argument("--quiet", action="store_true", help="no progress on stderr")
    fitting = commands.add_parser(
        "fit", help="fit scene keys to measured mean rolling velocities (JSON on stdout)",
        epilog="--quick only checks that the pipeline runs end to end; a fit needs the "
               "default settings (far longer).")
    fitting.add_argument("data", help="CSV: scene-key columns, mean_velocity_um_per_s, "
                                      "sem_um_per_s (optional paused_fraction, "
                                      "paused_fraction_sem, weight, label); or E10's genotype "
                                      "rows (the format of jaxad/data/in_vivo_rolling.csv)")
    fitting.add_argument("--scene", metavar="SCENE.toml",
                         help="the scene each row sets its keys in (a file or a shipped "
                              "scene's name); required for the general format")
    fitting.add_argument("--quick", action="store_true",
                         help="a smoke test of the pipeline, not a fit (minutes): short runs, "
                              "few seeds and steps, too few to settle: its loss may rise, and "
                              "it may return its start")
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


def main(argv: Sequence[str] | None = None) -> int:
    """Run the `jaxad` command; errors of input are printed as one line, not raised.

    Arguments: `argv` the arguments after the program's name (default `sys.argv[1:]`).
    Returns: the exit code (module docstring): 0 success, 1 an invalid run, 2 bad input or an
    output that cannot be written, 130 (`INTERRUPTED`) on Ctrl-C."""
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
    except (SceneError, DataError, FitError, OutputError) as error:
        print(f"jaxad: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"jaxad: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(_interrupted(arguments), file=sys.stderr)
        return INTERRUPTED


INTERRUPTED = 130
"""Exit code of a command stopped by Ctrl-C (128 + SIGINT, as a shell reports it)."""


def _interrupted(arguments) -> str:
    """The one line printed on Ctrl-C: what was kept, and how to go on."""
    start = "\n" if getattr(sys.stderr, "isatty", lambda: False)() else ""  # end a \r line
    if arguments.command in ("sweep", "diagram"):
        return (f"{start}jaxad: interrupted; finished chunks are kept in {arguments.out} (the "
                "running one from its last checkpoint): rerun the same command to resume")
    return f"{start}jaxad: interrupted; nothing was written"


def console_main() -> int:
    """The `jaxad` command (and `python -m jaxad.cli`): `main` with matplotlib drawing off
    screen. The command only writes figures to files, so it selects the "Agg" backend, unless
    `MPLBACKEND` names another; the library itself (`jaxad.plot`) never chooses one, which would
    switch a Jupyter kernel's inline figures off. Returns the exit code."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    return main()


if __name__ == "__main__":
    sys.exit(console_main())



