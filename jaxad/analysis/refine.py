"""Adaptive boundary mapping, the decisions: which cells of a sweep's lattice to run next,
given the results so far. Pure NumPy on arrays; `jaxad.sweep.rounds` runs the rounds into a
store, and `jaxad.analysis.partial_lattice` reads the boundaries of a partly run lattice.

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
3. **Column searches.** Per family and level, each x value's column looks for the row c
   after which the field is on the other side of the level (c = -1 or the last row: no
   crossing), in `columns` order: the start columns from their own points, then the middle
   column between two columns searched before it (its *parents*), coarse to fine. A start
   column bisects the first pair of its successive run points on two sides of the level
   (`_data_search`). Another column waits until both parents are resolved; where the field
   is monotone in x and y, its c lies in the *envelope* between theirs,
   [min(c_a, c_b), max(c_a, c_b)] (a parent without crossing counts as -1 or the last row,
   by the side it lies on), and it bisects only that (`_envelope_search`); an envelope one
   row high gives its bracket directly, and two parents that lie on one side without
   crossing give the column nothing to run. Where the parents bound nothing (opposite
   orientations, a gap) or the column's own points contradict the envelope, the column
   searches from its own points, running its end rows first. A column waits for the seeds
   of a run point whose t interval holds the level. A point a search adds runs the cap
   where the looks are `start_seeds` and the cap alone (the test could save at most half
   its seeds, and waiting would cost the search a round) or where it is on the bracket
   whichever side it lies (two rows left for c); else `start_seeds`. With
   `refine_uncertain`, both lattice neighbours along y of a point undecided at the cap run.
4. **Brackets at the cap.** Once c is one row, rows c and c + 1 run every seed (the cap);
   so do both points wherever the seed-mean field crosses a level between two lattice
   neighbours along y that are both run. A crossing is then the full grid's own: the same
   points, the same seeds.

It stops when a round would add no cell: the lattice is finite and every round adds a cell.
A round's searches start from scratch on the results so far, so a side that more seeds
turn, or a bracket that runs and disagrees with its envelope, redirects them.

What is assumed, and missed. Where the field of seed means (each point at the seeds it ran)
is monotone in x and y (more adhesion molecules, more adhesion), each column crosses a level
at most once and its crossing lies in its parents' envelope, so the searches find every
crossing the full grid finds, at the same lattice neighbours. Where it is not (a field that
turns back; seed noise larger than the field's change across an envelope), a crossing
outside the envelope, or in a column between two parents on one side, is missed, and a
column that crosses twice shows the first crossing its run points show, not necessarily
the grid's first (`tests/test_adaptive.py` shows both).
The field and boundaries of a partly run lattice, where points not run are interpolated,
are `jaxad.analysis.partial_lattice`'s.
"""

import dataclasses
import itertools
import math

import numpy as np
from numpy.typing import ArrayLike

from .states import FIRM_ADHESION_RATIO, INVALID_CODE, NO_ADHESION_RATIO

LEVELS = (FIRM_ADHESION_RATIO, NO_ADHESION_RATIO)
LOG_LEVELS = tuple(math.log10(level) for level in LEVELS)
RULES = 2
"""Version of the rules above, raised whenever they change what a round runs: an adaptive
store records the version that decided its rounds, and one decided by others is not resumed
(`jaxad.sweep.rounds`)."""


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
    """Whether an uncertain point (undecided at the cap) also has its two lattice neighbours
    along y run."""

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


def start_points(design: Design) -> np.ndarray:
    """Flat indices (C order) of the start points of every family."""
    nx, ny = design.map_shape
    marked = np.zeros((design.families, nx, ny), bool)
    xs, ys = _axis_starts(nx, design.start_stride), _axis_starts(ny, design.start_stride)
    marked[:, np.asarray(xs)[:, None], np.asarray(ys)[None, :]] = True
    return np.flatnonzero(design.flat(marked))


def columns(design: Design) -> list[tuple[int, tuple[int, int] | None]]:
    """The order in which the columns (x indices) of a map are searched, as (column,
    parents): the start columns with parents None, then the middle column of every pair of
    columns searched before it, (column, (left, right)), coarse to fine (module docstring)."""
    starts = _axis_starts(design.map_shape[0], design.start_stride)
    order = [(column, None) for column in starts]
    pairs = list(zip(starts[:-1], starts[1:], strict=True))
    while pairs:
        order += [(_middle(a, b), (a, b)) for a, b in pairs if _middle(a, b) is not None]
        pairs = [half for a, b in pairs if _middle(a, b) is not None
                 for half in ((a, _middle(a, b)), (_middle(a, b), b))]
    return order


def _split_row(low, high, gaps):
    """The row in [low, high] nearest their middle that is not a gap (an invalid run point),
    or None."""
    rows = [r for r in range(low, high + 1) if r not in gaps]
    middle = (low + high + 1) / 2
    return min(rows, key=lambda r: (abs(r - middle), r)) if rows else None


def _split_seeds(on_bracket, design):
    """Seeds of a point that a column search adds: the cap where it lies on the bracket
    whichever side it turns out on (two rows left for the crossing), or where the looks are
    `start_seeds` and the cap alone (the cap at most twice `start_seeds`: the test could save
    it no more seeds than waiting for its second look would cost the search a round); else
    `start_seeds`."""
    return design.seeds if on_bracket or len(design.looks()) <= 2 else design.start_seeds


def _data_search(known, gaps, ny, design):
    """One column's search from its own run points alone: (outcome, {row: seeds}). The first
    pair of successive known rows on two sides is bisected down to lattice neighbours, whose
    bracket runs at the cap; with none, the column's end rows run, and once both are known it
    has no crossing. Outcomes: ("cross", c, side of rows ≤ c), ("none", side), ("gap",)."""
    rows = sorted(known)
    for low, high in zip(rows[:-1], rows[1:], strict=True):
        if known[low] != known[high]:
            if high - low == 1:
                return ("cross", low, known[low]), {low: design.seeds, high: design.seeds}
            row = _split_row(low + 1, high - 1, gaps)
            return (("gap",), {}) if row is None else (None, {row: _split_seeds(
                high - low == 2, design)})
    ends = {r: _split_seeds(False, design) for r in (0, ny - 1)
            if r not in known and r not in gaps}
    if ends:
        return None, ends
    return (("none", known[rows[0]]) if rows else ("gap",)), {}


def _envelope(left, right, ny):
    """What two resolved columns say of a column between them, the field being monotone in x
    and y: ("none", side) when neither crosses and both lie on one side (so does the column);
    else (c_min, c_max, side) when their crossings bound its own, c being the last row on the
    side `side` of the low rows (-1 and ny - 1: no crossing); None when they bound nothing (a
    gap, opposite orientations, opposite sides without a crossing)."""
    if "gap" in (left[0], right[0]):
        return None
    crossing = [o for o in (left, right) if o[0] == "cross"]
    if not crossing:
        return ("none", left[1]) if left[1] == right[1] else None
    side = crossing[0][2]
    if any(o[2] != side for o in crossing):
        return None
    rows = [o[1] if o[0] == "cross" else (ny - 1 if o[1] == side else -1) for o in (left, right)]
    return min(rows), max(rows), side


def _envelope_search(known, gaps, ny, design, envelope):
    """One column's search inside `envelope` (`_envelope`), with its own run points:
    (outcome, {row: seeds}), or None where they contradict it (then `_data_search`). The
    crossing row c is bisected inside the envelope; once one row is left its two lattice
    neighbours run at the cap (directly, where the envelope is one step high)."""
    if envelope[0] == "none":
        return (envelope, {}) if all(a == envelope[1] for a in known.values()) else None
    low, high, side = envelope
    low = max([low] + [r for r, a in known.items() if a == side])
    high = min([high] + [r - 1 for r, a in known.items() if a != side])
    if low > high:
        return None
    if low < high:
        row = _split_row(low + 1, high, gaps)
        return None if row is None else (None, {row: _split_seeds(
            high - low == 1 and 0 <= low < ny - 2, design)})
    if low < 0 or low >= ny - 1:
        return ("none", side if low >= ny - 1 else not side), {}
    return ("cross", low, side), {low: design.seeds, low + 1: design.seeds}


def _searches(design, run, settled, mean, half):
    """(x, y) seeds that one family's column searches want (0: none), for both levels: each
    column in `columns` order, a start column from its own points (`_data_search`), another
    inside the envelope of its two parents once both are resolved (`_envelope_search`). A
    column waits for the seeds of a run point that is neither `settled` nor on one side of
    the level (its t interval, `half` its half-width, holding the level)."""
    nx, ny = run.shape
    wanted = np.zeros((nx, ny), np.int64)
    for level in LOG_LEVELS:
        with np.errstate(invalid="ignore"):
            sided = (mean - half > level) | (mean + half <= level)
        waiting = (run & ~settled & ~sided).any(axis=1)
        outcomes = {}
        for column, parents in columns(design):
            resolved = parents is None or all(outcomes[p] is not None for p in parents)
            if waiting[column] or not resolved:
                outcomes[column] = None
                continue
            here = run[column] & np.isfinite(mean[column])
            known = {int(r): bool(mean[column, r] > level) for r in np.flatnonzero(here)}
            gaps = set(np.flatnonzero(run[column] & ~here).tolist())
            envelope = None if parents is None else _envelope(
                outcomes[parents[0]], outcomes[parents[1]], ny)
            found = None if envelope is None else _envelope_search(known, gaps, ny, design,
                                                                    envelope)
            outcomes[column], rows = found or _data_search(known, gaps, ny, design)
            for row, seeds in rows.items():
                wanted[column, row] = max(wanted[column, row], seeds)
    return wanted


def _brackets(mean, run):
    """(x, y) booleans: the run points on either side of a crossing of a level along y
    between lattice neighbours that are both run."""
    field = np.where(run, mean, np.nan)
    marked = np.zeros(run.shape, bool)
    for level in LOG_LEVELS:
        above = field > level
        change = (above[:, :-1] != above[:, 1:]) & np.isfinite(field[:, :-1]) & np.isfinite(
            field[:, 1:])
        marked[:, :-1] |= change
        marked[:, 1:] |= change
    return marked


def _neighbours(marked):
    """(x, y) booleans: the lattice neighbours along y of the `marked` points."""
    near = np.zeros_like(marked)
    near[:, 1:] |= marked[:, :-1]
    near[:, :-1] |= marked[:, 1:]
    return near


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
    views = [design.family_view(a) for a in (ran, settled, undecided & ~below_cap,
                                               stats["mean"], stats["half_width"])]
    wanted = design.family_view(target).copy()
    for family in range(design.families):
        run, settle, uncertain, mean, half = (v[family] for v in views)
        searched = _searches(design, run, settle, mean, half)
        if design.refine_uncertain:
            searched[_neighbours(uncertain) & ~run] = _split_seeds(False, design)
        wanted[family] = np.maximum(wanted[family], searched)
        wanted[family][_brackets(mean, run)] = design.seeds
    return _cells(design, seeds_run, design.flat(wanted))


def _cells(design, seeds_run, target):
    points = np.flatnonzero(target > seeds_run)
    return np.concatenate([point * design.seeds + np.arange(seeds_run[point], target[point])
                           for point in points]).astype(np.int64) if len(points) else \
        np.zeros(0, np.int64)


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
