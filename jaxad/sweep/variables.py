"""The per-cell variables of a chunk's netCDF file: a `SimulationResult` as an
`xarray.Dataset` over `cell` (netCDF3 types: no bool, no int64), with units and long names.
"""

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import xarray as xr

    from ..simulate import SimulationResult


def chunk_dataset(result: "SimulationResult", cells: np.ndarray) -> "xr.Dataset":
    """A chunk's result as a dataset over `cell`.

    Arguments: `result` the chunk's `SimulationResult`; `cells` the grid's cell numbers of its
    first `len(cells)` rows (the padding after them is dropped).
    Returns: the dataset, with units and long names in each variable's attrs."""
    import xarray as xr

    rows = slice(0, len(cells))
    variables = {}
    for name, (values, attrs) in _cell_variables(result).items():
        values = np.asarray(values)[rows]
        dims = ("cell", "velocity_ratio_bin") if values.ndim == 2 else ("cell",)
        variables[name] = (dims, values, attrs)
    for name, values in (result.trajectory or {}).items():
        if name != "time_s":
            variables[f"trajectory_{name}"] = (
                ("cell", "time_s"), np.asarray(values)[rows],
                {"units": "µm" if name.endswith("_um") else "1",
                 "long_name": _TRAJECTORY_NAMES.get(name, name.replace("_", " "))})
    edges = result.histogram_edges
    coords = {"cell": ("cell", cells.astype(np.int32)),
              "velocity_ratio_bin": ("velocity_ratio_bin", 0.5 * (edges[1:] + edges[:-1]),
                                     {"units": "1", "long_name": "window velocity / V_H "
                                      "(bin centre)", "bin_width": float(edges[1] - edges[0])})}
    if result.trajectory:
        coords["time_s"] = ("time_s", result.trajectory["time_s"],
                            {"units": "s", "long_name": "time"})
    return xr.Dataset(variables, coords=coords)


_TRAJECTORY_NAMES = {"distance_um": "distance travelled", "tip_gap_um": "tip separation"}


def _cell_variables(result):
    """name → (per-cell values, attrs) written for every cell (netCDF3 types: no bool, no
    int64)."""
    int32 = lambda x: np.asarray(x).astype(np.int32)  # noqa: E731
    variables = {
        "mean_velocity_um_per_s": (result.mean_velocity_um_per_s,
                                   {"units": "µm/s", "long_name": "mean velocity V"}),
        "hydrodynamic_velocity_um_per_s": (
            result.hydrodynamic_velocity_um_per_s,
            {"units": "µm/s", "long_name": "free hydrodynamic velocity V_H"}),
        "velocity_ratio": (result.velocity_ratio, {"units": "1", "long_name": "V / V_H"}),
        "paused_fraction": (result.paused_fraction,
                            {"units": "1", "long_name": "fraction of time paused"}),
        "pause_windows": (int32(result.windows), {"units": "1",
                                                 "long_name": "pause windows counted"}),
        "pauses": (int32(result.pauses), {"units": "1",
                                          "long_name": "runs of consecutive paused windows"}),
        "velocity_histogram": (int32(result.velocity_histogram),
                               {"units": "1", "long_name": "pause windows per velocity bin"}),
        "overflow": (result.overflow.astype(np.int8),
                     {"units": "1", "long_name": "unresolved bond-capacity overflow",
                      "flag_values": np.array([0, 1], np.int8), "flag_meanings": "no yes"}),
        "flags": (int32(result.flags), {"units": "1",
                                        "long_name": "error bitmask (jaxad.step FLAG_*)"}),
        "capacity_growths": (int32(result.capacity_growths), {
            "units": "1", "long_name": "growths of the sizes this cell triggered"}),
        "capacity": (int32(result.capacity), {
            "units": "1", "long_name": "bond slots of the species with the most"}),
    }
    for name in result.mean_bonds:
        variables[f"mean_bonds_{name}"] = (result.mean_bonds[name],
                                           {"units": "1", "long_name": f"mean {name} bonds"})
        variables[f"max_bonds_{name}"] = (int32(result.max_bonds[name]),
                                          {"units": "1", "long_name": f"most {name} bonds"})
        variables[f"formations_{name}"] = (int32(result.formations[name]),
                                           {"units": "1", "long_name": f"{name} formations"})
        variables[f"mean_bond_lifetime_s_{name}"] = (
            result.mean_lifetime_s[name], {"units": "s",
                                           "long_name": f"mean {name} bond lifetime"})
    return variables
