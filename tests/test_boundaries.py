"""Sweep analysis on synthetic datasets whose answers are known in closed form: state labels and
seed statistics, boundaries as level sets on log grids (with a 0 at the edge), bootstrap bands,
velocity distributions; and the figures drawn from them."""

import numpy as np
import pytest
import xarray as xr

from jaxad import analysis, plot

X, Y = "selectin_wall_density_per_um2", "integrin_wall_density_per_um2"


def synthetic(ratio_of, seeds=4, noise=0.0, y_values=(0, 1, 3, 5, 10, 20, 60, 100)):
    """A sweep-like dataset over (X, Y, seed) with V/V_H = ratio_of(x, y) × lognormal noise."""
    x_values = np.array([1.0, 10.0, 100.0])
    y_values = np.asarray(y_values, float)
    rng = np.random.default_rng(1)
    ratio = ratio_of(x_values[:, None, None], y_values[None, :, None]) * np.exp(
        noise * rng.standard_normal((len(x_values), len(y_values), seeds)))
    bins = np.linspace(0, 1.25, 51)
    histogram = np.zeros(ratio.shape + (50,), np.int32)
    histogram[..., 10] = 3
    data = xr.Dataset(
        {"velocity_ratio": ((X, Y, "seed"), ratio),
         "paused_fraction": ((X, Y, "seed"), np.clip(1 - ratio, 0, 1)),
         "velocity_histogram": ((X, Y, "seed", "velocity_ratio_bin"), histogram)},
        coords={X: (X, x_values, {"spacing": "log", "units": "1/µm²",
                                  "scene_key": "species.selectin.wall_density_per_um2"}),
                Y: (Y, y_values, {"spacing": "log", "units": "1/µm²",
                                  "scene_key": "species.integrin.wall_density_per_um2"}),
                "seed": np.arange(seeds),
                "velocity_ratio_bin": ("velocity_ratio_bin", 0.5 * (bins[1:] + bins[:-1]),
                                       {"bin_width": bins[1] - bins[0]})})
    return analysis.label_states(data)


def test_boundary_of_a_power_law_is_exact_on_the_log_grid():
    # V/V_H = 1/y: log10(V/V_H) is linear in log10(y), so the crossing of 0.02 is y = 50 and
    # of 0.5 is y = 2, wherever they fall between grid points
    data = synthetic(lambda x, y: np.minimum(1.0, 1.0 / np.maximum(y, 1e-9)) + 0 * x)
    firm = analysis.boundary(data, analysis.FIRM_ADHESION_RATIO, X, Y)
    np.testing.assert_allclose(firm["value"], 50.0, rtol=1e-9)
    np.testing.assert_allclose(firm["lower"], 50.0, rtol=1e-9)  # no noise: no band
    assert np.all(firm["crossing_fraction"] == 1.0)
    shifted = synthetic(lambda x, y: np.minimum(1.0, 0.7 / np.maximum(y, 1e-9)) + 0 * x)
    np.testing.assert_allclose(analysis.boundary(shifted, 0.02, X, Y)["value"], 35.0,
                               rtol=1e-9)
    np.testing.assert_allclose(analysis.boundary(shifted, 0.5, X, Y)["value"], 1.4, rtol=1e-9)


def test_zero_sits_one_grid_step_left_of_the_smallest_value():
    positions = analysis.axis_positions(np.array([0, 1, 10, 100.0]), log=True)
    np.testing.assert_allclose(positions, [-1, 0, 1, 2])
    np.testing.assert_allclose(analysis.axis_positions(np.array([0, 2.0]), log=False), [0, 2])
    # a crossing between 0 and the first value is placed between them in position
    data = synthetic(lambda x, y: np.where(y > 0, 0.01, 1.0) + 0 * x)
    found = analysis.boundary(data, 0.1, X, Y)
    position = analysis.axis_positions(data[Y].values, True)
    assert np.all((found["position"] > position[0]) & (found["position"] < position[1]))


def test_no_crossing_is_nan_and_bands_cover_the_estimate():
    data = synthetic(lambda x, y: 0.9 + 0 * x * y)
    assert np.all(np.isnan(analysis.boundary(data, 0.02, X, Y)["value"]))
    noisy = synthetic(lambda x, y: np.minimum(1.0, 1.0 / np.maximum(y, 1e-9)) + 0 * x,
                      seeds=8, noise=0.3)
    found = analysis.boundary(noisy, 0.02, X, Y)
    assert np.all(found["lower"] <= found["upper"])
    assert np.all((found["lower"] < 50) & (found["upper"] > 50)), "band covers the truth"
    assert np.all(found["upper"] / found["lower"] < 3), "8 seeds of 30% noise: a narrow band"


def test_states_and_seed_statistics():
    data = synthetic(lambda x, y: np.minimum(1.0, 1.0 / np.maximum(y, 1e-9)) + 0 * x)
    codes = data["point_state"].isel({X: 0}).values
    expected = analysis.state_codes(np.minimum(1, 1 / np.maximum(data[Y].values, 1e-9)))
    np.testing.assert_array_equal(codes, expected)
    assert list(expected) == [0, 0, 1, 1, 1, 1, 2, 2]
    assert data["state"].attrs["flag_meanings"] == "invalid no_adhesion rolling firm_adhesion"
    assert list(data["state"].attrs["flag_values"]) == [analysis.INVALID_CODE, 0, 1, 2]
    np.testing.assert_allclose(data["state_fraction"].sum("state_code"), 1.0)
    band = analysis.seed_band(data["paused_fraction"])
    assert np.all((band["lower"] <= band["mean"] + 1e-12) & (band["mean"] <= band["upper"]
                                                             + 1e-12))
    density = analysis.velocity_distribution(data)
    width = data["velocity_ratio_bin"].attrs["bin_width"]
    np.testing.assert_allclose((density * width).sum("velocity_ratio_bin"), 1.0)


def with_invalid_cells(data, cells):
    """`data` relabelled with V/V_H and the pause fraction NaN (an invalid cell, as
    `jaxad.sweep.assemble` gives a flagged one) at the (x, y, seed) index triples `cells`."""
    raw = data[["velocity_ratio", "paused_fraction", "velocity_histogram"]].copy(deep=True)
    for name in ("velocity_ratio", "paused_fraction"):
        for cell in cells:
            raw[name].values[cell] = np.nan
    return analysis.label_states(raw)


def test_invalid_cells_belong_to_no_state_and_are_left_out_of_seed_statistics():
    """An invalid cell (NaN V/V_H) is coded `INVALID_CODE`, not firm adhesion (NaN compares
    false with both thresholds), and every seed statistic is that of the valid seeds."""
    power_law = lambda x, y: np.minimum(1.0, 1.0 / np.maximum(y, 1e-9)) + 0 * x  # noqa: E731
    data = synthetic(power_law, noise=0.3)
    # at y index 1 (y = 1, V/V_H ≈ 1: no adhesion) seed 0 is invalid; at y index 2 all are
    flawed = with_invalid_cells(data, [(0, 1, 0)] + [(0, 2, seed) for seed in range(4)])
    assert flawed["state"].values[0, 1, 0] == analysis.INVALID_CODE
    assert np.all(flawed["state"].values[0, 2] == analysis.INVALID_CODE)
    assert flawed["point_state"].values[0, 2] == analysis.INVALID_CODE
    fractions = flawed["state_fraction"].sum("state_code").values
    np.testing.assert_allclose(fractions[0, 1:3], [0.75, 0.0])  # of all seeds: 1 less invalid
    # the counts: the five flawed cells move from their old states to invalid, nothing else
    before, after = (analysis.state_counts(d["state"].values) for d in (data, flawed))
    lost = analysis.state_counts([data["state"].values[0, 1, 0], *data["state"].values[0, 2]])
    assert after == {name: before[name] - lost[name] for name in analysis.STATES} | {
        analysis.INVALID: 5}
    valid = analysis.label_states(data[["velocity_ratio", "paused_fraction",
                                        "velocity_histogram"]].isel(seed=slice(1, None)))
    for name in ("log_velocity_ratio_mean", "velocity_ratio_mean", "paused_fraction_mean",
                 "velocity_ratio_standard_error"):
        np.testing.assert_allclose(flawed[name].values[0, 1], valid[name].values[0, 1],
                                   rtol=1e-12, err_msg=name)
        assert np.isnan(flawed[name].values[0, 2]), name
    assert flawed["point_state"].values[0, 1] == valid["point_state"].values[0, 1]
    band = analysis.seed_band(flawed["paused_fraction"])
    np.testing.assert_allclose(band["mean"].values[0, 1],
                               valid["paused_fraction"].values[0, 1].mean(), rtol=1e-12)
    assert np.isfinite(band["lower"].values[0, 1]) and np.isnan(band["mean"].values[0, 2])


def test_a_point_with_no_valid_seed_is_a_gap_not_a_crossing():
    """V/V_H = 1/y crosses 0.5 between y = 1 and 3. With every seed at y = 3 invalid that
    crossing cannot be placed (the field's side at y = 3 is unknown), so at that x there is
    none, and the other x values are unchanged. The crossing of 0.02, between y = 20 and 60, is
    still found: before, the NaN point counted as below every level, so the first "crossing"
    was the one next to it, and NaN, at every level. The map draws the gap."""
    power_law = lambda x, y: np.minimum(1.0, 1.0 / np.maximum(y, 1e-9)) + 0 * x  # noqa: E731
    data = synthetic(power_law)
    flawed = with_invalid_cells(data, [(0, 2, seed) for seed in range(4)])
    found = analysis.boundary(flawed, analysis.NO_ADHESION_RATIO, X, Y)
    assert np.isnan(found["value"].values[0])
    np.testing.assert_allclose(found["value"].values[1:], 2.0, rtol=1e-9)
    # a crossing that needs no invalid point is still found: 0.02 lies between y = 20 and 60
    np.testing.assert_allclose(analysis.boundary(flawed, 0.02, X, Y)["value"], 50.0, rtol=1e-9)
    ax = plot.state_map(flawed, X, Y)
    assert "no valid run (flagged or not run)" in [t.get_text()
                                                    for t in ax.get_legend().get_texts()]


@pytest.mark.parametrize("draw", ["map", "overlay"])
def test_figures_are_drawn(draw, tmp_path, saved_figures):
    """The saved figure shows the dataset: the map's cells are its point states (y by x), an
    overlay's curves are its boundaries at the axes' log positions."""
    data = synthetic(lambda x, y: np.minimum(1.0, 3.0 / (1 + y * np.sqrt(x))), noise=0.2)
    if draw == "map":
        ax = plot.state_map(data, X, Y, title="Adhesive states")
    else:
        ax = plot.overlay_boundaries([("a", data), ("b", data)], X, Y, 0.02)
    assert ax.get_xlabel() == "selectin density on the wall (1/µm²)"
    assert "0" in [t.get_text() for t in ax.get_yticklabels()]
    plot.save(ax, tmp_path / "figure.png")
    assert (tmp_path / "figure.png").is_file()
    (drawn,) = saved_figures["figure.png"][1]
    assert drawn.xlabel == "selectin density on the wall (1/µm²)"
    if draw == "map":
        assert drawn.title == "Adhesive states"
        states = data["point_state"].transpose(Y, X).values
        assert len(set(states.ravel())) > 1, "the synthetic field shows more than one state"
        np.testing.assert_array_equal(drawn.meshes[0], states)
    else:
        found = analysis.boundary(data, 0.02, X, Y)
        assert np.isfinite(found["position"].values).any()
        for label in ("a", "b"):
            x, y = drawn.line(label)
            np.testing.assert_allclose(x, np.log10(data[X].values))
            np.testing.assert_allclose(y, found["position"].values)


def test_a_family_without_crossing_says_so_in_the_legend():
    """A family that never reaches the level (V/V_H above 0.5 everywhere: no firm boundary)
    draws no curve; its legend entry says so, where a bare label would read as a curve that
    is missing. The family with a crossing keeps its plain label."""
    import matplotlib.pyplot as plt

    crossing = synthetic(lambda x, y: np.minimum(1.0, 3.0 / (1 + y * np.sqrt(x))))
    free = synthetic(lambda x, y: np.full_like(x * y, 0.9))
    ax = plot.overlay_boundaries([("crossing", crossing), ("free", free)], X, Y, 0.02)
    labels = [text.get_text() for text in ax.get_legend().get_texts()]
    plt.close(ax.figure)
    assert labels == ["crossing", f"free {plot.NO_CROSSING_NOTE}"]


@pytest.mark.parametrize("families", [2, plot.LEGEND_INSIDE_MAX + 2])
def test_a_long_boundary_legend_goes_below_the_axes(families):
    """Up to `LEGEND_INSIDE_MAX` curves the legend sits inside the axes; E6's six families
    would hide curves there (its first full figure did), so with more it is drawn below."""
    import matplotlib.pyplot as plt

    data = synthetic(lambda x, y: np.minimum(1.0, 3.0 / (1 + y * np.sqrt(x))))
    ax = plot.overlay_boundaries([(f"family {k}", data) for k in range(families)], X, Y, 0.02)
    ax.figure.canvas.draw()
    legend = ax.get_legend().get_window_extent()
    frame = ax.get_window_extent()
    axis_label = ax.xaxis.label.get_window_extent()
    plt.close(ax.figure)
    if families <= plot.LEGEND_INSIDE_MAX:
        assert frame.y0 <= legend.y0 and legend.y1 <= frame.y1
    else:
        assert legend.y1 < axis_label.y0 < frame.y0  # under the axis label, not over it
