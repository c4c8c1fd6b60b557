"""The field and boundaries of a partly run lattice (an adaptive sweep's, decided by
`jaxad.analysis.refine`): the points not run interpolated from those that ran, the seed means
resampled jointly over seeds, and each family's first crossing of a level along y with its
bootstrap band. Pure NumPy on arrays; `jaxad.analysis.lattice` applies it to an adaptive
sweep's dataset.

A point not run is interpolated (`lattice_field`): linearly in y between the run points of
its column either side (the nearest beyond the last), or, in a column with none, linearly
in x between the nearest columns with some; between two run points on one side of a level
it never crosses it.
"""

import math

import numpy as np

from .refine import Design, point_statistics
from .states import BAND_PERCENTILES, crossings


def _fill_rule(run, positions):
    """For each lattice point of one family (x, y), four (run-point flat index, weight) pairs:
    the point itself if run; else, in a column with run points, linear in y between the run
    points either side of it (the nearest one beyond the last); in a column without, linear in
    x between the nearest columns with run points, each filled so. Returns (index (x·y, 4)
    int, weight (x·y, 4))."""
    nx, ny = run.shape
    px, py = positions
    column_index = np.zeros((nx, ny, 2), np.int64)
    column_weight = np.zeros((nx, ny, 2))
    filled = [i for i in range(nx) if run[i].any()]
    for i in filled:
        rows = np.flatnonzero(run[i])
        after = np.searchsorted(rows, np.arange(ny))  # the first run row at or above each row
        exact = rows[np.minimum(after, len(rows) - 1)] == np.arange(ny)
        a = rows[np.where(exact, after, np.clip(after - 1, 0, len(rows) - 1))]
        b = rows[np.where(exact, after, np.minimum(after, len(rows) - 1))]
        share = np.where(b > a, (py - py[a]) / np.where(b > a, py[b] - py[a], 1.0), 0.0)
        column_index[i] = np.stack([i * ny + a, i * ny + b], axis=-1)
        column_weight[i] = np.stack([1 - share, share], axis=-1)
    index = np.zeros((nx, ny, 4), np.int64)
    weight = np.zeros((nx, ny, 4))
    for i in range(nx):
        left = max((c for c in filled if c <= i), default=None)
        right = min((c for c in filled if c >= i), default=None)
        left, right = (right, right) if left is None else (left, left if right is None
                                                           else right)
        if left is None:
            continue
        share = (px[i] - px[left]) / (px[right] - px[left]) if right != left else 0.0
        index[i] = np.concatenate([column_index[left], column_index[right]], axis=-1)
        weight[i] = np.concatenate([(1 - share) * column_weight[left],
                                    share * column_weight[right]], axis=-1)
    return index.reshape(-1, 4), weight.reshape(-1, 4)


def lattice_field(values: np.ndarray, run: np.ndarray, design: Design) -> np.ndarray:
    """One family's field on its whole lattice (…, x, y) from `values` (…, x·y) known at the
    run points (`run`, (x, y)): run points as they are, the others interpolated
    (`_fill_rule`); NaN where a point with weight is NaN, or where the family ran nothing."""
    index, weight = _fill_rule(run, design.positions)
    values = np.asarray(values, np.float64)
    taken = values[..., index]
    filled = np.where(weight > 0, weight * np.where(weight > 0, taken, 0.0), 0.0).sum(-1)
    filled = np.where(np.any((weight > 0) & ~np.isfinite(taken), axis=-1)
                      | ~np.any(weight > 0, axis=-1), np.nan, filled)
    return filled.reshape(values.shape[:-1] + tuple(run.shape))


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
