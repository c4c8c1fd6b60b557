"""Figures (layer 9): state-diagram maps, overlaid boundaries, trajectories, velocity
distributions and pause curves, drawn with matplotlib.

Every function takes an optional `ax` and returns the `matplotlib.axes.Axes` it drew on. Axis
labels come from the sweep dataset's coordinates (plain words and units); titles are plain
language. Log axes are drawn in log10 positions (`jaxad.analysis.axis_positions`), so that a
value of 0 can be shown at the left or bottom edge, labelled "0".

Importing this module leaves matplotlib's backend alone, so that a Jupyter kernel keeps its
inline backend and shows the figures. The command line (`jaxad.cli.console_main`) draws off
screen: it picks "Agg" unless `MPLBACKEND` says otherwise.
"""

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib
import matplotlib.lines
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Patch

from .analysis import (
    FIRM_ADHESION_RATIO,
    INVALID_CODE,
    NO_ADHESION_RATIO,
    STATES,
    axis_positions,
    boundary,
)
from .published import PublishedState

if TYPE_CHECKING:  # xarray is imported where it is used
    import matplotlib.figure
    import xarray as xr

STATE_COLOURS = ("#d9d9d9", "#7fb3d5", "#c0392b")
INVALID_COLOUR = "#f6e7a1"
"""Pale yellow: points with no valid seed (every cell flagged invalid, or not yet run)."""
STATE_LABELS = {"no_adhesion": "no adhesion", "rolling": "rolling",
                "firm_adhesion": "firm adhesion"}
BOUNDARY_NAMES = {FIRM_ADHESION_RATIO: "firm adhesion / rolling",
                  NO_ADHESION_RATIO: "rolling / no adhesion"}
WALL_MOLECULE = {"selectin": "selectin", "integrin": "ICAM-1"}
CELL_MOLECULE = {"selectin": "sLeˣ", "integrin": "β2-integrin"}


SHORT_NAMES = {"kf0_per_s": "on rate", "kr0_per_s": "off rate",
               "gamma_angstrom": "reactive compliance", "shear_rate_per_s": "shear rate",
               "wall_density_per_um2": "wall density", "cell_density_per_um2": "cell density"}
BOUNDARY_TITLES = {FIRM_ADHESION_RATIO: "Boundary of firm adhesion (velocity 2% of free flow)",
                   NO_ADHESION_RATIO: "Boundary of adhesion (velocity 50% of free flow)"}


def value_label(coordinate: "xr.DataArray", value: float) -> str:
    """Short label of one axis value, e.g. "integrin on rate 10 1/s".

    Arguments: `coordinate` a sweep axis coordinate (its name and attrs); `value` in its unit."""
    path = coordinate.attrs.get("scene_key", str(coordinate.name))
    parts = path.split(".")
    if parts[0] == "species" and parts[-1] == "wall_density_per_um2":
        return f"{WALL_MOLECULE.get(parts[1], parts[1])} {value:g} /µm²"
    if parts[0] == "species" and parts[-1] == "cell_density_per_um2":
        return f"{CELL_MOLECULE.get(parts[1], parts[1])} on the cell {value:g} /µm²"
    name = SHORT_NAMES.get(parts[-1], coordinate.attrs.get("long_name", parts[-1]))
    if parts[0] == "species":
        name = f"{parts[1]} {name}"
    unit = coordinate.attrs.get("units", "")
    return f"{name} {value:g}" + (f" {unit}" if unit and unit != "1" else "")


def axis_label(coordinate: "xr.DataArray") -> str:
    """Plain-language label with units for a sweep axis coordinate."""
    path = coordinate.attrs.get("scene_key", coordinate.name)
    unit = coordinate.attrs.get("units", "")
    parts = path.split(".")
    if parts[0] == "species" and parts[2] == "wall_density_per_um2":
        text = f"{WALL_MOLECULE.get(parts[1], parts[1])} density on the wall"
    elif parts[0] == "species" and parts[2] == "cell_density_per_um2":
        text = f"{CELL_MOLECULE.get(parts[1], parts[1])} density on the cell"
    elif parts[0] == "species":
        text = f"{parts[1]} {coordinate.attrs.get('long_name', parts[2])}"
    else:
        text = coordinate.attrs.get("long_name", path)
    return f"{text} ({unit})" if unit and unit != "1" else text


def _is_log(coordinate):
    return coordinate.attrs.get("spacing") == "log"


def _edges(positions):
    """Cell edges around grid positions: midpoints, extended by half a step at both ends."""
    if len(positions) == 1:
        return np.array([positions[0] - 0.5, positions[0] + 0.5])
    middle = 0.5 * (positions[1:] + positions[:-1])
    return np.concatenate([[2 * positions[0] - middle[0]], middle,
                           [2 * positions[-1] - middle[-1]]])


LABEL_EVERY_VALUE_UP_TO = 8
"""Log axes with at most this many values label each one; longer ones label the decades."""


def _log_ticks(axis_setter, values, positions):
    """Ticks on a log axis: every value (few values) or the decades 1, 10, 100 … inside the
    positive range; and "0" at the zero value's edge position."""
    positive = positions[values > 0]
    if len(values) <= LABEL_EVERY_VALUE_UP_TO:
        ticks, labels = list(positive), [f"{v:.3g}" for v in values[values > 0]]
    else:
        decades = np.arange(np.ceil(positive.min() - 1e-9), np.floor(positive.max() + 1e-9) + 1)
        ticks, labels = list(decades), [f"{10**d:g}" for d in decades]
    if np.any(values == 0):
        ticks.insert(0, positions[values == 0][0])
        labels.insert(0, "0")
    axis_setter(ticks, labels)


def _position_axes(ax, dataset, x, y):
    """Axis positions of x and y, with their labels and ticks set on `ax`."""
    result = []
    for name, set_ticks, set_label in ((x, ax.set_xticks, ax.set_xlabel),
                                       (y, ax.set_yticks, ax.set_ylabel)):
        values = dataset[name].values.astype(float)
        positions = axis_positions(values, _is_log(dataset[name]))
        if _is_log(dataset[name]):
            _log_ticks(set_ticks, values, positions)
        set_label(axis_label(dataset[name]))
        result.append(positions)
    edges = [_edges(p) for p in result]
    ax.set_xlim(edges[0][0], edges[0][-1])
    ax.set_ylim(edges[1][0], edges[1][-1])
    return result


def _boundary_positions(found, log):
    convert = (lambda v: np.log10(v)) if log else (lambda v: v)  # noqa: E731
    with np.errstate(all="ignore"):
        return found["position"].values, convert(found["lower"].values), \
            convert(found["upper"].values)


def state_map(dataset: "xr.Dataset", x: str, y: str, ax: Axes | None = None,
              levels: tuple[float, ...] = (FIRM_ADHESION_RATIO, NO_ADHESION_RATIO),
              title: str = "Adhesive state of the cell") -> Axes:
    """Regions of each state (the state of the geometric-mean V/V_H over seeds) on the grid of
    axes `x`, `y`, with the boundaries V/V_H = `levels` (level sets of the seed-mean
    log10(V/V_H), interpolated linearly in axis positions) and their bootstrap bands along `y`
    (`jaxad.analysis.boundary`).

    `dataset`: `jaxad.analysis.label_states` output with dimensions `x`, `y`, `seed`. Of an
    adaptive sweep (`jaxad.adaptive`), the points that ran are marked (dots, larger with more
    seeds) and the others show the state of their interpolated field.

    Arguments: `dataset` as above; `x`, `y` the axes' names; `ax` the axes to draw on (None: a
    new figure's); `levels` the boundaries' V/V_H; `title` the plot's.
    Returns: the axes.
    """
    ax = ax or plt.subplots(figsize=(6.4, 6.2))[1]
    x_positions, y_positions = _position_axes(ax, dataset, x, y)
    states = dataset["point_state"].transpose(y, x).values
    invalid = states == INVALID_CODE
    colours = matplotlib.colors.ListedColormap(STATE_COLOURS).with_extremes(bad=INVALID_COLOUR)
    ax.pcolormesh(_edges(x_positions), _edges(y_positions), np.ma.masked_where(invalid, states),
                  cmap=colours, vmin=-0.5, vmax=len(STATES) - 0.5, shading="flat")
    handles = [Patch(color=c, label=STATE_LABELS[s]) for c, s in zip(STATE_COLOURS, STATES,
                                                                       strict=True)]
    if invalid.any():
        handles.append(Patch(color=INVALID_COLOUR, label="no valid run (flagged or not run)"))
    field = _field(dataset).transpose(y, x).values
    for number, level in enumerate(levels):
        style = dict(colors="black", linewidths=1.6, linestyles=("-", "--")[number % 2])
        if (np.nanmin(field) < np.log10(level) < np.nanmax(field)
                and min(field.shape) > 1):
            ax.contour(x_positions, y_positions, field, levels=[np.log10(level)], **style)
        _, lower, upper = _boundary_positions(boundary(dataset, level, x, y),
                                              _is_log(dataset[y]))
        ax.fill_between(x_positions, lower, upper, color="black", alpha=0.15, lw=0)
        handles.append(matplotlib.lines.Line2D(
            [], [], color="black", lw=1.6, ls=style["linestyles"],
            label=f"{BOUNDARY_NAMES.get(level, '')} boundary (V/V_H = {level:g})"))
    handles.append(Patch(color="black", alpha=0.15, label="68% bootstrap band over seeds"))
    handles += _run_points(ax, dataset, x, y, x_positions, y_positions)
    ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13),
              ncol=2, frameon=False)
    ax.set_title(title)
    return ax


def _field(dataset):
    """The seed-mean log10(V/V_H) to draw: an adaptive sweep's interpolated field, else the
    mean."""
    name = ("log_velocity_ratio_field" if "log_velocity_ratio_field" in dataset
            else "log_velocity_ratio_mean")
    return dataset[name]


def _run_points(ax, dataset, x, y, x_positions, y_positions):
    """Mark the points an adaptive sweep ran (a dot, its area by seeds run); returns the legend
    handles (none for a grid)."""
    if "seeds_run" not in dataset:
        return []
    seeds = dataset["seeds_run"].transpose(y, x).values
    rows, columns = np.nonzero(seeds > 0)
    ax.scatter(x_positions[columns], y_positions[rows], s=6 * seeds[rows, columns], c="black",
               lw=0, zorder=4)
    return [matplotlib.lines.Line2D([], [], ls="", marker="o", ms=3, color="black",
                                    label="point run (dot area: seeds)")]


def velocity_map(dataset: "xr.Dataset", x: str, y: str,
                 velocities_um_per_s: Mapping[str, float], ax: Axes | None = None,
                 title: str = "Rolling velocity") -> Axes:
    """The cell's mean velocity (µm/s; the geometric mean over seeds, log colour scale) on the
    grid of axes `x`, `y`, with the level sets at `velocities_um_per_s` (a {label: µm/s} dict)
    and their 68% bootstrap bands along `y` (`jaxad.analysis.boundary` at V/V_H = velocity /
    V_H, V_H the dataset's mean hydrodynamic velocity).

    `dataset`: `jaxad.analysis.label_states` output with dimensions `x`, `y`, `seed`; `ax` and
    `title` as `state_map`'s. Returns: the axes.
    """
    ax = ax or plt.subplots(figsize=(6.4, 6.2))[1]
    x_positions, y_positions = _position_axes(ax, dataset, x, y)
    free = float(dataset["hydrodynamic_velocity_um_per_s"].mean())
    velocity = free * 10.0 ** _field(dataset).transpose(y, x).values
    mesh = ax.pcolormesh(_edges(x_positions), _edges(y_positions), velocity, cmap="viridis",
                         norm=matplotlib.colors.LogNorm(), shading="flat")
    bar = ax.figure.colorbar(mesh, ax=ax)
    bar.set_label("mean velocity (µm/s)")
    bar.ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    bar.ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    for number, (label, level) in enumerate(velocities_um_per_s.items()):
        found = boundary(dataset, level / free, x, y)
        middle, lower, upper = _boundary_positions(found, _is_log(dataset[y]))
        ax.plot(x_positions, middle, "o-", color=f"C{number + 1}", lw=1.6, ms=3,
                label=f"{label}: {level:.3g} µm/s")
        ax.fill_between(x_positions, lower, upper, color=f"C{number + 1}", alpha=0.3, lw=0)
    ax.legend(fontsize=7, title="68% bootstrap bands", title_fontsize=7, loc="lower left")
    ax.set_title(title)
    return ax


LEGEND_INSIDE_MAX = 4
"""The most curves whose legend `overlay_boundaries` puts inside the axes; with more (E6's six
families) it goes below them, where it cannot hide a curve."""
LEGEND_DROP_INCHES = 0.5
"""How far (in) below the axes' bottom edge a legend below them starts: clear of the tick
labels and the axis label at their default sizes, whatever the axes' height."""
LEGEND_TWO_COLUMNS_MAX_CHARACTERS = 45
"""The longest label that a legend below the axes sets in two columns; with a longer one it
takes one, so that it stays within the axes' width (E6's, E7's and E9's labels, of 46–60
characters, take one)."""


NO_CROSSING_NOTE = "(no crossing on the grid)"
"""Appended to the legend label of a family that `overlay_boundaries` has no curve for."""


def overlay_boundaries(families: Sequence[tuple[str, "xr.Dataset"]], x: str, y: str,
                       level: float, ax: Axes | None = None, title: str | None = None) -> Axes:
    """Boundaries V/V_H = `level` of several sweeps, one curve and band per (label, dataset) of
    `families`, over the axes `x`, `y`. A family whose boundary crosses no column of the grid
    draws nothing, and its legend entry says so. Returns: the axes."""
    ax = ax or plt.subplots(figsize=(6.4, 5.0))[1]
    first = families[0][1]
    x_positions, _ = _position_axes(ax, first, x, y)
    labels = []
    for number, (label, dataset) in enumerate(families):
        found = boundary(dataset, level, x, y)
        middle, lower, upper = _boundary_positions(found, _is_log(dataset[y]))
        if not np.isfinite(middle).any():
            label = f"{label} {NO_CROSSING_NOTE}"
        labels.append(label)
        ax.plot(x_positions, middle, "o-", color=f"C{number}", lw=1.6, ms=3, label=label)
        ax.fill_between(x_positions, lower, upper, color=f"C{number}", alpha=0.2, lw=0)
    ax.set_title(title or BOUNDARY_TITLES.get(level, f"Where the velocity is {100 * level:g}% "
                                                   "of free flow"))
    placement = _legend_below(ax, labels) if len(labels) > LEGEND_INSIDE_MAX else {}
    ax.legend(fontsize=8, title="68% bootstrap bands", title_fontsize=7, **placement)
    return ax


def _legend_below(ax, labels):
    """`Axes.legend` placement arguments for a legend of `labels` below `ax`,
    `LEGEND_DROP_INCHES` under its bottom edge: two columns, or one if a label is longer than
    `LEGEND_TWO_COLUMNS_MAX_CHARACTERS`."""
    wide = max(len(label) for label in labels) > LEGEND_TWO_COLUMNS_MAX_CHARACTERS
    under_axis_labels = ax.transAxes + matplotlib.transforms.ScaledTranslation(
        0, -LEGEND_DROP_INCHES, ax.figure.dpi_scale_trans)
    return {"loc": "upper center", "bbox_to_anchor": (0.5, 0), "ncol": 1 if wide else 2,
            "bbox_transform": under_axis_labels}


def trajectories(series: Sequence[tuple[str, np.ndarray, np.ndarray]], ax: Axes | None = None,
                 title: str = "Distance travelled by the cell") -> Axes:
    """x(t) curves: `series` is a list of (label, time_s (T,), distance_um (seeds, T)).
    Returns: the axes."""
    ax = ax or plt.subplots(figsize=(6.4, 4.2))[1]
    for number, (label, time_s, distance_um) in enumerate(series):
        for row, distance in enumerate(np.atleast_2d(distance_um)):
            ax.plot(time_s, distance, color=f"C{number}", lw=0.8,
                    label=label if row == 0 else None)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance travelled (µm)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return ax


def velocity_distributions(series: Sequence[tuple[str, "xr.DataArray"]], ax: Axes | None = None,
                           title: str = "How fast the cell moves over short windows") -> Axes:
    """Densities of window velocity / V_H: `series` is a list of (label, DataArray over
    `velocity_ratio_bin`) from `jaxad.analysis.velocity_distribution`. Returns: the axes."""
    ax = ax or plt.subplots(figsize=(6.4, 4.2))[1]
    for number, (label, density) in enumerate(series):
        ax.step(density["velocity_ratio_bin"], density.values, where="mid", color=f"C{number}",
                label=label)
    ax.set_xlabel("window velocity / free-stream velocity V_H")
    ax.set_ylabel("probability density")
    ax.set_yscale("symlog", linthresh=0.1)
    ax.set_title(title)
    ax.legend(fontsize=8)
    return ax


def pause_curves(series: Sequence[tuple[str, np.ndarray, "xr.Dataset"]], xlabel: str,
                 ax: Axes | None = None, title: str = "Fraction of time the cell is paused"
                 ) -> Axes:
    """Paused fraction (in %) with bands: `series` is a list of (label, x values, band) with
    `band` from `jaxad.analysis.seed_band` (variables mean, lower, upper). Returns: the axes."""
    ax = ax or plt.subplots(figsize=(6.4, 4.2))[1]
    for number, (label, x_values, band) in enumerate(series):
        ax.plot(x_values, 100 * band["mean"].values, "o-", color=f"C{number}", label=label)
        ax.fill_between(x_values, 100 * band["lower"].values, 100 * band["upper"].values,
                        color=f"C{number}", alpha=0.2, lw=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("time paused (%)")
    ax.set_ylim(bottom=0)
    ax.set_title(title)
    ax.legend(fontsize=8, title="68% bootstrap bands", title_fontsize=7)
    return ax


def save(ax: Axes, path: str | Path, dpi: int = 130) -> None:
    """Save the figure of `ax` to `path` (its format by the suffix) at `dpi`, and close it."""
    figure = ax.figure
    figure.tight_layout()
    figure.savefig(path, dpi=dpi)
    plt.close(figure)


def published_states(ax: Axes, dataset: "xr.Dataset", x: str, y: str,
                     points: Iterable[PublishedState]) -> list:
    """Mark published states on a `state_map` of `dataset` over wall densities `x` (selectin)
    and `y` (ICAM-1): each point of `points` (`jaxad.published.PublishedState`) within the
    grid as a circle in its published state's colour, outlined black, so that it stands out
    where the map's own state differs. Returns: the legend handles."""
    positions = []
    for name in (x, y):
        values = dataset[name].values.astype(float)
        log = _is_log(dataset[name])
        grid = axis_positions(values, log)
        positions.append((values, grid, log))
    drawn = False
    for point in points:
        where = []
        for value, (values, grid, log) in zip((point.selectin_per_um2, point.icam_per_um2),
                                              positions, strict=True):
            if not values.min() <= value <= values.max():
                break
            where.append(grid[values == 0][0] if value == 0 and log else
                         np.log10(value) if log else value)
        if len(where) == 2:
            ax.plot(*where, "o", ms=9, mfc=STATE_COLOURS[STATES.index(point.state)],
                    mec="black", mew=1.4, zorder=5)
            drawn = True
    if not drawn:
        return []
    return [matplotlib.lines.Line2D([], [], ls="", marker="o", ms=8, mfc="white", mec="black",
                                    mew=1.4, label="published state (its colour)")]


def diagram_figure(dataset: "xr.Dataset", x: str, y: str, title: str,
                   points: Iterable[PublishedState] = ()) -> "matplotlib.figure.Figure":
    """The main state-diagram figure: the states with both boundaries and their bands, and
    the published states `points` marked (left); the mean velocity on a log colour scale with
    the same boundaries, where the rolling band shows as the range between them (right).

    Arguments: `dataset` `jaxad.analysis.label_states` output with dimensions `x`, `y`, `seed`;
    `title` the figure's; `points` as `published_states`'.
    Returns: the figure."""
    figure, (left, right) = plt.subplots(1, 2, figsize=(13.4, 6.6))
    state_map(dataset, x, y, ax=left, title="Adhesive state")
    handles = published_states(left, dataset, x, y, points)
    if handles:
        legend = left.get_legend()
        left.legend(handles=[*legend.legend_handles, *handles], fontsize=7, ncol=2,
                    loc="upper center", bbox_to_anchor=(0.5, -0.13), frameon=False)
    free = float(dataset["hydrodynamic_velocity_um_per_s"].mean())
    velocity_map(dataset, x, y, {"firm adhesion / rolling": FIRM_ADHESION_RATIO * free,
                                 "rolling / no adhesion": NO_ADHESION_RATIO * free},
                 ax=right, title="Mean velocity (boundaries at 2% and 50% of free flow)")
    figure.suptitle(title)
    figure.tight_layout()
    return figure
