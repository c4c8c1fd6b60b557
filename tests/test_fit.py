"""Fitting (`jaxad.fit`, `jaxad fit`): the estimators, the optimiser, the command line on a
hand-written CSV, the uncertainty, and parameter recovery from exact-model targets."""

import dataclasses
import importlib.util
import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxad import estimators, fit, uncertainty
from jaxad.cli import main
from jaxad.fitproblem import statistics

SCENE = "selectin_rolling"
DENSITY = "species.selectin.wall_density_per_um2"


def _data(rows, document=None, source="<test>"):
    """FitData on a selectin-only scene at G = 100 1/s (dt 5e-5 s) from (settings, V, sem)."""
    document = document or {"scene": {"dt_s": 5e-5}, "species": {"selectin": {}}}
    return fit.FitData(document, tuple(
        fit.Measurement(settings=settings, velocity_um_per_s=v, velocity_sem_um_per_s=sem,
                        row=number)
        for number, (settings, v, sem) in enumerate(rows, start=1)), source)


def test_cli_fits_a_hand_written_general_csv(tmp_path, capsys, saved_figures):
    """`jaxad fit` as a user runs it, on a CSV written by hand (velocities against the selectin
    density at two shear rates) and a shipped scene: exit code 0, the report on stdout as JSON
    (the fitted value inside its box and inside its own 68% and 95% intervals, which are
    exp(ln value ± z log_sigma) within the box), the same report in fit.json, the data-against-
    fit figure and the loss curve written, and one progress line per optimiser step."""
    path = tmp_path / "chamber.csv"
    path.write_text("# selectin density series, two shear rates\n"
                    "species.selectin.wall_density_per_um2,flow.shear_rate_per_s,"
                    "mean_velocity_um_per_s,sem_um_per_s\n"
                    "5,100,40,4\n20,100,12,2\n5,200,70,7\n20,200,25,3\n")
    out = tmp_path / "fit"
    code = main(["fit", str(path), "--scene", SCENE, "--parameter",
                 "species.selectin.kf0_per_s:8.4:840:84", "--duration", "0.005", "--seeds", "2",
                 "--steps", "2", "--bootstrap", "20", "--out", str(out)])
    assert code == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    fitted = report["fitted"]["species.selectin.kf0_per_s"]
    assert 8.4 <= fitted["value"] <= 840
    for level, z in (("68", 1.0), ("95", uncertainty.Z_95)):
        low, high = fitted[f"interval_{level}"]
        assert low <= fitted["value"] <= high
        assert high == pytest.approx(min(840, fitted["value"] * math.exp(z * fitted["log_sigma"])),
                                     rel=1e-6)
    assert report["estimator"] == fit.DEFAULT_ESTIMATOR and report["model"] == "exact"
    assert [m["row"] for m in report["measurements"]] == [1, 2, 3, 4]
    assert json.loads((out / "fit.json").read_text()) == report
    # the data-against-fit figure draws the measured and the fitted velocities of every row
    _, (drawn,) = saved_figures["fit.png"]
    drawn_values = np.concatenate([np.asarray(y, float) for _, y, _ in drawn.lines])
    for measured in report["measurements"]:
        for key in ("measured_um_per_s", "simulated_um_per_s"):
            assert np.any(np.isclose(drawn_values, measured[key]))
    _, (loss,) = saved_figures["loss.png"]
    np.testing.assert_allclose(loss.lines[0][1], report["loss_history"])
    progress = [line for line in captured.err.splitlines() if line.startswith("[jaxad fit] ")]
    assert len(progress) == 2 and "step 2/2" in progress[-1]


def test_cli_fit_takes_the_settings_options(tmp_path, capsys):
    """A bad settings option is refused by name (exit code 2) before anything runs."""
    path = tmp_path / "data.csv"
    path.write_text("source,genotype,mean_um_per_s,sem_um_per_s,wall_shear_rate_per_s,note\n"
                    "a,CD18-/-,20,,,\n")
    assert main(["fit", str(path), "--quick", "--steps", "0"]) == 2
    assert "steps must be an integer ≥ 1" in capsys.readouterr().err


def test_default_estimator_moves_towards_the_truth_from_ten_times_off():
    """Recovery at small size with the default estimator: exact-model targets at the selectin
    k_f0 of 84 1/s (two densities, seeds 100–103, which the fit never uses), a start 10× too
    low. Within 10 Adam steps (0.1-s runs, 4 seeds) the loss falls at every step's best and the
    estimate moves more than half of the way to the truth in ln k_f0. (The fit is not asked to
    converge: 10 steps of 0.3 cover ln 10 = 2.3 only roughly.)"""
    settings = fit.Settings(duration_s=0.1, seeds=(0, 1, 2, 3), steps=10, learning_rate=0.3,
                            final_learning_rate=0.05, bootstrap=0)
    name, truth, start = "species.selectin.kf0_per_s", 84.0, 8.4
    rows = [(((DENSITY, density),), 1.0, 1.0) for density in (3.0, 10.0)]
    parameter = fit.FitParameter(name, start, 1.0, 1000.0)
    problem = fit.Problem(_data(rows), (parameter,), settings)
    # the targets: the same compiled batch, at the truth, on other seeds
    targets = problem.compiled_cells("exact", 2, seeds=(100, 101, 102, 103))(
        jnp.log(jnp.full((2, 1), truth)), jnp.float32(0.1))
    simulated = statistics(targets[0][0], targets[1][0])
    measured = [(((DENSITY, density),), float(v), float(s)) for density, v, s in zip(
        (3.0, 10.0), simulated.velocity, simulated.velocity_sem, strict=True)]
    report = fit.fit(_data(measured), (parameter,), settings)
    history = report["loss_history"]
    assert min(history[1:]) < history[0]
    estimate = report["fitted"][name]["value"]
    assert abs(math.log(estimate / truth)) < 0.5 * math.log(truth / start)


def test_gauss_newton_polish_lowers_the_loss_and_finishes_a_short_descent():
    """`jaxad.fit.polish` on the small recovery above, from 3× too low: every step it keeps
    lowers the exact loss on the fit's seeds (each checked against an independent evaluation
    of the loss at the step's point), and three steps bring the estimate more than half of the
    way to the truth in ln k_f0."""
    name, truth, start = "species.selectin.kf0_per_s", 84.0, 28.0
    settings = fit.Settings(duration_s=0.1, seeds=(0, 1, 2, 3), polish_steps=3)
    parameter = fit.FitParameter(name, start, 1.0, 1000.0)
    rows = [(((DENSITY, density),), 1.0, 1.0) for density in (3.0, 10.0)]
    problem = fit.Problem(_data(rows), (parameter,), settings)
    targets = problem.compiled_cells("exact", 2, seeds=(100, 101, 102, 103))(
        jnp.log(jnp.full((2, 1), truth)), jnp.float32(0.1))
    simulated = statistics(targets[0][0], targets[1][0])
    measured = _data([(((DENSITY, density),), float(v), float(s)) for density, v, s in zip(
        (3.0, 10.0), simulated.velocity, simulated.velocity_sem, strict=True)])
    problem = fit.Problem(measured, (parameter,), settings)
    point, _, records = fit.polish(problem, np.log([start]), settings.temperature)
    assert records and records[0]["fraction"] > 0
    for record in records:
        assert record["loss_after"] <= record["loss_before"]
    # the same compiled batch (2 points) evaluates the start and the result independently
    start_loss, final_loss = fit.losses_at(problem, np.array([np.log([start]), point]),
                                           settings.temperature)
    assert records[0]["loss_before"] == pytest.approx(start_loss, rel=1e-5)
    assert final_loss == pytest.approx(records[-1]["loss_after"], rel=1e-5)
    assert final_loss < start_loss
    assert abs(math.log(math.exp(point[0]) / truth)) < 0.5 * math.log(truth / start)


def test_exact_estimators_agree_where_one_parameter_matters_and_differences_do_not_leak():
    """Facts of the exact-model estimators (`jaxad.estimators`), on the same seeds, for two
    parameters of which the loss depends on one only (the integrin k_f0 where ICAM-1 is 0, so
    the runs at ± ln k_f0 are identical):

    - the central differences give exactly 0 for k_f0;
    - SPSA's one random direction Δ gives Δ_0² × the density's difference, the differences'
      estimate for the density up to the noise term (SPSA averages the sems of its 2 points,
      the differences of their 4, two of them at the centre's density: 1.3% on the calibrated
      model, 3% allowed), and carries it
      into k_f0: |∂L/∂ ln k_f0| = |∂L/∂ ln density| ≠ 0 exactly."""
    settings = fit.Settings(duration_s=0.02, seeds=(0, 1, 2), perturbation=0.2)
    parameters = (fit.FitParameter(DENSITY, 30.0, 1.0, 100.0),
                  fit.FitParameter("species.integrin.kf0_per_s", 100.0, 10.0, 1000.0))
    document = {"scene": {"dt_s": 5e-5},
                "species": {"selectin": {}, "integrin": {"wall_density_per_um2": 0.0}}}
    problem = fit.Problem(_data([((), 60.0, 6.0)], document), parameters, settings)
    gradients = {}
    for name in ("spsa", "differences"):
        problem.settings = dataclasses.replace(settings, estimator=name)
        function = estimators.gradient_function(problem)
        gradients[name] = np.asarray(function(jnp.log(jnp.array([30.0, 100.0])),
                                              jax.random.key(3), jnp.float32(0.1))[1])
    assert gradients["differences"][1] == 0.0 and gradients["differences"][0] != 0.0
    assert gradients["spsa"][0] == pytest.approx(gradients["differences"][0], rel=3e-2)
    assert abs(gradients["spsa"][1]) == pytest.approx(abs(gradients["spsa"][0]), rel=1e-6)


def test_exact_losses_share_one_noise_term_and_repeat_exactly():
    """The exact estimators' losses at their perturbed points all weigh residuals by the same
    simulated sem (the points' mean), computed here by hand from each point's cells; with each
    point's own sem the losses differ, so the check can fail. The same call again gives the
    same numbers bit for bit (the same seeds, the same result)."""
    settings = fit.Settings(duration_s=0.02, seeds=(0, 1, 2))
    parameter = fit.FitParameter(DENSITY, 30.0, 1.0, 100.0)
    problem = fit.Problem(_data([((), 60.0, 0.3)]), (parameter,), settings)
    points = jnp.log(jnp.array([[20.0], [45.0]]))
    losses, _ = estimators._exact_losses(problem, points)
    again, _ = estimators._exact_losses(problem, points)
    assert np.array_equal(np.asarray(losses), np.asarray(again))
    velocity = np.asarray(problem.compiled_cells("exact", 2)(points, jnp.float32(0.1))[0])[:, 0]
    means = velocity.mean(axis=1)
    sems = velocity.std(axis=1) / np.sqrt(velocity.shape[1] - 1)
    assert sems[0] != sems[1]
    shared = np.mean(sems)
    by_hand = (means - 60.0) ** 2 / (0.3**2 + shared**2)
    own = (means - 60.0) ** 2 / (0.3**2 + sems**2)
    assert np.asarray(losses) == pytest.approx(by_hand, rel=1e-5)
    assert not np.allclose(np.asarray(losses), own, rtol=1e-3)


@pytest.mark.slow
def test_exact_fit_reports_the_exact_models_velocities():
    """A fit with an exact-model estimator reports the exact model's velocities at its fitted
    point: `fit.predict` there, on the same seeds, gives them again (to float32 rounding);
    its loss is that of its own reported residuals; its curvature interval is finite."""
    settings = fit.Settings(duration_s=0.03, seeds=(0, 1, 2, 3), steps=1, perturbation=0.2,
                            bootstrap=10)
    parameter = fit.FitParameter(DENSITY, 30.0, 1.0, 100.0)
    data = _data([((("flow.shear_rate_per_s", 100.0),), 60.0, 6.0)])
    report = fit.fit(data, (parameter,), settings)
    fitted = report["fitted"][DENSITY]
    assert np.isfinite(fitted["log_sigma"])
    document = {"scene": {"dt_s": 5e-5},
                "species": {"selectin": {"wall_density_per_um2": fitted["value"]}}}
    predicted = fit.predict(_data([((("flow.shear_rate_per_s", 100.0),), 60.0, 6.0)], document),
                            settings)
    row = report["measurements"][0]
    assert row["simulated_um_per_s"] == pytest.approx(predicted[0]["simulated_um_per_s"],
                                                      rel=1e-4)
    assert report["loss"] == pytest.approx(row["standardised_residual"] ** 2, rel=1e-4)
    residual = (row["simulated_um_per_s"] - 60.0) / row["sigma_um_per_s"]
    assert row["standardised_residual"] == pytest.approx(residual, rel=1e-5)


@pytest.mark.slow
def test_straight_through_is_the_exact_loss_with_the_smoothed_jacobian():
    """The straight-through estimator's value is the exact model's loss, and its gradient is
    J_smoothedᵀ ∇_V L(V_exact), here computed independently: the smoothed means' Jacobian by
    `jax.jacfwd` and the χ²'s gradient in closed form, 2 Σ_i (V_i − V̂_i)/σ_i² J_i / N."""
    settings = fit.Settings(duration_s=0.01, seeds=(0, 1, 2), estimator="straight-through")
    parameters = (fit.FitParameter("species.selectin.kf0_per_s", 84.0, 8.4, 840.0),
                  fit.FitParameter(DENSITY, 10.0, 1.0, 100.0))
    rows = [((("flow.shear_rate_per_s", g),), v, s) for g, v, s in ((100.0, 60.0, 5.0),
                                                                     (150.0, 90.0, 8.0))]
    problem = fit.Problem(_data(rows), parameters, settings)
    log_values = jnp.asarray(problem.log_start, jnp.float32)
    value, gradient, _ = estimators.gradient_function(problem)(
        log_values, jax.random.key(0), jnp.float32(0.1))
    exact, _ = problem.simulate(log_values, "exact")
    assert float(value) == pytest.approx(float(problem.residual_loss(exact)), rel=1e-6)
    jacobian = jax.jacfwd(lambda v: problem.simulate(v, "smoothed", 0.1)[0].velocity)(log_values)
    sigma2 = problem.velocity_sem**2 + np.asarray(exact.velocity_sem) ** 2
    weights = 2 * (np.asarray(exact.velocity) - problem.velocity) / sigma2 / len(rows)
    assert np.asarray(gradient) == pytest.approx(weights @ np.asarray(jacobian), rel=1e-4)


@pytest.mark.slow
def test_control_variate_on_all_seeds_is_the_exact_jacobian():
    """With its CRN differences on every seed, the control variate's Jacobian is mean J_smooth
    + mean (J_exact − J_smooth) = mean J_exact: its gradient is ∇_V L(V_exact) · J_exact^FD, the
    smoothed model's terms cancelling (to float32 rounding)."""
    settings = fit.Settings(duration_s=0.01, seeds=(0, 1, 2), estimator="control-variate",
                            control_seeds=3, perturbation=0.1)
    parameter = fit.FitParameter("species.selectin.kf0_per_s", 84.0, 8.4, 840.0)
    rows = [((("flow.shear_rate_per_s", g),), v, s) for g, v, s in ((100.0, 60.0, 5.0),
                                                                     (150.0, 90.0, 8.0))]
    problem = fit.Problem(_data(rows), (parameter,), settings)
    log_values = jnp.asarray(problem.log_start, jnp.float32)
    _, gradient, _ = estimators.gradient_function(problem)(log_values, jax.random.key(0),
                                                           jnp.float32(0.1))
    exact, _ = problem.simulate(log_values, "exact")
    plus, _ = problem.simulate(log_values + 0.1, "exact")
    minus, _ = problem.simulate(log_values - 0.1, "exact")
    jacobian = (np.asarray(plus.velocity) - np.asarray(minus.velocity)) / 0.2
    sigma2 = problem.velocity_sem**2 + np.asarray(exact.velocity_sem) ** 2
    weights = 2 * (np.asarray(exact.velocity) - problem.velocity) / sigma2 / len(rows)
    assert float(gradient[0]) == pytest.approx(float(weights @ jacobian), rel=1e-3)


def test_annealed_temperature_cools_geometrically_to_its_final_value():
    settings = fit.Settings(steps=5, estimator="annealed", temperature=0.1,
                            final_temperature=0.001)
    temperatures = [estimators.temperature_at(settings, i) for i in range(5)]
    assert temperatures[0] == pytest.approx(0.1) and temperatures[-1] == pytest.approx(0.001)
    assert np.allclose(np.diff(np.log(temperatures)), math.log(0.01) / 4)
    assert estimators.temperature_at(dataclasses.replace(settings, estimator="pathwise"), 4) == 0.1


def test_combinations_name_the_identified_product_of_a_ridge():
    """A ridge like E10's: the data fix k_f0 · γ^-0.5 tightly and nothing else. The curvature's
    large eigenvector is that combination (exponents 1 and −0.5), identified; the other is
    flagged unidentified."""
    names = ["species.integrin.kf0_per_s", "species.integrin.gamma_angstrom"]
    direction = np.array([1.0, -0.5])
    jacobian = 20.0 * np.outer([1.0, 0.5, -0.3], direction)  # 3 rows, all along one direction
    jacobian[0] += [1e-4, 2e-4]
    found = uncertainty.combinations(jacobian.T @ jacobian, names)
    assert found[0]["identified"] and not found[1]["identified"]
    assert found[0]["exponents"][names[0]] == pytest.approx(1.0)
    assert found[0]["exponents"][names[1]] == pytest.approx(-0.5, abs=1e-4)
    assert found[0]["text"].startswith("integrin.kf0_per_s^1.00 · integrin.gamma_angstrom^-0.50 "
                                       "is identified")
    assert "NOT identified" in found[1]["text"]


class _ConstantSlopeProblem:
    """A stand-in for `fit.Problem` in `_optimise`: a wide box, and no growth."""

    def __init__(self, settings):
        self.settings, self.box = settings, (np.array([-50.0]), np.array([50.0]))


def test_learning_rate_decays_to_the_final_value():
    """Adam on a constant gradient moves each step by its learning rate (bias-corrected
    m/√v = 1, up to its ε = 1e-8), so the path's steps are the schedule: 0.2 at the first step,
    the given 0.02 at the last, a cosine between; and 0.2 throughout without a final rate."""
    settings = fit.Settings(steps=11, learning_rate=0.2, final_learning_rate=0.02)

    def constant_slope(log_values, key, temperature):
        return jnp.sum(log_values), jnp.ones_like(log_values), jnp.array(False)

    for final in (0.02, None):
        problem = _ConstantSlopeProblem(dataclasses.replace(settings, final_learning_rate=final))
        (_, _, path), _ = fit._optimise(problem, constant_slope, np.zeros(1), jax.random.key(0),
                                        None)
        steps = -np.diff(np.concatenate(path))
        assert steps[0] == pytest.approx(0.2, rel=1e-5)
        assert steps[-1] == pytest.approx(final or 0.2, rel=1e-4)
        assert np.all(np.diff(steps) <= 5e-6)  # non-increasing, to float32 rounding of θ


@pytest.mark.parametrize("field, value", [("learning_rate", 0.0), ("perturbation", -0.1),
                                          ("final_learning_rate", 0.0), ("duration_s", 0.0),
                                          ("steps", 0), ("restarts", 1.5), ("seeds", ()),
                                          ("final_temperature", 0.0), ("control_seeds", 0),
                                          ("bootstrap", -1)])
def test_bad_fit_settings_are_named(field, value):
    with pytest.raises(fit.FitError, match=field):
        fit.Settings(**{field: value})


def test_settings_options_replace_only_what_is_given():
    """`add_settings_options` / `settings_from_options`: an option left out keeps the base's
    value, a given one replaces it (--seeds N meaning seeds 0 … N − 1), and a bad value fails
    with the setting's name."""
    import argparse

    base = fit.Settings(duration_s=2.0, seeds=(0, 1, 2), steps=30, learning_rate=0.2)
    parser = argparse.ArgumentParser()
    fit.add_settings_options(parser, base, omit=("restarts",))
    settings = fit.settings_from_options(
        parser.parse_args(["--seeds", "5", "--estimator", "straight-through",
                           "--final-learning-rate", "0.05"]), base)
    assert settings == dataclasses.replace(base, seeds=(0, 1, 2, 3, 4),
                                           estimator="straight-through",
                                           final_learning_rate=0.05)
    assert fit.settings_from_options(parser.parse_args([]), base) == base
    with pytest.raises(SystemExit):
        parser.parse_args(["--restarts", "2"])
    with pytest.raises(fit.FitError, match="steps"):
        fit.settings_from_options(parser.parse_args(["--steps", "0"]), base)


def _recovery():
    path = Path(__file__).resolve().parent.parent / "experiments" / "parameter_recovery.py"
    spec = importlib.util.spec_from_file_location("parameter_recovery", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.parametrize("case", ["two", "kf0"])
def test_default_estimator_recovers_the_exact_models_parameters(case):
    """The recovery test at full length (hours on a 2-core CPU), with the default estimator and
    the default settings (2-s runs, 16 seeds, 30 Adam steps from 0.2 to 0.02): exact-model
    targets over 32 seeds the fit never sees; "two": the selectin density and the integrin k_f0
    at once from 2.5× and 10× too high; "kf0": the integrin k_f0 alone from 10× too high. Every
    fitted parameter within 15% of the truth, with the truth inside its 95% interval (a 68%
    interval misses one run in three even for a perfect fitter)."""
    result = _recovery().recover(case, fit.Settings(), target_seeds=32)
    assert result["estimator"] == fit.DEFAULT_ESTIMATOR
    for name, entry in result["recovery"].items():
        assert entry["within_tolerance"], (name, entry)
        assert entry["truth_in_interval_95"], (name, entry)


def test_overflowing_runs_grow_the_plans_then_give_up_naming_the_run():
    """`fit._without_overflow`, the one retry of every fit run: a run that overflows twice
    is rerun after two growths (each followed by the caller's rebuild), and one that always
    overflows raises after exactly `MAX_PLAN_GROWTHS` growths, naming the run."""
    class Grows:
        fit_parameters = ("a parameter",)
        grown = 0

        def grow(self):
            self.grown += 1

    problem, rebuilt, outcomes = Grows(), [], iter([True, True, False])
    result = fit._without_overflow(problem, lambda: ("ran", next(outcomes)), "a test run",
                                   lambda: rebuilt.append(problem.grown))
    assert result == "ran" and problem.grown == 2 and rebuilt == [1, 2]
    problem = Grows()
    with pytest.raises(fit.FitError, match="a test run overflowed .* narrow the parameter box"):
        fit._without_overflow(problem, lambda: (None, True), "a test run")
    assert problem.grown == fit.MAX_PLAN_GROWTHS
