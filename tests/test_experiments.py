"""Experiment scripts run in their --quick mode and write what they promise."""

import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from conftest import assert_drew_data

from jaxad import plot
from jaxad.analysis import (
    FIRM_ADHESION_RATIO,
    NO_ADHESION_RATIO,
    axis_positions,
    boundary,
    seed_band,
)
from jaxad.step import FLAG_FORMATION_DELAYED

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXPERIMENTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.integration
def test_e1_quick_writes_figure_and_data(tmp_path, capsys, saved_figures):
    load("e1_trajectories").main(["--quick", "--out", str(tmp_path)])
    data = xr.open_dataset(tmp_path / "e1_trajectories.nc")
    assert data.sizes["point"] == 3 and data.sizes["seed"] == 4
    distance = data["distance_um"].values
    # x(t) never decreases by more than a tether's recoil and ends at V·duration
    assert np.all(np.diff(distance, axis=-1) > -0.05)
    ratio = data["velocity_ratio"].values
    assert np.all((ratio > 0) & (ratio <= 1.0 + 1e-4))
    # no ICAM-1 means no integrin bonds
    assert np.all(data["mean_bonds_integrin"].values[:2] == 0)
    # the figure: every seed's x(t) of each point, labelled with the point's mean V/V_H
    left, _ = saved_figures["e1_trajectories.png"][1]
    assert len(left.lines) == 3 * 4 and len(left.legend) == 3
    for point in range(3):
        for seed in range(4):
            x, y = left.lines[4 * point + seed][:2]
            np.testing.assert_allclose(x, data["time_s"].values)
            np.testing.assert_allclose(y, distance[point, seed])
        mean = float(data["velocity_ratio"].isel(point=point).mean())
        assert f"V/V_H = {mean:.3g} ± " in left.legend[point]
    printed = capsys.readouterr().out
    assert all(label in printed for label in left.legend)


def _check_sweep_output(path, dims):
    data = xr.open_dataset(path, engine="scipy").load()
    for name, size in dims.items():
        assert data.sizes[name] == size, (name, data.sizes)
    ratio = data["velocity_ratio"].values
    assert np.all((ratio > -0.05) & (ratio <= 1.0 + 1e-4)), "V/V_H outside (−recoil, 1]"
    np.testing.assert_allclose(data["state_fraction"].sum("state_code"), 1.0)
    assert np.all(data["overflow"].values == 0)
    return data


def _trajectory_study(name, tmp_path, capsys, saved_figures, axis):
    load(name).main(["--quick", "--out", str(tmp_path)])
    data = _check_sweep_output(tmp_path / f"{name}.nc", {axis: 4, "seed": 2})
    distance = data["trajectory_distance_um"].values
    assert np.all(np.diff(distance, axis=-1) > -0.05), "x(t) recoils by less than a tether"
    # the figure: x(t) of the first seed at each value, and the paused fraction along the axis
    trajectories, distributions, pauses = saved_figures[f"{name}.png"][1]
    printed = capsys.readouterr().out.splitlines()
    for value in data[axis].values:
        point = data.sel({axis: value})
        label = plot.value_label(data[axis], value)
        x, y = trajectories.line(label)
        np.testing.assert_allclose(x, data["time_s"].values)
        np.testing.assert_allclose(y, point["trajectory_distance_um"].isel(seed=0).values)
        statistics = (f": V/V_H = {float(point['velocity_ratio_mean']):.3g} ± "
                      f"{float(point['velocity_ratio_standard_error']):.2g}, paused ")
        assert any(line.startswith(label + " (") and statistics in line for line in printed), (
            label, statistics)
    assert len(distributions.lines) == 4
    ((x, y, _),) = pauses.lines
    np.testing.assert_allclose(x, data[axis].values)
    np.testing.assert_allclose(y, 100 * seed_band(data["paused_fraction"])["mean"].values)
    return data


@pytest.mark.integration
def test_e3_quick(tmp_path, capsys, saved_figures):
    data = _trajectory_study("e3_icam_density", tmp_path, capsys, saved_figures,
                             "integrin_wall_density_per_um2")
    assert np.all(data["mean_bonds_integrin"].sel(integrin_wall_density_per_um2=0.0) == 0)


@pytest.mark.integration
def test_e5_quick(tmp_path, capsys, saved_figures):
    data = _trajectory_study("e5_selectin_density", tmp_path, capsys, saved_figures,
                             "selectin_wall_density_per_um2")
    bonds = data["mean_bonds_selectin"].mean("seed").values
    assert bonds[-1] > bonds[0], "60 /µm² of selectin holds more bonds than 1 /µm²"


@pytest.mark.integration
def test_e8_quick(tmp_path, capsys, saved_figures):
    data = _trajectory_study("e8_cell_integrin_density", tmp_path, capsys, saved_figures,
                             "integrin_cell_density_per_um2")
    assert np.all(data["mean_bonds_integrin"].sel(integrin_cell_density_per_um2=0.0) == 0)


def _families(data, families):
    """(label, member) of each family of a boundary study, as `studies.boundary_families`
    labels and draws them."""
    stacked = data.stack(family=families)
    for number in range(stacked.sizes["family"]):
        member = stacked.isel(family=number)
        label = ", ".join(plot.value_label(data[f], float(member[f])) for f in families)
        yield label, member.drop_vars(["family", *families])


def _check_boundary_panels(panels, data, families, x, y, printed):
    """Each panel (one per level, firm adhesion then adhesion) draws every family's boundary
    along `y` at the crossings `jaxad.analysis.boundary` finds in the dataset, over the axis
    `x`, and prints it. A family without a crossing draws no curve, and its legend label
    says so (`plot.NO_CROSSING_NOTE`)."""
    for panel, level in zip(panels, (FIRM_ADHESION_RATIO, NO_ADHESION_RATIO), strict=True):
        families_drawn = list(_families(data, families))
        crossings = {label: boundary(member, level, x, y) for label, member in families_drawn}
        assert [name for *_, name in panel.lines] == [
            label if np.isfinite(found["position"].values).any()
            else f"{label} {plot.NO_CROSSING_NOTE}" for label, found in crossings.items()]
        for (label, _), (*_, legend) in zip(families_drawn, panel.lines, strict=True):
            found = crossings[label]
            curve_x, curve_y = panel.line(legend)
            np.testing.assert_allclose(curve_x, axis_positions(data[x].values, True))
            np.testing.assert_allclose(curve_y, found["position"].values)  # NaN: no crossing
            assert any(line.startswith(f"V/V_H = {level:g} boundary, {label}: ")
                       for line in printed), (level, label)


@pytest.mark.integration
def test_e2_quick(tmp_path, capsys, saved_figures):
    load("e2_state_diagram").main(["--quick", "--out", str(tmp_path)])
    data = _check_sweep_output(tmp_path / "e2_state_diagram.nc",
                               {"integrin_kf0_per_s": 3, "selectin_wall_density_per_um2": 4,
                                "integrin_wall_density_per_um2": 4, "seed": 2})
    states, *panels = saved_figures["e2_state_diagram.png"][1]
    np.testing.assert_array_equal(
        states.meshes[0], data["point_state"].sel(integrin_kf0_per_s=1000.0)
        .transpose("integrin_wall_density_per_um2", "selectin_wall_density_per_um2").values)
    _check_boundary_panels(panels, data, ["integrin_kf0_per_s"], "selectin_wall_density_per_um2",
                           "integrin_wall_density_per_um2", capsys.readouterr().out.splitlines())


@pytest.mark.integration
def test_e4_quick(tmp_path, capsys, saved_figures):
    load("e4_pause_time").main(["--quick", "--out", str(tmp_path)])
    icam = _check_sweep_output(tmp_path / "e4_pause_time_icam.nc",
                               {"integrin_wall_density_per_um2": 6, "seed": 2})
    selectin = _check_sweep_output(tmp_path / "e4_pause_time_selectin.nc",
                                   {"integrin_wall_density_per_um2": 2,
                                    "selectin_wall_density_per_um2": 5, "seed": 2})
    assert np.all((icam["paused_fraction"] >= 0) & (icam["paused_fraction"] <= 1))
    # the figure and the printout: the paused fraction (%, mean over seeds) at every point
    along_icam, along_selectin = saved_figures["e4_pause_time.png"][1]
    printed = capsys.readouterr().out.splitlines()
    curves = [(along_icam, "selectin 10 /µm²", icam, "integrin_wall_density_per_um2")]
    curves += [(along_selectin, f"ICAM-1 {value:g} /µm²",
                selectin.sel(integrin_wall_density_per_um2=value),
                "selectin_wall_density_per_um2")
               for value in selectin["integrin_wall_density_per_um2"].values]
    for panel, label, data, along in curves:
        x, y = panel.line(label)
        band = seed_band(data["paused_fraction"])
        np.testing.assert_allclose(x, data[along].values)
        np.testing.assert_allclose(y, 100 * band["mean"].values)
        for value, mean in zip(data[along].values, band["mean"].values, strict=True):
            assert any(line.startswith(label.removesuffix(" /µm²")) and f" {value:g}: paused "
                       f"{100 * mean:.1f} ± " in line for line in printed), (label, value)


@pytest.mark.integration
@pytest.mark.parametrize("name, families, x, y", [
    ("e6_shear_rate", {"flow_shear_rate_per_s": 3, "integrin_kf0_per_s": 2},
     "selectin_wall_density_per_um2", "integrin_wall_density_per_um2"),
    ("e7_integrin_compliance", {"integrin_gamma_angstrom": 3, "integrin_kf0_per_s": 2},
     "selectin_wall_density_per_um2", "integrin_wall_density_per_um2"),
    ("e9_activation_diagram", {"flow_shear_rate_per_s": 2, "integrin_gamma_angstrom": 3},
     "integrin_kf0_per_s", "integrin_cell_density_per_um2"),
])
def test_boundary_studies_quick(name, families, x, y, tmp_path, capsys, saved_figures):
    load(name).main(["--quick", "--out", str(tmp_path)])
    _check_sweep_output(tmp_path / f"{name}.nc", {**families, "seed": 2})
    printed = capsys.readouterr().out.splitlines()
    # one line per family: its points by state, summing over the families to the dataset's
    summary = re.compile(r": (\d+) no adhesion, (\d+) rolling, (\d+) firm adhesion points; "
                         r"of (\d+) cells (\d+) flagged, (\d+) overflowed, (\d+) with a "
                         r"formation delayed one step$")
    counts = np.array([[int(g) for g in m.groups()] for m in map(summary.search, printed) if m])
    assert counts.shape == (6, 7)
    with xr.open_dataset(tmp_path / f"{name}.nc") as data:
        data = data.load()
        states = data["point_state"].values
        assert list(counts[:, :3].sum(axis=0)) == [np.sum(states == k) for k in range(3)]
        assert counts[:, 3].sum() == data["flags"].size
        flags = data["flags"].values
        assert counts[:, 4].sum() == np.sum(flags & ~FLAG_FORMATION_DELAYED != 0)
        assert counts[:, 5].sum() == np.sum(data["overflow"].values != 0)
        assert counts[:, 6].sum() == np.sum(flags & FLAG_FORMATION_DELAYED != 0)
    # the figure: each family's two boundaries as computed from the dataset, and printed
    _check_boundary_panels(saved_figures[f"{name}.png"][1], data, list(families), x, y, printed)


@pytest.mark.integration
def test_e10_integrin_ridge_quick(tmp_path, capsys, saved_figures):
    """The ridge map: a faster integrin on rate holds more integrin bonds and slows the cell at
    every reactive compliance (the same seeds at every point); one level set line per
    wild-type row."""
    from jaxad import fit

    load("e10_integrin_ridge").main(["--quick", "--out", str(tmp_path)])
    cells = _check_sweep_output(tmp_path / "e10_integrin_ridge.nc",
                                {"integrin_kf0_per_s": 3, "integrin_gamma_angstrom": 3,
                                 "seed": 2})
    data = cells.mean("seed")
    slow, fast = (data.isel(integrin_kf0_per_s=i) for i in (0, -1))
    assert np.all(fast["mean_bonds_integrin"] > slow["mean_bonds_integrin"])
    assert np.all(fast["mean_velocity_um_per_s"] < slow["mean_velocity_um_per_s"])
    # the figure: the velocity map (µm/s) and one level set per wild-type row, as printed
    (ridge,) = saved_figures["e10_integrin_ridge.png"][1]
    free = float(cells["hydrodynamic_velocity_um_per_s"].mean())
    np.testing.assert_allclose(ridge.meshes[0], free * 10.0 ** cells["log_velocity_ratio_mean"]
                               .transpose("integrin_kf0_per_s", "integrin_gamma_angstrom").values,
                               rtol=1e-6)
    printed = capsys.readouterr().out.splitlines()
    rows = [row for row in fit.load_rolling_data() if row.genotype == "wild-type"]
    assert rows
    for row in rows:
        label = f"wild-type, {' '.join(row.source.split()[:4])}"
        found = boundary(cells, row.mean_um_per_s / free, "integrin_gamma_angstrom",
                         "integrin_kf0_per_s")
        _, y = ridge.line(f"{label}: {row.mean_um_per_s:g} µm/s")
        np.testing.assert_allclose(y, found["position"].values)
        assert any(line.startswith(f"{label} ({row.mean_um_per_s:g} µm/s): integrin on rate "
                                   "(1/s) at γ = ") for line in printed), label


@pytest.mark.integration
def test_gradient_validation_quick_agrees_in_sign(tmp_path, saved_figures):
    """A faster selectin on rate slows rolling: the exact model's CRN finite differences are
    negative by more than two standard errors, and the pathwise gradient has their sign at
    every smoothing temperature (8 seeds × 0.05 s; docs/results/gradients.md has the full runs)."""
    figure = tmp_path / "validation.png"
    report = load("gradient_validation").main(["--quick", "--out", str(tmp_path),
                                               "--figure", str(figure)])
    assert json.loads((tmp_path / "gradient_validation.json").read_text()) == report
    assert report["finite_difference_mean"] + 2 * report["finite_difference_standard_error"] < 0
    rows = report["temperatures"]
    assert [row["temperature"] for row in rows] == [0.003, 0.01, 0.03, 0.1, 0.3]
    assert all(row["pathwise_mean"] < 0 and row["bias_standard_error"] > 0 for row in rows)
    # the figure: the pathwise mean and spread over seeds at each temperature
    means, spreads = saved_figures["validation.png"][1]
    assert any(np.allclose(y, [row["pathwise_mean"] for row in rows]) for _, y, _ in means.lines)
    x, y = spreads.line("pathwise")
    np.testing.assert_allclose(x, [row["temperature"] for row in rows])
    np.testing.assert_allclose(y, [row["pathwise_std"] for row in rows])


def test_a_study_refuses_another_sweeps_store_with_exit_code_2(tmp_path, capsys):
    """A study rerun into a store of another sweep (here a changed duration; in practice a new
    default dt) stops with status 2, the store's name and the key that changed, and the store is
    left as it was."""
    studies = load("studies")
    text = ("[scene]\nduration_s = 0.001\neffects = []\n[species.selectin]\n"
            "[sweep]\nseeds = 1\nspecies.selectin.wall_density_per_um2 = [0, 1]\n")
    first = studies.run(text, tmp_path, "tiny")
    chunks = sorted((tmp_path / "store" / "tiny" / "chunks").iterdir())
    with pytest.raises(SystemExit) as stopped:
        studies.run(text.replace("0.001", "0.002"), tmp_path, "tiny")
    assert stopped.value.code == 2
    message = capsys.readouterr().err
    assert "tiny: error:" in message and "duration_s was 0.001, now 0.002" in message
    assert sorted((tmp_path / "store" / "tiny" / "chunks").iterdir()) == chunks
    # --from-store runs nothing and reads the store as it was run, whatever the text says
    rebuilt = studies.run(text.replace("0.001", "0.002"), tmp_path, "tiny", from_store=True)
    assert rebuilt.attrs["duration_s"] == 0.001
    assert "built from the store" in capsys.readouterr().out
    xr.testing.assert_identical(rebuilt, first)
    assert sorted((tmp_path / "store" / "tiny" / "chunks").iterdir()) == chunks
    with pytest.raises(SystemExit) as stopped:
        studies.run(text, tmp_path / "empty", "tiny", from_store=True)
    assert stopped.value.code == 2 and "holds no sweep store" in capsys.readouterr().err


def test_a_partial_store_draws_the_finished_families_only(tmp_path, capsys):
    """`--partial` (a look at a boundary study while it runs): with one chunk's record gone,
    as while it runs, the families it holds cells of are listed and left out, the others are
    drawn and printed as from the complete store."""
    import matplotlib.pyplot as plt

    studies = load("studies")
    text = ("[scene]\nduration_s = 0.001\neffects = []\n[species.selectin]\n"
            "[species.integrin]\n[sweep]\nseeds = 1\nchunk_cells = 4\ncapacity_buckets = 1\n"
            "flow.shear_rate_per_s = [100, 400]\n"
            "species.selectin.wall_density_per_um2 = [0, 10]\n"
            "species.integrin.wall_density_per_um2 = [0, 10]\n")
    complete = studies.run(text, tmp_path, "tiny")
    chunks = sorted((tmp_path / "store" / "tiny" / "chunks").glob("chunk-*.json"))
    assert len(chunks) == 2
    chunks[-1].unlink()
    capsys.readouterr()
    seen = studies.run(text, tmp_path, "tiny", partial=True)
    assert "4 of 8 cells finished so far, without running it" in capsys.readouterr().out
    x, y = "selectin_wall_density_per_um2", "integrin_wall_density_per_um2"
    printed = []
    for data in (complete, seen):
        studies.boundary_families(data, ["flow_shear_rate_per_s"], x, y, (0.02, 0.5),
                                  plt.subplots(1, 2)[1])
        printed.append(capsys.readouterr().out.splitlines())
    plt.close("all")
    unfinished = seen["finished"].min(["seed", x, y]).values == 0
    assert unfinished.sum() == 1  # each shear rate runs its own dt, so its own chunk
    left = f"shear rate {seen['flow_shear_rate_per_s'].values[unfinished][0]:g} 1/s"
    left_out = [line for line in printed[1] if line.endswith("until its chunks finish")]
    assert len(left_out) == 1 and left_out[0].startswith(left + ":")
    assert [line for line in printed[1] if line not in left_out] == [
        line for line in printed[0] if left not in line]
    # with the other family's cells unfinished too, nothing is drawn, and each axis says why
    none_finished = seen.assign(finished=seen["finished"] * 0)
    figure, axes = plt.subplots(1, 2)
    studies.boundary_families(none_finished, ["flow_shear_rate_per_s"], x, y, (0.02, 0.5), axes)
    lines = capsys.readouterr().out.splitlines()
    plt.close(figure)
    assert sum(line.endswith("until its chunks finish") for line in lines) == 2
    assert lines[-1] == "no family has finished yet: nothing to draw"
    assert [[t.get_text() for t in ax.texts] for ax in axes] == [["no family has finished yet"]] * 2
    assert not any(ax.lines or ax.collections for ax in axes)


def test_calibration_loss_keeps_published_states_first():
    """The fit's loss: zero at the published means; leaving a published state costs more than
    the same log error inside it; the parabola finds the minimum of a quadratic exactly."""
    calibration = load("calibration")
    targets = np.array([0.60, 0.04])
    assert calibration._log_loss(targets[None], targets)[0] == 0.0
    inside = calibration._log_loss(np.array([[0.60, 0.04 * 1.9]]), targets)[0]  # still rolling
    crossing = calibration._log_loss(np.array([[0.60 / 1.9, 0.04]]), targets)[0]  # now rolling
    assert crossing > 5 * inside > 0
    grid = np.log(np.geomspace(0.5, 2.0, 7))
    minimum = np.log(0.8)
    assert calibration._parabola_minimum(grid, (grid - minimum) ** 2) == pytest.approx(minimum)


def test_calibration_loss_is_differentiable_in_jax():
    """The same loss on JAX arrays (the gradient cross-check, calibration_gradient.py): equal
    to NumPy's, with a finite gradient that lowers a too-slow (10, 0) point's ratio."""
    import jax
    import jax.numpy as jnp

    calibration = load("calibration")
    targets = np.array([0.60, 0.04])
    ratios, errors = np.array([0.55, 0.08]), np.array([0.02, 0.004])
    expected = calibration._log_loss(ratios, targets, errors)
    assert float(calibration._log_loss(jnp.asarray(ratios), targets, errors)) == \
        pytest.approx(float(expected), rel=1e-6)
    gradient = jax.grad(lambda r: calibration._log_loss(r, targets, errors))(jnp.asarray(ratios))
    assert np.all(np.isfinite(gradient)) and float(gradient[1]) > 0


def test_calibration_ablation_resumes_only_matching_rows(tmp_path, monkeypatch):
    """A rerun of the ablation with the same seeds and duration runs only the rows missing
    from the partial file and returns every row in ABLATION's order; a partial file with other
    settings is ignored, and so is a saved row no longer in ABLATION; `rows` picks a row by its
    whole name, rows by part of their names, and an unknown one is refused with the list of
    rows."""
    calibration = load("calibration")
    monkeypatch.setattr(calibration, "ABLATION", {"first": {}, "second": {}, "second + slip": {}})
    runs = []
    monkeypatch.setattr(calibration, "run_batches",
                        lambda texts, seeds: runs.append(texts) or [(None, None)] * len(texts))
    monkeypatch.setattr(calibration, "point_statistics",
                        lambda result, cells: {"velocity_ratio": 0.5})
    partial = tmp_path / "partial.json"
    saved = {"first": {"1,0": {"velocity_ratio": 0.25}}, "dropped": {}}
    partial.write_text(json.dumps({"seeds": 3, "duration_s": 2.0, "ablation": saved}))
    table = calibration.ablation(3, 2.0, partial)
    assert list(table) == ["first", "second", "second + slip"] and len(runs) == 2
    assert table["first"] == saved["first"] and table["second"]["1,0"]["velocity_ratio"] == 0.5
    assert set(json.loads(partial.read_text())["ablation"]) >= {"first", "second"}
    calibration.ablation(4, 2.0, partial)  # other seeds: nothing reused
    assert len(runs) == 5
    chosen = calibration.ablation(5, 2.0, partial, rows=["second"])  # a whole name: that row
    assert list(chosen) == ["second"] and len(runs) == 6
    chosen = calibration.ablation(6, 2.0, partial, rows=["sec"])  # part of names: both
    assert list(chosen) == ["second", "second + slip"] and len(runs) == 8
    with pytest.raises(SystemExit, match="no ablation row matches"):
        calibration.ablation(5, 2.0, partial, rows=["absent"])


def test_calibration_validation_over_an_ablation_row_combines_both():
    """`--over ROW` runs each validation point on an ablation row's conventions: the scene has
    the row's keys and the point's; a name matching several rows is refused, naming them."""
    from jaxad.scene import parse_scene

    calibration = load("calibration")
    base = calibration.ABLATION[calibration._one_row("selectin cell side 5")]
    row = calibration.VALIDATION["E8 β2 1 /µm², selectin 15"]
    scene = parse_scene(calibration.scene_text(*row["point"], 1.0,
                                               calibration._combined(base, row)))
    assert scene.static.depletion == "both_sides"
    species = scene.parameters().species
    assert float(species["selectin"].cell_density_per_um2) == 5.0
    assert float(species["integrin"].cell_density_per_um2) == 1.0
    with pytest.raises(SystemExit, match="matches several ablation rows"):
        calibration._one_row("selectin tethers")


def test_calibration_point_statistics_lifetimes_skip_runs_without_breakage():
    """A point's mean bond lifetime averages only the runs where a bond broke, and is None
    (JSON null) for a species none of whose bonds broke: no NaN reaches the JSON."""
    from types import SimpleNamespace

    calibration = load("calibration")
    cells = slice(0, 3)
    result = SimpleNamespace(
        velocity_ratio=np.array([0.1, 0.2, 0.3]), velocity_histogram=np.ones((3, 4)),
        paused_fraction=np.zeros(3), mean_bonds={"selectin": np.ones(3), "integrin": np.zeros(3)},
        mean_lifetime_s={"selectin": np.array([0.1, np.nan, 0.3]),
                         "integrin": np.full(3, np.nan)},
        flags=np.zeros(3, np.int64), capacity_growths=np.zeros(3, np.int64))
    statistics = calibration.point_statistics(result, cells)
    assert statistics["mean_lifetime_s"] == {"selectin": pytest.approx(0.2), "integrin": None}
    assert "NaN" not in json.dumps(statistics)


@pytest.mark.slow
@pytest.mark.integration
def test_calibration_gradient_fit_quick_descends(tmp_path):
    """Gradient fits of the selectin stiffness from 0.3 and 2.0 dyn/cm (quick settings: 2
    seeds × 0.2 s, 6 Adam steps each) lower the calibration's loss, and stiffer bonds roll
    faster at both points (∂ ln(V/V_H)/∂ ln σ_b > 0: a stiffer bond is loaded harder)."""
    result = load("calibration_gradient").main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / "calibration_gradient.json").exists()
    for fit in result["fits"]:
        assert len(fit["loss_history"]) == 6 and np.isfinite(fit["log_sigma"])
        assert fit["loss_history"][-1] < fit["loss_history"][0]
        assert all(slope > 0 for slope in fit["dlog_ratio_dlog_stiffness"])


@pytest.mark.slow
@pytest.mark.integration
def test_calibration_quick_writes_tables_and_figure(tmp_path, saved_figures):
    report = load("calibration").main(["--quick", "--out", str(tmp_path)])
    assert_drew_data(saved_figures, "calibration.png")
    assert set(report["ablation"]) == set(load("calibration").ABLATION)
    for fit in report["fits"]:
        assert fit["bond_stiffness_dyn_per_cm"] > 0 and fit["log_standard_error"] >= 0
    assert set(report["validation"]) == set(load("calibration").VALIDATION)


@pytest.mark.slow
@pytest.mark.integration
def test_e10_quick_states_rows_and_writes_figure(tmp_path, capsys, saved_figures):
    report = load("e10_in_vivo").main(["--quick", "--out", str(tmp_path)])
    assert_drew_data(saved_figures, "e10_velocities.png")
    assert (tmp_path / "e10.json").exists()
    # the shipped data have no E-selectin-/- row: wild-type is fitted, not predicted
    assert report["integrin_fitted_to"] == "wild-type"
    assert not report["wild_type_is_prediction"]
    assert set(report["rows_used"]) and set(report["rows_not_used"])
    for fitted in (report["selectin_fit"]["fitted"], report["integrin_fit"]["fitted"]):
        for entry in fitted.values():
            assert entry["box"][0] <= entry["value"] <= entry["box"][1]


@pytest.mark.slow
@pytest.mark.integration
def test_parameter_recovery_quick_writes_report_and_figure(tmp_path, saved_figures):
    """The full-length recovery's pipeline on quick settings: exact-model targets for both
    conditions, fitted values inside their boxes, and the verdicts computed against the
    truth."""
    module = load("parameter_recovery")
    result = module.main(["--quick", "--out", str(tmp_path)])
    assert_drew_data(saved_figures, "parameter_recovery_two.png")
    assert json.loads((tmp_path / "parameter_recovery_two.json").read_text())["recovery"]
    assert [target["label"] for target in result["targets"]] == [
        label for label, _ in module.CONDITIONS]
    for target in result["targets"]:
        assert 0 < target["mean_um_per_s"] and target["sem_um_per_s"] >= 0
    for entry in result["design"].values():  # a σ at the truth, and a probability
        assert entry["log_sigma_at_truth"] > 0
        assert 0.0 <= entry["chance_within_tolerance"] <= 1.0
    for name, entry in result["recovery"].items():
        low, high = module.BOX[name]
        assert low <= entry["fitted"] <= high
        assert entry["relative_error"] == pytest.approx(entry["fitted"] / entry["truth"] - 1)
