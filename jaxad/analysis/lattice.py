"""An adaptive sweep's dataset (`jaxad.adaptive`): its states and point statistics over the
seeds that ran (`label`), its boundaries on the partly run lattice (`boundary`), the dataset
that the rules would give on a full grid's cells (`replayed`), and its boundaries against the
full grid's (`compare`). The decisions themselves are `jaxad.analysis.refine`'s; `OPTIONS`
declares the `[sweep.adaptive]` options (read by `jaxad.sweep.adaptive_options`).
"""

from typing import TYPE_CHECKING

import numpy as np

from ..parameters import Key
from . import partial_lattice, refine
from .grid import boundary_dataset, grid_boundary, label_grid
from .states import STATES, axis_positions, log_velocity_ratio, state_attrs

if TYPE_CHECKING:  # xarray is imported where it is used
    import xarray as xr

OPTIONS = {
    "x": Key("", doc="scene key of the map's x axis (default: the second-to-last axis)"),
    "y": Key("", doc="scene key of the axis the boundaries cross (default: the last axis)"),
    "start_stride": Key(8, low=1, high=1 << 20, doc="lattice steps between start points"),
    "start_seeds": Key(3, low=2, high=1 << 20,
                       doc="seeds of a new point (at most sweep.seeds; default min(3, seeds))"),
    "error_rate": Key(0.05, low=0.0, high=0.5, low_open=True,
                      doc="chance that a decided point is in the wrong state"),
    "refine_uncertain": Key(False, choices=(False, True),
                            doc="whether a point undecided at the cap also has its two lattice "
                                "neighbours along y run"),
}


def _data_design(data, dims):
    """The `jaxad.analysis.refine.Design` of an adaptive dataset over `dims` (its point
    dimensions, in order), from its attrs and coordinates."""
    y, x = data.attrs["adaptive_y"], data.attrs["adaptive_x"] or None
    map_dims = (y,) if x is None else (x, y)
    missing = [d for d in map_dims if d not in dims]
    if missing:
        raise ValueError(f"an adaptive map over {' × '.join(map_dims)} needs those dimensions; "
                         f"{', '.join(missing)} was selected away")
    order = tuple(i for i, d in enumerate(dims) if d not in map_dims) + tuple(
        dims.index(d) for d in map_dims)
    positions = tuple(axis_positions(data[d].values, data[d].attrs.get("spacing") == "log")
                      for d in map_dims)
    if x is None:
        positions = (np.zeros(1),) + positions
    return refine.Design(shape=tuple(data.sizes[d] for d in dims), positions=positions,
                         seeds=data.sizes["seed"], order=order,
                         start_stride=int(data.attrs["adaptive_start_stride"]),
                         start_seeds=int(data.attrs["adaptive_start_seeds"]),
                         error_rate=float(data.attrs["adaptive_error_rate"]),
                         refine_uncertain=bool(data.attrs["adaptive_refine_uncertain"]))


def _run_logs(data, dims):
    """(floored log10 V/V_H as (points, seeds) with NaN where not run, seeds run per point)."""
    logs = log_velocity_ratio(data).where(data["ran"] == 1).transpose(*dims, "seed").values
    return (logs.reshape(-1, data.sizes["seed"]),
            data["seeds_run"].transpose(*dims).values.ravel().astype(np.int64))


def label(data: "xr.Dataset") -> "xr.Dataset":
    """`jaxad.analysis.label_states` of an adaptive dataset: the grid's labels over the seeds
    that ran, and per point `seeds_run`, `decided` and `uncertain` (int8: the t interval of
    `jaxad.analysis.refine.point_statistics` inside one state; undecided at the cap),
    `log_velocity_ratio_ci_lower`/`_upper` (that interval), `log_velocity_ratio_field` (the
    seed mean where run, interpolated elsewhere: `jaxad.analysis.partial_lattice.lattice_field`),
    `interpolated` (int8: not run) and `point_state`, the state of that field."""
    labelled = label_grid(data)
    dims = [d for d in data["velocity_ratio"].dims if d != "seed"]
    layout = _data_design(data, dims)
    logs, seeds_run = _run_logs(data, dims)
    stats = refine.point_statistics(logs, layout)
    run = seeds_run > 0
    field = layout.family_view(np.where(run, stats["mean"], np.nan))
    runs = layout.family_view(run)
    filled = np.stack([partial_lattice.lattice_field(field[f].ravel(), runs[f], layout)
                       for f in range(layout.families)])
    shape = tuple(data.sizes[d] for d in dims)
    as_grid = lambda flat: layout.flat(flat).reshape(shape)  # noqa: E731
    codes = labelled["state"].where(data["ran"] == 1)
    counts = np.stack([(codes == k).sum("seed").values for k in range(len(STATES))], axis=-1)
    labelled["state_fraction"].values = counts / np.maximum(seeds_run.reshape(shape), 1)[..., None]
    ratio = "log10(V / V_H)"
    decided = stats["decided"] & run
    half = stats["half_width"]
    extra = {
        "decided": (decided, "int8", f"state decided (t interval at 1 - {layout.error_rate:g}"
                    f" / {len(layout.looks())} inside one state)"),
        "uncertain": (run & ~decided & (seeds_run >= layout.seeds), "int8",
                      "state undecided at the seed cap"),
        "log_velocity_ratio_ci_lower": (stats["mean"] - half, "float64",
                                        f"{ratio}, lower end of the t interval"),
        "log_velocity_ratio_ci_upper": (stats["mean"] + half, "float64",
                                        f"{ratio}, upper end of the t interval"),
        "interpolated": (~run, "int8", "not run: state and field interpolated in its cell"),
    }
    for name, (values, kind, long_name) in extra.items():
        labelled[name] = (dims, np.asarray(values).reshape(shape).astype(kind),
                          {"units": "1", "long_name": long_name})
    labelled["log_velocity_ratio_field"] = (dims, as_grid(filled), {
        "units": "1", "long_name": f"{ratio}: seed mean where run, interpolated elsewhere"})
    labelled["point_state"] = (dims, refine.state_of_log(as_grid(filled)),
                               state_attrs("state of the geometric-mean V / V_H over seeds "
                                            "(interpolated where not run)"))
    return labelled


def boundary(dataset: "xr.Dataset", level: float, x: str, y: str, resamples: int = 400,
             seed: int = 0) -> "xr.Dataset":
    """`jaxad.analysis.boundary` of an adaptive dataset with exactly the dimensions `x`, `y`,
    `seed` (one family selected): the first crossing of log10(`level`) along `y` per `x`
    value on the lattice (`jaxad.analysis.partial_lattice.boundary_along_y`), with its 68%
    band over seeds.
    `x` and `y` must be the map's axes (attrs `adaptive_x`, `adaptive_y`)."""
    if (x, y) != (dataset.attrs["adaptive_x"], dataset.attrs["adaptive_y"]):
        raise ValueError(f"this adaptive map finds boundaries along {dataset.attrs['adaptive_y']}"
                         f" per {dataset.attrs['adaptive_x']} value, not along {y} per {x}")
    layout = _data_design(dataset, [x, y])
    logs, seeds_run = _run_logs(dataset, [x, y])
    estimate, lower, upper, crossed = partial_lattice.boundary_along_y(
        layout, logs, seeds_run, level, resamples, seed)
    return boundary_dataset(dataset, level, x, y, estimate[0], (lower[0], upper[0]), crossed[0])


def replayed(full: "xr.Dataset", x: str, y: str, **chosen: object) -> "xr.Dataset":
    """The adaptive dataset that a sweep over the lattice of the full grid `full` (a
    `jaxad.sweep.assemble` dataset) would give, from the grid's own cells (a cell's result
    depends only on its parameters and seed): `jaxad.analysis.refine.replay` with the options
    `chosen` (`OPTIONS`' names but x and y), the cells it would not run set to NaN. It runs
    nothing."""
    dims = [d for d in full["velocity_ratio"].dims if d != "seed"]
    seeds = full.sizes["seed"]
    values = {**{name: key.default for name, key in OPTIONS.items()},
              "start_seeds": min(3, seeds), **chosen}
    data = full.copy()
    data.attrs.update(sweep_mode="adaptive", adaptive_x=x, adaptive_y=y,
                      **{f"adaptive_{k}": (int(v) if isinstance(v, bool) else v)
                         for k, v in values.items() if k not in ("x", "y")})
    shape = tuple(full.sizes[d] for d in dims)
    data["ran"] = ((*dims, "seed"), np.ones((*shape, seeds), np.int8))
    data["seeds_run"] = (dims, np.full(shape, seeds, np.int32))
    layout = _data_design(data, dims)
    seeds_run, rounds = refine.replay(layout, _run_logs(data, dims)[0])
    ran = (np.arange(seeds) < seeds_run[:, None]).reshape(*shape, seeds)
    data["ran"] = ((*dims, "seed"), ran.astype(np.int8))
    data["seeds_run"] = (dims, seeds_run.reshape(shape).astype(np.int32))
    for name, variable in full.data_vars.items():
        if set((*dims, "seed")) <= set(variable.dims):
            data[name] = variable.where(data["ran"] == 1)
    data.attrs.update(rounds=rounds, complete=1, cells_run=int(ran.sum()),
                      adaptive_rules=refine.RULES,
                      grid_cell_seconds=ran.size * full.attrs["duration_s"],
                      simulated_cell_seconds=int(ran.sum()) * full.attrs["duration_s"])
    return data


def compare(data: "xr.Dataset", full: "xr.Dataset", x: str, y: str,
            levels: tuple[float, ...] = (0.02, 0.5)) -> list[dict]:
    """An adaptive dataset's boundaries against the full grid `full` of the same lattice and
    seeds, every family (the dimensions other than `x`, `y` and the per-cell ones) and `x`
    value: a list of dicts with the family's coordinates, `level`, `x`, the grid's crossing
    `grid` and band (`grid_lower`, `grid_upper`), the `adaptive` crossing and `agrees`: both
    find none, or the adaptive one lies in the grid's 68% band (where the band is undefined,
    under half of the resamples crossing, it equals the grid's crossing)."""
    if full.attrs.get("sweep_mode") == "adaptive":
        raise ValueError("compare needs the full grid as `full`, not an adaptive dataset")
    families = [d for d in data["velocity_ratio"].dims if d not in (x, y, "seed")]
    sizes = [data.sizes[f] for f in families]
    rows = []
    for number in range(int(np.prod(sizes))):
        where = dict(zip(families, (int(i) for i in np.unravel_index(number, sizes)),
                         strict=True))
        member, reference = (d.isel(where) for d in (data, full))
        family = {f: float(member[f]) for f in families}
        for level in levels:
            found = boundary(member, level, x, y)
            expected = grid_boundary(reference, level, x, y)
            for index, value in enumerate(data[x].values):
                rows.append({**family, "level": level, "x": float(value),
                             **_agreement(found, expected, index)})
    return rows


def _agreement(found, expected, index):
    number = lambda d, name: float(d[name][index])  # noqa: E731
    grid_value, adaptive_value = number(expected, "value"), number(found, "value")
    lower, upper = number(expected, "lower"), number(expected, "upper")
    if not np.isfinite(grid_value) or not np.isfinite(adaptive_value):
        agrees = not np.isfinite(grid_value) and not np.isfinite(adaptive_value)
    elif np.isfinite(lower):
        agrees = lower * (1 - 1e-12) <= adaptive_value <= upper * (1 + 1e-12)
    else:
        agrees = bool(np.isclose(adaptive_value, grid_value, rtol=1e-9))
    finite = lambda v: v if np.isfinite(v) else None  # noqa: E731
    return {"grid": finite(grid_value), "grid_lower": finite(lower),
            "grid_upper": finite(upper), "adaptive": finite(adaptive_value),
            "adaptive_lower": finite(number(found, "lower")),
            "adaptive_upper": finite(number(found, "upper")), "agrees": bool(agrees)}
