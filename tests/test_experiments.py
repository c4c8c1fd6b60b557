"""Experiment scripts run in their --quick mode and write what they promise."""

import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXPERIMENTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_e1_quick_writes_figure_and_data(tmp_path, capsys):
    load("e1_trajectories").main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / "e1_trajectories.png").stat().st_size > 10_000
    data = xr.open_dataset(tmp_path / "e1_trajectories.nc")
    assert data.sizes["point"] == 3 and data.sizes["seed"] == 4
    distance = data["distance_um"].values
    # x(t) never decreases by more than a tether's recoil and ends at V·duration
    assert np.all(np.diff(distance, axis=-1) > -0.05)
    ratio = data["velocity_ratio"].values
    assert np.all((ratio > 0) & (ratio <= 1.0 + 1e-4))
    # no ICAM-1 means no integrin bonds
    assert np.all(data["mean_bonds_integrin"].values[:2] == 0)
    assert "V/V_H" in capsys.readouterr().out


def _check_sweep_output(path, dims):
    data = xr.open_dataset(path, engine="scipy").load()
    for name, size in dims.items():
        assert data.sizes[name] == size, (name, data.sizes)
    ratio = data["velocity_ratio"].values
    assert np.all((ratio > -0.05) & (ratio <= 1.0 + 1e-4)), "V/V_H outside (−recoil, 1]"
    np.testing.assert_allclose(data["state_fraction"].sum("state_code"), 1.0)
    assert np.all(data["overflow"].values == 0)
    return data


def _trajectory_study(name, tmp_path, capsys, axis):
    load(name).main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / f"{name}.png").stat().st_size > 20_000
    data = _check_sweep_output(tmp_path / f"{name}.nc", {axis: 4, "seed": 2})
    distance = data["trajectory_distance_um"].values
    assert np.all(np.diff(distance, axis=-1) > -0.05), "x(t) recoils by less than a tether"
    assert capsys.readouterr().out.count("V/V_H = ") == 4
    return data


def test_e3_quick(tmp_path, capsys):
    data = _trajectory_study("e3_icam_density", tmp_path, capsys,
                             "integrin_wall_density_per_um2")
    assert np.all(data["mean_bonds_integrin"].sel(integrin_wall_density_per_um2=0.0) == 0)


def test_e5_quick(tmp_path, capsys):
    data = _trajectory_study("e5_selectin_density", tmp_path, capsys,
                             "selectin_wall_density_per_um2")
    bonds = data["mean_bonds_selectin"].mean("seed").values
    assert bonds[-1] > bonds[0], "60 /µm² of selectin holds more bonds than 1 /µm²"


def test_e8_quick(tmp_path, capsys):
    data = _trajectory_study("e8_cell_integrin_density", tmp_path, capsys,
                             "integrin_cell_density_per_um2")
    assert np.all(data["mean_bonds_integrin"].sel(integrin_cell_density_per_um2=0.0) == 0)


def test_e2_quick(tmp_path, capsys):
    load("e2_state_diagram").main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / "e2_state_diagram.png").stat().st_size > 20_000
    _check_sweep_output(tmp_path / "e2_state_diagram.nc",
                        {"integrin_kf0_per_s": 3, "selectin_wall_density_per_um2": 4,
                         "integrin_wall_density_per_um2": 4, "seed": 2})
    assert capsys.readouterr().out.count("boundary") == 6


def test_e4_quick(tmp_path, capsys):
    load("e4_pause_time").main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / "e4_pause_time.png").stat().st_size > 20_000
    icam = _check_sweep_output(tmp_path / "e4_pause_time_icam.nc",
                               {"integrin_wall_density_per_um2": 6, "seed": 2})
    assert np.all((icam["paused_fraction"] >= 0) & (icam["paused_fraction"] <= 1))
    assert capsys.readouterr().out.count("paused") == 6 + 10


@pytest.mark.parametrize("name, families", [
    ("e6_shear_rate", {"flow_shear_rate_per_s": 3, "integrin_kf0_per_s": 2}),
    ("e7_integrin_compliance", {"integrin_gamma_angstrom": 3, "integrin_kf0_per_s": 2}),
    ("e9_activation_diagram", {"flow_shear_rate_per_s": 2, "integrin_gamma_angstrom": 3}),
])
def test_boundary_studies_quick(name, families, tmp_path, capsys):
    load(name).main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / f"{name}.png").stat().st_size > 20_000
    _check_sweep_output(tmp_path / f"{name}.nc", {**families, "seed": 2})
    printed = capsys.readouterr().out.splitlines()  # (the tmp path's name holds "boundary")
    assert sum(line.startswith("V/V_H = ") and "boundary" in line for line in printed) == 2 * 6
    # one line per family: its points by state, summing over the families to the dataset's
    summary = re.compile(r": (\d+) no adhesion, (\d+) rolling, (\d+) firm adhesion points; "
                         r"of (\d+) cells (\d+) flagged, (\d+) overflowed$")
    counts = np.array([[int(g) for g in m.groups()] for m in map(summary.search, printed) if m])
    assert counts.shape == (6, 6)
    with xr.open_dataset(tmp_path / f"{name}.nc") as data:
        states = data["point_state"].values
        assert list(counts[:, :3].sum(axis=0)) == [np.sum(states == k) for k in range(3)]
        assert counts[:, 3].sum() == data["flags"].size
        assert counts[:, 4].sum() == np.sum(data["flags"].values != 0)
        assert counts[:, 5].sum() == np.sum(data["overflow"].values != 0)


def test_e10_integrin_ridge_quick(tmp_path, capsys):
    """The ridge map: a faster integrin on rate holds more integrin bonds and slows the cell at
    every reactive compliance (the same seeds at every point); one level set line per
    wild-type row."""
    load("e10_integrin_ridge").main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / "e10_integrin_ridge.png").stat().st_size > 20_000
    data = _check_sweep_output(tmp_path / "e10_integrin_ridge.nc",
                               {"integrin_kf0_per_s": 3, "integrin_gamma_angstrom": 3,
                                "seed": 2}).mean("seed")
    slow, fast = (data.isel(integrin_kf0_per_s=i) for i in (0, -1))
    assert np.all(fast["mean_bonds_integrin"] > slow["mean_bonds_integrin"])
    assert np.all(fast["mean_velocity_um_per_s"] < slow["mean_velocity_um_per_s"])
    printed = capsys.readouterr().out
    assert printed.count("integrin on rate (1/s) at γ = ") == 2


def test_gradient_validation_quick_agrees_in_sign(tmp_path):
    """A faster selectin on rate slows rolling: the exact model's CRN finite differences are
    negative by more than two standard errors, and the pathwise gradient has their sign at
    every smoothing temperature (8 seeds × 0.05 s; docs/results/gradients.md has the full runs)."""
    figure = tmp_path / "validation.png"
    report = load("gradient_validation").main(["--quick", "--out", str(tmp_path),
                                               "--figure", str(figure)])
    assert figure.stat().st_size > 20_000
    assert json.loads((tmp_path / "gradient_validation.json").read_text()) == report
    assert report["finite_difference_mean"] + 2 * report["finite_difference_standard_error"] < 0
    rows = report["temperatures"]
    assert [row["temperature"] for row in rows] == [0.003, 0.01, 0.03, 0.1, 0.3]
    assert all(row["pathwise_mean"] < 0 and row["bias_standard_error"] > 0 for row in rows)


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
    base = calibration.ABLATION[calibration._one_row("selectin cell side limits (5")]
    row = calibration.VALIDATION["E8 β2 1 /µm², selectin 15"]
    scene = parse_scene(calibration.scene_text(*row["point"], 1.0,
                                               calibration._combined(base, row)))
    assert scene.static.depletion == "both_sides"
    species = scene.parameters().species
    assert float(species["selectin"].cell_density_per_um2) == 5.0
    assert float(species["integrin"].cell_density_per_um2) == 1.0
    with pytest.raises(SystemExit, match="matches several ablation rows"):
        calibration._one_row("cell side limits")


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
        flags=np.zeros(3, np.int64), reruns=np.zeros(3, np.int64))
    statistics = calibration.point_statistics(result, cells)
    assert statistics["mean_lifetime_s"] == {"selectin": pytest.approx(0.2), "integrin": None}
    assert "NaN" not in json.dumps(statistics)


@pytest.mark.slow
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
def test_calibration_quick_writes_tables_and_figure(tmp_path):
    report = load("calibration").main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / "calibration.png").stat().st_size > 10_000
    assert set(report["ablation"]) == set(load("calibration").ABLATION)
    for fit in report["fits"]:
        assert fit["bond_stiffness_dyn_per_cm"] > 0 and fit["log_standard_error"] >= 0
    assert set(report["validation"]) == set(load("calibration").VALIDATION)


@pytest.mark.slow
def test_e10_quick_states_rows_and_writes_figure(tmp_path, capsys):
    report = load("e10_in_vivo").main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / "e10_velocities.png").stat().st_size > 10_000
    assert (tmp_path / "e10.json").exists()
    # the shipped data have no E-selectin-/- row: wild-type is fitted, not predicted
    assert report["integrin_fitted_to"] == "wild-type"
    assert not report["wild_type_is_prediction"]
    assert set(report["rows_used"]) and set(report["rows_not_used"])
    for fitted in (report["selectin_fit"]["fitted"], report["integrin_fit"]["fitted"]):
        for entry in fitted.values():
            assert entry["box"][0] <= entry["value"] <= entry["box"][1]


@pytest.mark.slow
def test_parameter_recovery_quick_writes_report_and_figure(tmp_path):
    """The full-length recovery's pipeline on quick settings: exact-model targets for both
    conditions, fitted values inside their boxes, and the verdicts computed against the
    truth."""
    module = load("parameter_recovery")
    result = module.main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / "parameter_recovery_two.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "parameter_recovery_two.json").read_text())["recovery"]
    assert [target["label"] for target in result["targets"]] == [
        label for label, _ in module.CONDITIONS]
    for target in result["targets"]:
        assert 0 < target["mean_um_per_s"] and target["sem_um_per_s"] >= 0
    for name, entry in result["recovery"].items():
        low, high = module.BOX[name]
        assert low <= entry["fitted"] <= high
        assert entry["relative_error"] == pytest.approx(entry["fitted"] / entry["truth"] - 1)
