"""Fitting (`jaxad.fit`, `jaxad fit`): data validation, genotype mapping, parameter recovery."""

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxad import fit
from jaxad.cli import main

HEADER = "source,genotype,mean_um_per_s,sem_um_per_s,wall_shear_rate_per_s,note\n"


def _write(tmp_path, text):
    path = tmp_path / "data.csv"
    path.write_text(text)
    return path


def test_shipped_data_maps_wild_type_and_cd18_rows():
    rows = fit.load_rolling_data()
    used, skipped = fit.map_rows(rows)
    assert {row.genotype for row in used} == {"wild-type", "CD18-/-"}
    assert all("maps to no scene" in reason for reason in skipped.values())
    assert len(used) + len(skipped) == len(rows)


@pytest.mark.parametrize("body, line, column", [
    ("a,wild-type,fast,,,\n", 3, "mean_um_per_s"),
    ("a,wild-type,5,-1,,\n", 3, "sem_um_per_s"),
    ("a,wild-type,5,,0,\n", 3, "wall_shear_rate_per_s"),
    ("a,wild-type,5,1,,\na,,4,1,,\n", 4, "genotype"),
    ("a,wild-type,5,1\n", 3, "wall_shear_rate_per_s"),
])
def test_malformed_csv_names_line_and_column(tmp_path, body, line, column):
    path = _write(tmp_path, "# comment\n" + HEADER + body)
    with pytest.raises(fit.DataError, match=f"line {line}.*column {column}"):
        fit.load_rolling_data(path)


def test_missing_header_column_is_named(tmp_path):
    path = _write(tmp_path, "source,genotype,sem_um_per_s\na,wild-type,1\n")
    with pytest.raises(fit.DataError, match="line 1, column mean_um_per_s"):
        fit.load_rolling_data(path)


def test_cli_exit_code_2_on_malformed_csv(tmp_path, capsys):
    path = _write(tmp_path, HEADER + "a,CD18-/-,nan-ish,,,\n")
    assert main(["fit", str(path), "--quick"]) == 2
    assert "line 2, column mean_um_per_s" in capsys.readouterr().err


def test_genotype_scenes_simulate_their_species():
    assert fit.genotype_scene("CD18-/-").static.species_names == ("selectin",)
    assert fit.genotype_scene("E-selectin-/-").static.species_names == ("integrin",)
    assert fit.genotype_scene("wild-type").static.species_names == ("selectin", "integrin")
    with pytest.raises(fit.FitError, match="maps to no scene"):
        fit.genotype_scene("LFA-1-/-")


def test_fit_parameter_names_and_boxes_are_checked():
    with pytest.raises(fit.FitError, match="SPECIES.KEY"):
        fit.FitParameter("selectin.speed", 1.0, 0.1, 10.0)
    with pytest.raises(fit.FitError, match="low ≤ start ≤ high"):
        fit.FitParameter("selectin.kf0_per_s", 100.0, 1.0, 10.0)


@pytest.mark.slow
def test_parameter_recovery_with_fixed_seeds():
    """Velocities simulated at a known selectin density (10 /µm², G = 100 1/s, the fit's own
    seeds and smoothed model) are recovered within 15 % from a start 2.5× too high."""
    settings = fit.Settings(duration_s=0.03, seeds=(0, 1, 2, 3), steps=15, restarts=1,
                            learning_rate=0.15)
    parameter = fit.FitParameter("selectin.density_per_um2", 25.0, 1.0, 100.0)
    truth = 10.0
    probe = fit.Row(0, "simulated", "CD18-/-", 1.0, 0.1, 100.0, "")
    problem = fit.Problem([probe], (parameter,), settings)
    means, _, _ = problem.simulate(jnp.log(jnp.array([truth])))
    target = float(means[0])
    rows = [dataclasses.replace(probe, mean_um_per_s=target, sem_um_per_s=0.05 * target)]
    report = fit.fit(rows, (parameter,), settings)
    recovered = report["fitted"]["selectin.density_per_um2"]["value"]
    assert abs(recovered - truth) / truth < 0.15
    assert np.isfinite(report["fitted"]["selectin.density_per_um2"]["log_sigma"])


@pytest.mark.slow
def test_spsa_estimator_agrees_in_sign_with_pathwise():
    """CRN-SPSA of the exact model and the pathwise gradient of the smoothed model point the
    same way for a density far too high (both must lower it)."""
    settings = fit.Settings(duration_s=0.03, seeds=(0, 1, 2, 3), steps=1, restarts=1,
                            estimator="spsa", perturbation=0.2)
    parameter = fit.FitParameter("selectin.density_per_um2", 30.0, 1.0, 100.0)
    row = fit.Row(0, "target", "CD18-/-", 1.0, 0.1, 100.0, "")
    problem = fit.Problem([row], (parameter,), settings)
    start = jnp.log(jnp.array([30.0]))
    target = float(problem.simulate(start)[0][0])  # the velocity at 30 /µm²
    rows = [dataclasses.replace(row, mean_um_per_s=3.0 * target, sem_um_per_s=0.1 * target)]
    problem = fit.Problem(rows, (parameter,), settings)
    _, spsa, _ = fit._gradient_function(problem)(start, jax.random.key(0))
    pathwise_problem = fit.Problem(rows, (parameter,),
                                   dataclasses.replace(settings, estimator="pathwise"))
    _, pathwise, _ = fit._gradient_function(pathwise_problem)(start, jax.random.key(0))
    assert float(spsa[0]) > 0 and float(pathwise[0]) > 0


@pytest.mark.slow
def test_spsa_fit_reports_the_exact_models_velocities():
    """An SPSA fit fits the exact model, so its report's simulated velocities are the exact
    model's at the fitted value: `fit.predict` there, on the same seeds, gives them again (to
    float32 rounding), and its curvature interval is finite."""
    settings = fit.Settings(duration_s=0.03, seeds=(0, 1, 2, 3), steps=1, restarts=1,
                            estimator="spsa", perturbation=0.2)
    parameter = fit.FitParameter("selectin.density_per_um2", 30.0, 1.0, 100.0)
    rows = [fit.Row(0, "target", "CD18-/-", 60.0, 6.0, 100.0, "")]
    report = fit.fit(rows, (parameter,), settings)
    fitted = report["fitted"]["selectin.density_per_um2"]
    assert np.isfinite(fitted["log_sigma"])
    species = {name: dict(values) for name, values in fit.E10_SPECIES.items()}
    species["selectin"]["wall_density_per_um2"] = fitted["value"]
    predicted = fit.predict(rows, settings, species)
    assert report["groups"][0]["simulated_um_per_s"] == pytest.approx(
        predicted[0]["simulated_um_per_s"], rel=1e-4)
    group = report["groups"][0]  # the loss is the reported point's, from its own velocities
    residual = group["simulated_um_per_s"] - group["rows"][0]["measured_um_per_s"]
    variance = group["rows"][0]["sigma_um_per_s"] ** 2 + group["simulated_sem_um_per_s"] ** 2
    assert report["loss"] == pytest.approx(residual**2 / variance, rel=1e-4)


@pytest.mark.parametrize("key, field, unit", [
    ("kf0_per_s", "unstressed_on_rate_per_s", 1.0),
    ("kr0_per_s", "unstressed_off_rate_per_s", 1.0),
    ("gamma_angstrom", "reactive_compliance_um", 1e-4),
    ("bond_stiffness_dyn_per_cm", "bond_spring_constant", 1e3),
    ("density_per_um2", "wall_density_per_um2", 1.0),
])
def test_set_parameter_converts_scene_units(key, field, unit):
    scene = fit.genotype_scene("wild-type")
    parameters = fit.set_parameter(scene, scene.parameters(), f"integrin.{key}", 2.5)
    assert float(getattr(parameters.species["integrin"], field)) == pytest.approx(2.5 * unit)
    untouched = jax.tree_util.tree_leaves(scene.parameters().species["selectin"])
    after = jax.tree_util.tree_leaves(parameters.species["selectin"])
    assert all(float(a) == float(b) for a, b in zip(untouched, after, strict=True))


def test_exact_estimators_agree_for_one_parameter_and_differences_do_not_leak():
    """Two facts of the exact-model estimators (module doc of `jaxad.fit`), on the same seeds:

    - for one parameter, SPSA's estimate is the central difference whatever its ± sign, so the
      two estimators agree to float32 rounding;
    - for a parameter the loss does not depend on (the integrin k_f0 of a selectin-only
      CD18-/- row), the central differences give exactly 0, while SPSA's estimate carries the
      selectin slope into it, |∂L/∂ ln k_f0| = |∂L/∂ ln selectin density| ≠ 0."""
    settings = fit.Settings(duration_s=0.02, seeds=(0, 1, 2), steps=1, restarts=1,
                            perturbation=0.2)
    selectin = fit.FitParameter("selectin.density_per_um2", 30.0, 1.0, 100.0)
    kf0 = fit.FitParameter("integrin.kf0_per_s", 100.0, 10.0, 1000.0)
    rows = [fit.Row(0, "target", "CD18-/-", 60.0, 6.0, 100.0, "")]
    key = jax.random.key(3)

    def gradient(estimator, parameters, values):
        problem = fit.Problem(rows, parameters, dataclasses.replace(settings, estimator=estimator))
        return np.asarray(fit._gradient_function(problem)(jnp.log(jnp.array(values)), key)[1])

    one = {name: gradient(name, (selectin,), [30.0]) for name in ("spsa", "differences")}
    assert one["spsa"][0] != 0
    assert one["spsa"] == pytest.approx(one["differences"], rel=1e-5)
    two = {name: gradient(name, (selectin, kf0), [30.0, 100.0])
           for name in ("spsa", "differences")}
    assert two["differences"][1] == 0.0
    # the same selectin slope, up to the noise term's mean over 4 points instead of 2
    assert two["differences"][0] == pytest.approx(one["differences"][0], rel=1e-2)
    assert abs(two["spsa"][1]) == pytest.approx(abs(two["spsa"][0]), rel=1e-6)
    assert abs(two["spsa"][1]) > 0


def test_exact_losses_share_one_noise_term():
    """The exact estimators' losses at their perturbed points all weigh residuals by the same
    simulated sem (the points' mean), computed here by hand from each point's runs; with each
    point's own sem the losses differ, so the check can fail."""
    settings = fit.Settings(duration_s=0.02, seeds=(0, 1, 2), estimator="differences")
    parameter = fit.FitParameter("selectin.density_per_um2", 30.0, 1.0, 100.0)
    rows = [fit.Row(0, "target", "CD18-/-", 60.0, 0.3, 100.0, "")]
    problem = fit.Problem(rows, (parameter,), settings)
    points = jnp.log(jnp.array([[20.0], [45.0]]))
    losses, _ = fit._exact_losses(problem, points)
    runs = [problem.simulate(point, "exact") for point in points]
    sems = [float(errors[0]) for _, errors, _ in runs]
    assert sems[0] != sems[1]
    shared = np.mean(sems)
    by_hand = [(float(means[0]) - 60.0) ** 2 / (0.3**2 + shared**2) for means, _, _ in runs]
    own = [(float(means[0]) - 60.0) ** 2 / (0.3**2 + sem**2)
           for (means, _, _), sem in zip(runs, sems, strict=True)]
    assert np.asarray(losses) == pytest.approx(by_hand, rel=1e-5)
    assert not np.allclose(np.asarray(losses), own, rtol=1e-3)


class _ConstantSlopeProblem:
    """A stand-in for `fit.Problem` in `_optimise`: a wide box, and no growth."""

    def __init__(self, settings):
        self.settings, self.box = settings, (np.array([-50.0]), np.array([50.0]))


def test_learning_rate_decays_to_the_final_value():
    """Adam on a constant gradient moves each step by its learning rate (bias-corrected
    m/√v = 1, up to its ε = 1e-8), so the path's steps are the schedule: 0.2 at the first step,
    the given 0.02 at the last, a cosine between; and 0.2 throughout without a final rate."""
    settings = fit.Settings(steps=11, learning_rate=0.2, final_learning_rate=0.02)

    def constant_slope(log_values, key):
        return jnp.sum(log_values), jnp.ones_like(log_values), jnp.array(False)

    for final, expected_last in ((0.02, 0.02), (None, 0.2)):
        problem = _ConstantSlopeProblem(dataclasses.replace(settings, final_learning_rate=final))
        (_, _, path), _ = fit._optimise(problem, constant_slope, np.zeros(1), jax.random.key(0),
                                        None)
        steps = -np.diff(np.concatenate(path))
        assert steps[0] == pytest.approx(0.2, rel=1e-5)
        assert steps[-1] == pytest.approx(expected_last if final else 0.2, rel=1e-4)
        assert np.all(np.diff(steps) <= 5e-6)  # non-increasing, to float32 rounding of θ


@pytest.mark.parametrize("field, value", [("learning_rate", 0.0), ("perturbation", -0.1),
                                          ("final_learning_rate", 0.0), ("duration_s", 0.0),
                                          ("steps", 0), ("restarts", 1.5), ("seeds", ())])
def test_bad_fit_settings_are_named(field, value):
    with pytest.raises(fit.FitError, match=field):
        fit.Settings(**{field: value})


def test_cli_fit_takes_the_settings_options(tmp_path, capsys):
    """`jaxad fit` passes its settings options to the fit: a bad one is refused by name (exit
    code 2) before anything runs."""
    path = _write(tmp_path, HEADER + "a,CD18-/-,20,,,\n")
    assert main(["fit", str(path), "--quick", "--steps", "0"]) == 2
    assert "steps must be an integer ≥ 1" in capsys.readouterr().err


def test_cli_fit_writes_json_figures_and_progress(tmp_path, capsys, saved_figures):
    """`jaxad fit` as a user runs it, end to end on a short pipeline run: exit code 0, the report
    on stdout as JSON (the fitted value inside its box and inside its own 68% interval, which
    is exp(ln value ± log_sigma)), the same report in fit.json, both figures written, and one
    progress line per optimiser step on stderr."""
    import json

    path = _write(tmp_path, HEADER + "a,CD18-/-,20,2,100,\n")
    out = tmp_path / "fit"
    code = main(["fit", str(path), "--quick", "--parameter",
                 "selectin.density_per_um2:10:1000:100", "--duration", "0.005", "--seeds", "2",
                 "--steps", "2", "--restarts", "1", "--out", str(out)])
    assert code == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    fitted = report["fitted"]["selectin.density_per_um2"]
    low, high = fitted["interval_68"]
    assert 10 <= fitted["value"] <= 1000 and low <= fitted["value"] <= high
    assert np.isclose(high / low, np.exp(2 * fitted["log_sigma"]), rtol=1e-6)
    assert json.loads((out / "fit.json").read_text()) == report
    assert report["figures"] == [str(out / "velocities.png"), str(out / "loss.png")]
    # the figures show the report: measured and simulated bars, the loss at each step
    (bars,) = saved_figures["velocities.png"][1]
    (group,) = report["groups"]
    assert bars.bars == pytest.approx([group["rows"][0]["measured_um_per_s"],
                                       group["simulated_um_per_s"]])
    (loss,) = saved_figures["loss.png"][1]
    assert loss.lines[0][1] == pytest.approx(report["loss_history"])
    assert list(loss.lines[0][0]) == [1, 2]
    # one progress line per optimiser step, with that step's loss
    progress = re.findall(r"^\[jaxad fit\] start 1/1, step (\d+)/2: loss (\S+) \(\d+ s\)$",
                          captured.err, re.MULTILINE)
    assert progress == [(str(step), f"{value:.4g}")
                        for step, value in enumerate(report["loss_history"], start=1)]


def test_settings_options_replace_only_what_is_given():
    """`add_settings_options` / `settings_from_options`: an option left out keeps the base's
    value, a given one replaces it (--seeds N meaning seeds 0 … N − 1), and a bad value fails
    with the setting's name."""
    import argparse

    base = fit.Settings(duration_s=2.0, seeds=(0, 1, 2), steps=30, learning_rate=0.2)
    parser = argparse.ArgumentParser()
    fit.add_settings_options(parser, base, omit=("restarts",))
    settings = fit.settings_from_options(
        parser.parse_args(["--seeds", "5", "--estimator", "differences",
                           "--final-learning-rate", "0.02"]), base)
    assert settings == dataclasses.replace(base, seeds=(0, 1, 2, 3, 4), estimator="differences",
                                           final_learning_rate=0.02)
    assert fit.settings_from_options(parser.parse_args([]), base) == base
    with pytest.raises(SystemExit):
        parser.parse_args(["--restarts", "2"])
    with pytest.raises(fit.FitError, match="steps"):
        fit.settings_from_options(parser.parse_args(["--steps", "0"]), base)
