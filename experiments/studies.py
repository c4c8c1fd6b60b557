"""Shared pieces of the study scripts E2–E9 (docs/results/studies.md): command-line options, running
a sweep scene into the study's resumable store, and the two kinds of study figures (boundary
families; trajectories with velocity distributions and pause fractions).

Each study script builds a scene text with a `[sweep]` table and calls these; its output folder
(default `jaxad-output/<study>`) gets `<study>.png`, `<study>.nc` and `store/` (rerunning a
study resumes its sweep). `--from-store` runs nothing and rebuilds the figure and the printed
tables from a complete store as it was run, including one that an earlier default dt rule ran,
which a rerun refuses to resume (docs/results/studies.md, "Time step rules"). The boundary studies'
`--partial` does the same from the chunks finished so far, for a look at a long sweep while it
runs.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from jaxad import plot, sweep
from jaxad.analysis import boundary, label_states, seed_band, velocity_distribution
from jaxad.scene import DEFAULT_EFFECTS, SceneError

LOG_GRID_FULL = "{log_from = 1, to = 100, points = 15, with_zero = true}"
"""E2's density axes in full mode: 0 and 1–100 /µm² on a 15-point log grid (16 values)."""

QUICK_DT_S = 1e-5
"""dt (s) of the `--quick` runs (a pipeline check: 2 seeds × 0.2 s) of the boundary studies
that sweep the shear rate (E6, E9); the others take the default. Their full runs take the
default, the rule at each shear rate (5e-5, 1.25e-5 and 5e-6 s at 100, 400 and 1000 1/s;
`jaxad.sweep`, "Time step"). Measured here (2 shared cores), when a shear sweep ran
the largest rate's 2e-6 s everywhere: E6's quick run took 35 s at 1e-5 s and 64 s at 2e-6 s;
E9's ran past 15 minutes at either dt under load 5 (both killed), so 5× its steps is not
affordable in a pipeline check. Quick mode keeps 1e-5 s and prints the `TimeStepWarning` (a
V/V_H bias of order −3% at 1000 1/s, docs/results/accuracy.md)."""


def parse(description, study, argv, quick_seeds=2, quick_duration=0.2, duration=10.0,
          add_options=None):
    """Parse --quick, --seeds, --duration (default `duration` s), --out, --from-store from
    `argv`, and a study's own options (`add_options(parser)`); quick mode sets seeds and
    duration unless they are given. Returns (arguments, out folder), creating the folder."""
    parser = argparse.ArgumentParser(description=description)
    if add_options is not None:
        add_options(parser)
    parser.add_argument("--quick", action="store_true",
                        help=f"CI settings: {quick_seeds} seeds × {quick_duration} s, coarse grid"
                             " (--seeds and --duration, when given, override them)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per point (default 4)")
    parser.add_argument("--duration", type=float, default=None,
                        help=f"simulated s per run (default {duration:g})")
    parser.add_argument("--out", default=str(Path("jaxad-output") / study),
                        help="output folder (default jaxad-output/STUDY)")
    parser.add_argument("--from-store", action="store_true",
                        help="run nothing: build the figure and tables from the complete store "
                             "in OUT/store as it was run, even one an earlier default dt rule "
                             "ran (which a rerun would refuse to resume)")
    arguments = parser.parse_args(argv)
    seeds, run_s = (quick_seeds, quick_duration) if arguments.quick else (4, duration)
    arguments.seeds = seeds if arguments.seeds is None else arguments.seeds
    arguments.duration = run_s if arguments.duration is None else arguments.duration
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    return arguments, out


def scene_text(duration, seeds, body, axes, trajectory=False, dt_s=None, integrator=None):
    """A sweep scene: `body` (tables such as [species.selectin]) and `axes` (lines of [sweep]).

    `dt_s` None leaves dt to the scene default: 5e-5 s at G = 100 1/s, and for a sweep over
    shear the rule at each shear rate (`jaxad.sweep`, "Time step"), which is the
    `integrator`'s (None: the scene default, implicit Euler)."""
    effects = list(DEFAULT_EFFECTS) + (["trajectory"] if trajectory else [])
    interval = f"trajectory_interval_s = {max(1e-3, duration / 400):g}\n" if trajectory else ""
    dt_line = "" if dt_s is None else f"dt_s = {dt_s}\n"
    integrator_line = "" if integrator is None else f"integrator = \"{integrator}\"\n"
    return (f"[scene]\nduration_s = {duration}\neffects = {effects!r}\n"
            f"{interval}{dt_line}{integrator_line}"
            f"{body}\n[sweep]\nseeds = {seeds}\n{axes}\n")


def run(text, out, study, from_store=False, partial=False):
    """Run the sweep `text` into `out/store/<study>`, label states, write `out/<study>.nc`.
    `from_store`: run nothing and assemble the complete store as it was run
    (`jaxad.sweep.assemble`), whatever `text` and today's default dt rule say. `partial`
    (implies `from_store`): assemble the chunks finished so far, even while the sweep runs;
    the other cells are NaN (`finished` 0).
    A bad scene, a store that holds another sweep or an incomplete one (`SceneError`,
    `sweep.StoreMismatch`) exits with status 2 and the reason on stderr, as `jaxad sweep`
    does."""
    store = out / "store" / study
    try:
        if from_store or partial:
            data = label_states(sweep.assemble(store, partial=partial))
            so_far = (f", {data.attrs['cells_finished']} of {data.attrs['cells_total']} cells "
                      "finished so far" if partial else "")
            print(f"{study}: built from the store {store} as it was run (time step "
                  f"{_time_steps(data)}){so_far}, without running it")
        else:
            data = label_states(sweep.run(sweep.parse_sweep(text), store))
    except SceneError as error:
        print(f"{study}: error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    sweep.write_netcdf(data, out / f"{study}.nc")
    print(f"wrote {out / (study + '.nc')}")
    return data


def _time_steps(data):
    """'3e-05 s', or '5e-05–5e-06 s' where the points ran different time steps."""
    values = np.unique(data["time_step_s"].values)
    return (f"{values[0]:g} s" if len(values) == 1
            else f"{values.max():g}–{values.min():g} s")


def runs_described(data):
    """'10 s per run, 4 seeds per point': what the store's cells ran, for a figure's title;
    of a partial store (`run`'s `partial`), also how many cells have finished; of an adaptive
    one, its share of the full grid's cell-seconds."""
    text = f"{data.attrs['duration_s']:g} s per run, {data.sizes['seed']} seeds per point"
    if data.attrs.get("sweep_mode") == "adaptive":
        share = data.attrs["simulated_cell_seconds"] / data.attrs["grid_cell_seconds"]
        text = (f"{data.attrs['duration_s']:g} s per run, adaptive: up to {data.sizes['seed']} "
                f"seeds per point, {share:.0%} of the grid's cell-seconds")
    if "cells_finished" in data.attrs:
        text += f"; {data.attrs['cells_finished']} of {data.attrs['cells_total']} cells so far"
    return text


def describe(data, names):
    """'selectin 10, ICAM-1 4' for the coordinates `names` of a point."""
    return ", ".join(f"{plot.axis_label(data[n]).split(' density')[0]} {float(data[n]):g}"
                     for n in names)


def boundary_families(data, families, x, y, levels, axes):
    """Overlaid boundaries, one of `axes` per level, one curve per family (every combination of
    the dimensions `families`); prints each boundary with its band. Of a partial store
    (`run`'s `partial`), a family with cells not yet run is listed and left out."""
    stacked = data.stack(family=families)
    groups = []
    for number in range(stacked.sizes["family"]):
        member = stacked.isel(family=number)
        label = ", ".join(plot.value_label(data[f], float(member[f])) for f in families)
        if "finished" in member and not member["finished"].all():
            print(f"{label}: {int(member['finished'].sum())} of {member['finished'].size} "
                  "cells finished so far; left out until its chunks finish")
            continue
        groups.append((label, member.drop_vars(["family", *families])))
    for label, member in groups:
        print(f"{label}: {_point_states(member)}")
    if not groups:
        print("no family has finished yet: nothing to draw")
        for ax in axes:
            ax.text(0.5, 0.5, "no family has finished yet", ha="center", transform=ax.transAxes)
        return
    for ax, level in zip(axes, levels, strict=True):
        plot.overlay_boundaries(groups, x, y, level, ax=ax)
        for label, member in groups:
            found = boundary(member, level, x, y)
            text = "; ".join(
                f"{float(v):g}: {crossing_text(found, i)}" for i, v in enumerate(found[x].values))
            print(f"V/V_H = {level:g} boundary, {label}: {plot.axis_label(data[y])} at "
                  f"{plot.axis_label(data[x]).split(' (')[0]} = {text}")


def save(figure, out, study, title):
    """Title, lay out and write `out/<study>.png`; print what was written."""
    import matplotlib.pyplot as plt

    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(out / f"{study}.png", dpi=110)
    plt.close(figure)
    print(f"wrote {out / (study + '.png')}")


def crossing_text(found, index):
    """'value [lower, upper]' of boundary `found` (`jaxad.analysis.boundary`) at x index
    `index`, or 'no crossing'."""
    value = float(found["value"][index])
    if not np.isfinite(value):
        return "no crossing"
    lower, upper = float(found["lower"][index]), float(found["upper"][index])
    return f"{value:.3g} [{lower:.3g}, {upper:.3g}]"


def trajectory_study(data, axis, fixed, out, study, title):
    """Trajectories (first seed of each value), window-velocity distributions and paused
    fractions along `axis`; prints V/V_H and paused fraction with standard errors."""
    import matplotlib.pyplot as plt

    figure, (left, middle, right) = plt.subplots(1, 3, figsize=(17, 4.6))
    values = data[axis].values
    name = plot.axis_label(data[axis])
    series, distributions = [], []
    for value in values:
        point = data.sel({axis: value})
        label = plot.value_label(data[axis], value)
        series.append((label, point["time_s"].values,
                       point["trajectory_distance_um"].isel(seed=0).values))
        distributions.append((label, velocity_distribution(point)))
        print(f"{label} ({fixed}): V/V_H = {float(point['velocity_ratio_mean']):.3g} ± "
              f"{float(point['velocity_ratio_standard_error']):.2g}, paused "
              f"{100 * float(point['paused_fraction_mean']):.1f} ± "
              f"{100 * float(point['paused_fraction_standard_error']):.1f} %, "
              f"{_state_summary(point)}")
    plot.trajectories(series, ax=left, title="Distance travelled (one seed per value)")
    plot.velocity_distributions(distributions, ax=middle)
    plot.pause_curves([(fixed, values, seed_band(data["paused_fraction"]))], name, ax=right)
    save(figure, out, study, title)


def _point_states(member):
    """'12 no adhesion, 40 rolling, 204 firm adhesion points; of 1024 cells 0 flagged, 0
    overflowed, 3 with a formation delayed one step': the points of `member` by `point_state`
    (the state of the geometric-mean V/V_H over seeds, whose level sets are the boundaries),
    its cells with a `jaxad.step` error flag (`error_flags`) or an unresolved capacity
    overflow, and those with `FLAG_FORMATION_DELAYED` (informational: results valid)."""
    from jaxad.analysis import INVALID, state_counts
    from jaxad.step import FLAG_FORMATION_DELAYED, error_flags

    by_state = state_counts(member["point_state"].values)
    invalid = by_state.pop(INVALID)
    counts = ", ".join(f"{count} {state.replace('_', ' ')}" for state, count in by_state.items())
    ran = member["ran"].values == 1 if "ran" in member else np.ones(member["flags"].shape, bool)
    flags, overflow = member["flags"].values[ran], member["overflow"].values[ran]
    flags = np.nan_to_num(flags).astype(np.int64)  # float with NaN in a partial store's read
    run = (f" ({int((member['seeds_run'].values > 0).sum())} run, the others interpolated)"
           if "seeds_run" in member else "")
    delayed = np.sum(flags & FLAG_FORMATION_DELAYED != 0)
    return (f"{counts} points{run}; of {flags.size} cells {np.sum(error_flags(flags) != 0)} "
            f"flagged, {np.sum(overflow != 0)} overflowed, {delayed} with a formation delayed "
            "one step"
            + (f"; {invalid} points with no valid seed" if invalid else ""))


def _state_summary(point):
    from jaxad.analysis import STATES

    fractions = point["state_fraction"].values
    return ", ".join(f"{100 * f:.0f}% {s.replace('_', ' ')}" for s, f in
                     zip(STATES, fractions, strict=True) if f > 0)


def trajectory_main(argv, doc, study, body, axis, values, fixed, title):
    """A whole trajectory study (E3, E5, E8): sweep the scene key `axis` over `values` (a TOML
    list) with the species tables `body`, then `trajectory_study`."""
    arguments, out = parse(doc.splitlines()[0], study, argv)
    text = scene_text(arguments.duration, arguments.seeds, body, f"{axis} = {values}",
                      trajectory=True)
    data = run(text, out, study, arguments.from_store)
    dimension = sweep.dimension_name(axis)
    trajectory_study(data, dimension, fixed, out, study, f"{title} ({runs_described(data)})")
    return data


def _boundary_options(parser):
    parser.add_argument("--partial", action="store_true",
                        help="run nothing: build the figure and tables from the chunks of "
                             "OUT/store finished so far, even while the sweep runs; families "
                             "not yet complete are listed and left out")
    parser.add_argument("--integrator", choices=("implicit", "pade"), default=None,
                        help="the time integrator, each shear rate at its dt rule (default: "
                             "implicit Euler; pade's rule is 3x longer above 100 1/s)")


def boundary_main(argv, doc, study, body, families, x, y, title):
    """A whole boundary study (E6, E7, E9): `families` and (`x`, `y`) are (scene key, quick
    values, full values) triples; plots the V/V_H = 0.02 and 0.5 boundaries of every family."""
    import matplotlib.pyplot as plt

    from jaxad.analysis import FIRM_ADHESION_RATIO, NO_ADHESION_RATIO

    arguments, out = parse(doc.splitlines()[0], study, argv, add_options=_boundary_options)
    pick = 1 if arguments.quick else 2
    axes = "".join(f"{axis[0]} = {axis[pick]}\n" for axis in (*families, x, y))
    sweeps_shear = any(axis[0] == "flow.shear_rate_per_s" for axis in (*families, x, y))
    dt_s = QUICK_DT_S if arguments.quick and sweeps_shear else None
    text = scene_text(arguments.duration, arguments.seeds, body, axes, dt_s=dt_s,
                      integrator=arguments.integrator)
    data = run(text, out, study, arguments.from_store, arguments.partial)
    name = sweep.dimension_name
    figure, panels = plt.subplots(1, 2, figsize=(14, 6.4))  # room for a legend below
    boundary_families(data, [name(f[0]) for f in families], name(x[0]), name(y[0]),
                      (FIRM_ADHESION_RATIO, NO_ADHESION_RATIO), panels)
    save(figure, out, study, f"{title} ({runs_described(data)})")
    return data


def compare_with_grid(data, grid_store, families, x, y, levels, path):
    """An adaptive study's boundaries against the full grid's in the store `grid_store`, when
    it holds the same lattice, seeds and duration (`jaxad.adaptive.compare`: every family,
    level and `x` value, the grid's crossing and 68% band, the adaptive crossing and whether
    it agrees), and the two runs' simulated cell-seconds. Prints a Markdown table, writes it
    as JSON to `path` and returns it (None without a comparable grid)."""
    import json

    from jaxad.adaptive import compare

    try:
        full = label_states(sweep.assemble(grid_store))
    except SceneError as error:
        print(f"no full grid to compare with ({error})")
        return None
    same = (full.attrs.get("sweep_mode") != "adaptive"
            and full.attrs["duration_s"] == data.attrs["duration_s"]
            and full.sizes["seed"] == data.sizes["seed"]
            and all(np.array_equal(full[d].values, data[d].values) for d in [*families, x, y]))
    if not same:
        print(f"{grid_store} holds another sweep (lattice, seeds or duration): no comparison")
        return None
    rows = compare(data, full, x, y, levels)
    cost = {"adaptive_cell_seconds": data.attrs["simulated_cell_seconds"],
            "grid_cell_seconds": full.attrs["simulated_cell_seconds"]}
    cost["ratio"] = cost["adaptive_cell_seconds"] / cost["grid_cell_seconds"]
    print(f"adaptive against the full grid: {cost['adaptive_cell_seconds']:g} against "
          f"{cost['grid_cell_seconds']:g} simulated cell-s ({cost['ratio']:.1%}); "
          f"{sum(row['agrees'] for row in rows)} of {len(rows)} boundary values agree (in the "
          "grid's 68% band, or both without a crossing)")
    print(f"| {' | '.join(families)} | V/V_H | {plot.axis_label(data[x])} | grid [68% band] | "
          "adaptive [68% band] | agrees |")
    print("|---" * (len(families) + 5) + "|")
    def text(value, lower, upper):
        if value is None:
            return "none"
        return f"{value:.3g}" + ("" if lower is None else f" [{lower:.3g}, {upper:.3g}]")

    for row in rows:
        if row["grid"] is not None or row["adaptive"] is not None:
            print(f"| {' | '.join(f'{row[f]:g}' for f in families)} | {row['level']:g} | "
                  f"{row['x']:g} | {text(row['grid'], row['grid_lower'], row['grid_upper'])} | "
                  f"{text(row['adaptive'], row['adaptive_lower'], row['adaptive_upper'])} | "
                  f"{'yes' if row['agrees'] else 'NO'} |")
    Path(path).write_text(json.dumps({"cost": cost, "rows": rows}, indent=1))
    print(f"wrote {path}")
    return {"cost": cost, "rows": rows}
