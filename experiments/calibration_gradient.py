"""Calibration cross-check (issue 7 item 6): the selectin bond stiffness by a gradient fit.

The grid calibration (experiments/calibration.py; docs/design/model.md "Calibration") fitted one
constant, the selectin bond's force-law stiffness σ_b, to the published points (selectin 1,
ICAM-1 0 /µm²) V/V_H = 0.60 and (10, 0) 0.04 at G = 100 1/s: σ_b = 0.73 dyn/cm, 68 % bootstrap
interval 0.68–0.78 (8 seeds × 10 s, exact kinetics). Here the same constant is fitted by
`jaxad.fit`'s optimiser (Adam in ln σ_b, clipped to a box; `jaxad.fit._optimise`) with pathwise
gradients of the smoothed model (`jaxad.differentiable`, forward mode) or, with `--estimator
spsa`, CRN-SPSA of the exact model (`jaxad.fit`), on the calibration's
own scenes (`calibration.scene_text`), from starts far from the grid's answer. Losses:

- "state": the calibration's own loss (`calibration._log_loss`): the mean squared log ratio of
  simulated to published V/V_H plus 100 × the squared log distance by which a point's mean,
  2 standard errors (over seeds) towards the boundary, leaves its published state;
- "log": the plain mean squared log ratio, without the states.

Uncertainty: Gauss–Newton on the log ratios, var(ln σ_b) = 1 / Σ_i (∂ ln r_i/∂ ln σ_b)² / s_i²
with s_i the standard error of ln r_i over seeds (the seeds' noise propagated to the fit; for
the "state" loss, whose optimum sits on the state boundary, it is indicative only).

Writes `calibration_gradient.json` under `--out` and prints it.

    python experiments/calibration_gradient.py [--quick] [--starts 0.3 2.0] [--loss state|log]
        [--out DIR] [fit settings: --seeds 4 --duration 1 --steps 15 --learning-rate 0.15
        --estimator pathwise|spsa|differences …]
"""

import argparse
import dataclasses
import functools
import json
import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import tomllib

from jaxad import differentiable, estimators, fit

sys.path.insert(0, str(Path(__file__).parent))
import calibration  # noqa: E402

POINTS = ((1.0, 0.0), (10.0, 0.0))
"""The selectin-only calibration points (selectin, ICAM-1) /µm² (`calibration.TARGETS`)."""

PARAMETER = "species.selectin.bond_stiffness_dyn_per_cm"
BOX_DYN_PER_CM = (0.04, 5.0)
"""The stiffness's plausible range (docs/design/model.md "Calibration")."""

GRID_RESULT = {"value": 0.73, "interval_68": [0.68, 0.78]}
"""The grid calibration's answer (docs/design/model.md), for the report's comparison."""


class CalibrationProblem(fit.Problem):
    """`jaxad.fit.Problem` on the calibration's points (in the general data format: one row per
    point, its densities as scene keys), with V/V_H instead of velocities and the
    calibration's loss or the plain log loss."""

    def __init__(self, start, settings, loss_name):
        document = tomllib.loads(calibration.scene_text(1.0, 0.0, settings.duration_s, {}))
        measurements = tuple(fit.Measurement(
            settings=(("species.selectin.wall_density_per_um2", selectin),
                      ("species.integrin.wall_density_per_um2", icam)),
            velocity_um_per_s=1.0, velocity_sem_um_per_s=1.0, row=number)
            for number, (selectin, icam) in enumerate(POINTS, start=1))
        super().__init__(fit.FitData(document, measurements, "<calibration points>"),
                         (fit.FitParameter(PARAMETER, start, *BOX_DYN_PER_CM),), settings)
        self.loss_name = loss_name
        self.targets = np.array([calibration.TARGETS[point] for point in POINTS])
        # V_H (µm/s) does not depend on the bond stiffness
        self.hydrodynamic = self.hydrodynamic_velocity_um_per_s()

    def ratios(self, log_values, kinetics="smoothed"):
        """Per point: mean V/V_H over seeds, its standard error, and the overflow flag."""
        simulated, overflowed = self.simulate(log_values, kinetics)
        return (simulated.velocity / self.hydrodynamic,
                simulated.velocity_sem / self.hydrodynamic, overflowed)

    def residual_loss(self, simulated, noise=None):
        """The calibration's loss (or the log loss) of per-point statistics (`jaxad.fitproblem.
        Statistics`, µm/s); the estimators call it, with `noise` their shared sems."""
        noise = simulated if noise is None else noise
        ratios = simulated.velocity / self.hydrodynamic
        errors = noise.velocity_sem / self.hydrodynamic
        if self.loss_name == "state":
            return calibration._log_loss(ratios, self.targets, jax.lax.stop_gradient(errors))
        return jnp.mean((jnp.log(ratios) - np.log(self.targets)) ** 2)


def gauss_newton_log_sigma(problem, log_value):
    """Standard error of ln σ_b from the seeds' noise (module docstring) and the ratios.

    The slopes ∂ ln r_i/∂ ln σ_b are the pathwise gradients of the smoothed model, or, for the
    exact-model estimators, central differences of the exact model with common random numbers
    at ± their perturbation (unbiased up to the curvature over that step)."""
    start = jnp.asarray([log_value], jnp.float32)
    if problem.settings.exact:
        exact = jax.jit(lambda values: problem.ratios(values, "exact")[:2])
        ratios, errors = exact(start)
        step = problem.settings.perturbation
        slope = np.asarray((jnp.log(exact(start + step)[0]) - jnp.log(exact(start - step)[0]))
                           / (2 * step))
    else:
        def log_ratios(values):
            ratios, errors, _ = problem.ratios(values)
            return jnp.log(ratios), (ratios, errors)

        jacobian, (ratios, errors) = jax.jit(
            lambda v: differentiable.jacobian(log_ratios, v))(start)
        slope = np.asarray(jacobian)[:, 0]
    log_errors = np.asarray(errors) / np.asarray(ratios)
    information = float(np.sum(slope**2 / log_errors**2))
    return 1.0 / math.sqrt(information), np.asarray(ratios), np.asarray(errors), slope


PRINT = functools.partial(print, flush=True)


def fit_from(start, settings, loss_name, progress=PRINT):
    """One gradient fit of σ_b from `start` (dyn/cm): the JSON-ready result."""
    problem = CalibrationProblem(start, settings, loss_name)

    def report(iteration, value):
        progress(f"  start {start:g}: step {iteration + 1}, loss {value:.4g}")
    (best, history, path), _ = fit._optimise(
        problem, estimators.gradient_function(problem), np.log([start]), jax.random.key(0),
        report if progress else None)
    final = float(path[-1][0])
    log_sigma, ratios, errors, slope = gauss_newton_log_sigma(problem, final)
    return {
        "start_dyn_per_cm": start,
        "final_dyn_per_cm": math.exp(final),
        "interval_68_dyn_per_cm": [math.exp(final - log_sigma), math.exp(final + log_sigma)],
        "log_sigma": log_sigma,
        "best_loss_dyn_per_cm": float(np.exp(best[1][0])),
        "best_loss": float(best[0]),
        "velocity_ratio_at_final": ratios.tolist(),
        "velocity_ratio_se_at_final": errors.tolist(),
        "dlog_ratio_dlog_stiffness": slope.tolist(),
        "loss_history": history,
        "stiffness_history_dyn_per_cm": [float(np.exp(v[0])) for v in path],
    }


DEFAULTS = fit.Settings(duration_s=1.0, seeds=tuple(range(4)), steps=15, restarts=1,
                        learning_rate=0.15, final_learning_rate=None, estimator="pathwise")
"""The fits' settings (the learning rate per unit ln σ_b; one start per `--starts` value)."""

QUICK = dataclasses.replace(DEFAULTS, duration_s=0.2, seeds=(0, 1), steps=6)
"""`--quick`: a pipeline check on this project's CPU (its numbers are not converged)."""


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="a pipeline check: 2 seeds × 0.2 s, 6 steps")
    parser.add_argument("--starts", type=float, nargs="+", default=[0.3, 2.0],
                        help="dyn/cm")
    parser.add_argument("--loss", choices=("state", "log"), default="state")
    parser.add_argument("--out", default="jaxad-output/calibration")
    fit.add_settings_options(parser, DEFAULTS, omit=("restarts",))  # a start per --starts
    arguments = parser.parse_args(argv)
    settings = fit.settings_from_options(arguments, QUICK if arguments.quick else DEFAULTS)
    result = {
        "points": [list(point) for point in POINTS],
        "targets": [calibration.TARGETS[point] for point in POINTS],
        "loss": arguments.loss, "estimator": settings.estimator,
        "seeds": len(settings.seeds), "duration_s": settings.duration_s,
        "adam_steps": settings.steps, "learning_rate": settings.learning_rate,
        "temperature": settings.temperature, "grid_calibration": GRID_RESULT,
        "fits": [fit_from(start, settings, arguments.loss) for start in arguments.starts],
    }
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "calibration_gradient.json").write_text(json.dumps(result, indent=1))
    print(json.dumps({key: value for key, value in result.items() if key != "fits"}
                     | {"fits": [{k: f[k] for k in ("start_dyn_per_cm", "final_dyn_per_cm",
                                                    "interval_68_dyn_per_cm",
                                                    "velocity_ratio_at_final")}
                                 for f in result["fits"]]}, indent=1))
    return result


if __name__ == "__main__":
    main()
