"""Adaptive boundary mapping, the decisions: which cells of a sweep's lattice to run next,
given the results so far, and the boundaries of a partly run lattice with bootstrap bands.
Pure NumPy on arrays; `jaxad.adaptive` runs the rounds into a store.

The lattice is a grid sweep's grid (`jaxad.sweep.Sweep`: every axis's values, `seeds` the cap
on seeds per point). Two of its axes are the map (`Design.order`: by default the last two), x
and y: the boundaries are crossings along y, one per x value, as `jaxad.analysis.boundary`
finds them on a full grid. Every other axis is a family: each of its values is mapped on its
own. A sweep of one axis is a map with one x value.

Points (C order over the axes, as `Sweep.point_values`) run a prefix of the seeds, seed index s
running seed `scene.seed + s` as in a grid, so a cell's result is the grid's same cell.

A round's cells follow from the results of the rounds before it only (`next_cells`):

1. **Start.** Every `start_stride`-th lattice index along x and y (and the last), every family
   value, at `start_seeds` seeds.
2. **Seeds where the state is undecided.** A point's state is that of its seed mean of
   log10(V/V_H) (floored at `jaxad.analysis.LOG_RATIO_FLOOR`), as `point_state`. It is *decided*
   when the Student-t interval of that mean at confidence 1 − α/L lies inside one state (it
   contains neither log10 0.02 nor log10 0.5), α = `error_rate` and L the number of looks
   (`looks`: start_seeds, doubling, up to the cap). By Bonferroni over the looks, a point is
   decided into a state that its true geometric-mean V/V_H is not in with probability at most
   α (seeds independent, log V/V_H normal per point). An undecided point gets the seeds of
   the next look; one still undecided at the cap is *uncertain*.
3. **Refinement (a tree, y first).** The start points cut each map into cells. A cell is
   halved at its middle row once its two y-split points are run, else at its middle column
   once its two x-split points are run (`leaves`). Only points whose state is decided or at
   the cap count; a leaf with an undecided point waits for its seeds. A leaf with two states
   in one column (or an invalid point; or an uncertain one, with `refine_uncertain`) is
   halved along y, or along x once it is one step high, so that every column between gets
   its bracket; one whose columns each hold one state, but not the same, is halved along x.
   The new points run `start_seeds` seeds.
4. **Brackets at the cap.** Where the seed-mean field crosses a level between two lattice
   neighbours along y that are both run, both run every seed (the cap), so that the crossing
   is the full grid's own: the same points, the same seeds.

It stops when a round would add no cell: the lattice is finite and every round adds a cell.
Where the field is monotone in x and y (more adhesion molecules, more adhesion), a leaf whose
corners share a state lies in that state throughout, so the refinement finds every crossing a
full grid would find, at the same lattice neighbours; a crossing that no run point shows (a
field that turns back, or noise above the field's change over a leaf) is missed.
A leaf not split is interpolated (bilinear in axis positions, `jaxad.analysis.axis_positions`)
from its corners: a convex combination, which never crosses a level that its corners do not
(`lattice_field`).
"""

import dataclasses
import itertools
import math

import numpy as np
from numpy.typing import ArrayLike

from .analysis import FIRM_ADHESION_RATIO, INVALID_CODE, NO_ADHESION_RATIO, crossings

LEVELS = (FIRM_ADHESION_RATIO, NO_ADHESION_RATIO)
LOG_LEVELS = tuple(math.log10(level) for level in LEVELS)


@dataclasses.dataclass(frozen=True)
class Design:
    """An adaptive map's lattice and rules.

    `shape`: points per axis (families…, x, y); `positions`: the axis positions of x and y
    (`jaxad.analysis.axis_positions`); `seeds`: the cap on seeds per point; `start_stride`:
    lattice steps between start points; `start_seeds`: seeds of a new point (≥ 2);
    `error_rate`: α, the chance that a decided point is in the wrong state."""

    shape: tuple[int, ...]
    positions: tuple[np.ndarray, np.ndarray]
    seeds: int
    order: tuple[int, ...] = ()
    """The axes as (families…, x, y), indices into `shape` (the sweep's order); () is that
    order itself."""
    start_stride: int = 4
    start_seeds: int = 2
    error_rate: float = 0.05
    refine_uncertain: bool = False
    """Whether an uncertain point (undecided at the cap) also halves its leaf along y."""

    @property
    def axes_order(self) -> tuple[int, ...]:
        """The axes as (families…, x, y), indices into `shape` (`order`, or the sweep's)."""
        return tuple(self.order) if self.order else tuple(range(len(self.shape)))

    @property
    def ordered_shape(self) -> tuple[int, ...]:
        """`shape` as (families…, x, y)."""
        return tuple(self.shape[a] for a in self.axes_order)

    @property
    def families(self) -> int:
        """Number of families (the product of the axes other than x and y)."""
        return math.prod(self.ordered_shape[:-2]) if len(self.shape) > 2 else 1

    @property
    def map_shape(self) -> tuple[int, int]:
        """(x points, y points) of one family's map (x is 1 for a one-axis sweep)."""
        shape = self.ordered_shape
        return tuple(shape[-2:]) if len(shape) >= 2 else (1, shape[0])

    def family_view(self, array: ArrayLike) -> np.ndarray:
        """A per-point array (points, …) in the sweep's C order → (families, x, y, …)."""
        array = np.asarray(array)
        rest = array.shape[1:]
        ordered = np.transpose(array.reshape(self.shape + rest),
                               self.axes_order + tuple(range(len(self.shape),
                                                             len(self.shape) + len(rest))))
        return ordered.reshape((self.families, *self.map_shape, *rest))

    def flat(self, view: ArrayLike) -> np.ndarray:
        """Inverse of `family_view`: (families, x, y, …) → (points, …) in the sweep's order."""
        view = np.asarray(view)
        rest = view.shape[3:]
        ordered = view.reshape(self.ordered_shape + rest)
        inverse = tuple(np.argsort(self.axes_order))
        return np.transpose(ordered, inverse + tuple(range(len(self.shape),
                                                           len(self.shape) + len(rest)))
                            ).reshape((self.points, *rest))

    @property
    def points(self) -> int:
        """Number of lattice points."""
        return math.prod(self.shape)

    def looks(self) -> tuple[int, ...]:
        """The seed counts at which a point's state is tested: start_seeds, doubling, the cap."""
        counts = [self.start_seeds]
        while counts[-1] < self.seeds:
            counts.append(min(self.seeds, 2 * counts[-1]))
        return tuple(counts)

    def next_look(self, seeds_run: int) -> int:
        """The seed count after `seeds_run` (the cap at most)."""
        return next((n for n in self.looks() if n > seeds_run), self.seeds)


def state_of_log(mean: np.ndarray) -> np.ndarray:
    """State codes of seed-mean log10(V/V_H): 0 no adhesion, 1 rolling, 2 firm, -1 NaN."""
    mean = np.asarray(mean, np.float64)
    codes = np.where(mean > LOG_LEVELS[1], 0, np.where(mean > LOG_LEVELS[0], 1, 2))
    return np.where(np.isfinite(mean), codes, INVALID_CODE).astype(np.int8)


def point_statistics(logs: np.ndarray, design: Design) -> dict[str, np.ndarray]:
    """The statistics of each point's seeds.

    Arguments: `logs` (points, seeds) floored log10 V/V_H, NaN where not run or invalid;
    `design` the map's.
    Returns: a dict of (points,) arrays: valid seeds, seed mean and standard deviation, the
    half-width of the t interval at 1 − α/L (NaN for fewer than 2 valid seeds), `decided` and
    the state code."""
    from scipy.stats import t as student

    logs = np.asarray(logs, np.float64)
    valid = np.isfinite(logs)
    count = valid.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, np.where(valid, logs, 0.0).sum(axis=1) / count, np.nan)
        spread = np.sqrt(np.where(valid, (logs - mean[:, None]) ** 2, 0.0).sum(axis=1)
                         / (count - 1))
        quantile = student.ppf(1 - design.error_rate / (2 * len(design.looks())),
                               np.maximum(count - 1, 1))
        half = np.where(count >= 2, quantile * spread / np.sqrt(count), np.nan)
    lower, upper = mean - half, mean + half
    inside = np.ones(len(mean), bool)
    for level in LOG_LEVELS:
        inside &= (lower > level) | (upper <= level)
    return {"valid_seeds": count, "mean": mean, "sd": spread, "half_width": half,
            "decided": inside & (count >= 2), "state": state_of_log(mean)}


def _axis_starts(size, stride):
    return sorted(set(range(0, size, stride)) | {size - 1})


def _middle(low, high):
    return (low + high) // 2 if high - low >= 2 else None


def _y_split(cell):
    """The points that split `cell` along y at its middle row (None if one step high)."""
    i0, i1, j0, j1 = cell
    middle = _middle(j0, j1)
    return None if middle is None else sorted({(i0, middle), (i1, middle)})


def _x_split(cell):
    """The points that split `cell` along x at its middle column (None if one step wide)."""
    i0, i1, j0, j1 = cell
    middle = _middle(i0, i1)
    return None if middle is None else sorted({(middle, j0), (middle, j1)})


def _halves(cell, along_y):
    i0, i1, j0, j1 = cell
    if along_y:
        middle = _middle(j0, j1)
        return [(i0, i1, j0, middle), (i0, i1, middle, j1)]
    middle = _middle(i0, i1)
    return [(i0, middle, j0, j1), (middle, i1, j0, j1)]


def _start_cells(design):
    nx, ny = design.map_shape
    xs, ys = _axis_starts(nx, design.start_stride), _axis_starts(ny, design.start_stride)
    xs = xs if len(xs) > 1 else xs * 2
    ys = ys if len(ys) > 1 else ys * 2
    return [(a, b, c, d) for a, b in zip(xs[:-1], xs[1:], strict=True)
            for c, d in zip(ys[:-1], ys[1:], strict=True)]


def leaves(run: np.ndarray, design: Design) -> list[tuple[int, int, int, int]]:
    """The leaf cells (i0, i1, j0, j1) of one family's tree, given `run` (x, y) booleans: the
    start cells, each halved along y where its y-split points are run, else along x where its
    x-split points are run (module docstring)."""
    stack, found = _start_cells(design), []
    while stack:
        cell = stack.pop()
        for along_y, split in ((True, _y_split(cell)), (False, _x_split(cell))):
            if split is not None and all(run[p] for p in split):
                stack.extend(_halves(cell, along_y))
                break
        else:
            found.append(cell)
    return sorted(found)


def start_points(design: Design) -> np.ndarray:
    """Flat indices (C order) of the start points of every family."""
    nx, ny = design.map_shape
    marked = np.zeros((design.families, nx, ny), bool)
    xs, ys = _axis_starts(nx, design.start_stride), _axis_starts(ny, design.start_stride)
    marked[:, np.asarray(xs)[:, None], np.asarray(ys)[None, :]] = True
    return np.flatnonzero(design.flat(marked))


def _fill_rule(run, cells, positions):
    """For each lattice point of one family (x, y), four (run-point flat index, weight) pairs:
    the point itself if run, else the bilinear weights of the corners of the smallest leaf in
    `cells` that holds it. Returns (index (x·y, 4) int, weight (x·y, 4))."""
    nx, ny = run.shape
    px, py = positions
    index = np.zeros((nx, ny, 4), np.int64)
    weight = np.zeros((nx, ny, 4))
    for (i0, i1, j0, j1) in sorted(cells, key=lambda c: -(c[1] - c[0] + 1) * (c[3] - c[2] + 1)):
        i, j = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
        tx = (px[i] - px[i0]) / (px[i1] - px[i0]) if i1 > i0 else np.zeros(i.shape)
        ty = (py[j] - py[j0]) / (py[j1] - py[j0]) if j1 > j0 else np.zeros(j.shape)
        corners = [(i0, j0), (i1, j0), (i0, j1), (i1, j1)]
        shares = [(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty]
        for k, ((a, b), share) in enumerate(zip(corners, shares, strict=True)):
            index[i, j, k] = a * ny + b
            weight[i, j, k] = share
    flat = np.arange(nx * ny).reshape(nx, ny)
    index[run] = flat[run][:, None]
    weight[run] = [1.0, 0.0, 0.0, 0.0]
    return index.reshape(-1, 4), weight.reshape(-1, 4)


def lattice_field(values: np.ndarray, run: np.ndarray, design: Design) -> np.ndarray:
    """One family's field on its whole lattice (…, x, y) from `values` (…, x·y) known at the
    run points (`run`, (x, y)): run points as they are, the others interpolated in their leaf
    (`_fill_rule`); NaN where a corner with weight is NaN."""
    index, weight = _fill_rule(run, leaves(run, design), design.positions)
    values = np.asarray(values, np.float64)
    taken = values[..., index]
    filled = np.where(weight > 0, weight * np.where(weight > 0, taken, 0.0), 0.0).sum(-1)
    filled = np.where(np.any((weight > 0) & ~np.isfinite(taken), axis=-1), np.nan, filled)
    return filled.reshape(values.shape[:-1] + tuple(run.shape))


def _refinement(cell, run, settled, state, uncertain):
    """The points that refine leaf `cell` next, or none (module docstring, item 3).

    Only run points that are `settled` count. Mixed along y (a column holds two states, or an
    uncertain or invalid point): halve along y, or along x once one step high. Mixed along x
    only (each column one state, the columns not): halve along x."""
    i0, i1, j0, j1 = cell
    here = run[i0:i1 + 1, j0:j1 + 1] & settled[i0:i1 + 1, j0:j1 + 1]
    states = state[i0:i1 + 1, j0:j1 + 1]
    doubtful = bool(((uncertain[i0:i1 + 1, j0:j1 + 1] | (states == INVALID_CODE))
                     & here).any())
    columns = [set(states[k][here[k]].tolist()) for k in range(here.shape[0])]
    mixed_y = doubtful or any(len(c) > 1 for c in columns)
    along_x = mixed_y or len(set().union(*columns)) > 1
    if mixed_y and _y_split(cell) is not None:
        return _y_split(cell)
    if along_x and _x_split(cell) is not None:
        return _x_split(cell)
    return []


def _brackets(mean, run, design):
    """(x, y) booleans: the run points on either side of a crossing of a level along y
    between lattice neighbours that are both run."""
    field = lattice_field(mean.ravel(), run, design)
    marked = np.zeros(run.shape, bool)
    for level in LOG_LEVELS:
        above = field > level
        change = (above[:, :-1] != above[:, 1:]) & np.isfinite(field[:, :-1]) & np.isfinite(
            field[:, 1:]) & run[:, :-1] & run[:, 1:]
        marked[:, :-1] |= change
        marked[:, 1:] |= change
    return marked


def next_cells(design: Design, logs: np.ndarray, seeds_run: np.ndarray) -> np.ndarray:
    """The next round's cells (sorted flat cell numbers point · seeds + s), from `logs`
    (points, seeds: floored log10 V/V_H, NaN where not run or invalid) and `seeds_run`
    (points: the prefix of seeds each point has run). Empty when the map is done. Round 0
    (nothing run) gives the start points (module docstring)."""
    seeds_run = np.asarray(seeds_run, np.int64)
    target = seeds_run.copy()
    if not seeds_run.any():
        target[start_points(design)] = design.start_seeds
        return _cells(design, seeds_run, target)
    stats = point_statistics(logs, design)
    ran = seeds_run > 0
    undecided = ran & ~stats["decided"]
    below_cap = undecided & (seeds_run < design.seeds)
    target[below_cap] = [design.next_look(n) for n in seeds_run[below_cap]]
    settled = ran & ~below_cap
    views = [design.family_view(a) for a in (ran, settled, stats["state"],
                                               undecided & ~below_cap, stats["mean"])]
    wanted = design.family_view(target).copy()
    for family in range(design.families):
        run, settle, state, uncertain, mean = (v[family] for v in views)
        uncertain = uncertain if design.refine_uncertain else np.zeros_like(uncertain)
        for cell in leaves(run, design):
            for i, j in _refinement(cell, run, settle, state, uncertain):
                if not run[i, j]:
                    wanted[family, i, j] = max(wanted[family, i, j], design.start_seeds)
        wanted[family][_brackets(mean, run, design)] = design.seeds
    return _cells(design, seeds_run, design.flat(wanted))


def _cells(design, seeds_run, target):
    points = np.flatnonzero(target > seeds_run)
    return np.concatenate([point * design.seeds + np.arange(seeds_run[point], target[point])
                           for point in points]).astype(np.int64) if len(points) else \
        np.zeros(0, np.int64)


def resampled_means(design: Design, logs: np.ndarray, seeds_run: np.ndarray, resamples: int,
                    seed: int = 0) -> np.ndarray:
    """Seed means of `logs` (points, seeds) at every point, first as run (row 0), then in
    `resamples` bootstrap resamples (rows 1…), as (1 + resamples, points).

    Seeds are resampled jointly (common random numbers): each resample draws `seeds` uniforms
    u, and a point that ran n seeds takes its seeds ⌊u_k · n⌋ for k < n, its own bootstrap of n
    draws. Where every point ran the cap, that is `jaxad.analysis.boundary`'s resampling.
    Invalid (NaN) seeds are left out of a mean; NaN where none is left."""
    logs = np.asarray(logs, np.float64)
    seeds_run = np.asarray(seeds_run, np.int64)
    draws = np.random.default_rng(seed).random((resamples, design.seeds))
    means = np.full((resamples + 1, len(seeds_run)), np.nan)
    means[0] = point_statistics(logs, design)["mean"]
    for count in np.unique(seeds_run[seeds_run > 0]):
        rows = np.flatnonzero(seeds_run == count)
        picks = np.floor(draws[:, :count] * count).astype(np.int64)  # (R, count)
        chosen = logs[rows][:, picks]  # (rows, R, count)
        valid = np.isfinite(chosen)
        with np.errstate(invalid="ignore", divide="ignore"):
            means[1:, rows] = (np.where(valid, chosen, 0.0).sum(-1) / valid.sum(-1)).T
    return means


def boundary_along_y(design: Design, logs: np.ndarray, seeds_run: np.ndarray, level: float,
                     resamples: int = 400, seed: int = 0
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The first crossing of log10(`level`) along y per x value of every family, from a partly
    run lattice (`lattice_field`, `jaxad.analysis.crossings`), with a bootstrap band over seeds
    (`resampled_means`). Returns (estimate, lower, upper, crossed), each (families, x): axis
    positions of y (NaN where no crossing), the band at `jaxad.analysis.BAND_PERCENTILES` (NaN
    where under half of the resamples cross), and the fraction of resamples that cross."""
    from .analysis import BAND_PERCENTILES

    means = resampled_means(design, logs, seeds_run, resamples, seed)
    run = design.family_view(np.asarray(seeds_run) > 0)
    nx, ny = design.map_shape
    values = np.moveaxis(design.family_view(means.T), -1, 1).reshape(
        design.families, resamples + 1, nx * ny)
    found = np.stack([crossings(lattice_field(values[f], run[f], design),
                                design.positions[1], math.log10(level))
                      for f in range(design.families)], axis=1)  # (1 + R, families, x)
    estimate, resampled = found[0], found[1:]
    crossed = np.isfinite(resampled).mean(axis=0) if resamples else np.zeros(estimate.shape)
    band = np.full((2, *estimate.shape), np.nan)
    enough = crossed >= 0.5
    if enough.any():
        band[:, enough] = np.nanpercentile(resampled[:, enough], BAND_PERCENTILES, axis=0)
    return estimate, band[0], band[1], crossed


def replay(design: Design, logs: np.ndarray) -> tuple[np.ndarray, int]:
    """The seeds each point would run (points,) and the number of rounds, if the map were
    run on a lattice whose every cell's result is known: `logs` (points, seeds), the floored
    log10 V/V_H of a full grid of the same seeds. Since a cell's result depends only on its
    parameters and seed, this is what the adaptive sweep runs on that grid's lattice; it
    costs no simulation (`benchmarks/adaptive_replay.py`)."""
    logs = np.asarray(logs, np.float64)
    seeds_run = np.zeros(len(logs), np.int64)
    seed_index = np.arange(design.seeds)
    for rounds in itertools.count():
        known = np.where(seed_index < seeds_run[:, None], logs, np.nan)
        cells = next_cells(design, known, seeds_run)
        if not len(cells):
            return seeds_run, rounds
        np.maximum.at(seeds_run, cells // design.seeds, cells % design.seeds + 1)
