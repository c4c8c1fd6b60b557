"""Fits of scene keys to measured mean rolling velocities and paused fractions (layer 8).

- Data (`jaxad.fitdata`): the general format, a CSV of scene-key columns plus the measured
  mean velocity and its sem (optionally the paused fraction, a weight, a label) on a base scene
  (`load_data`); or E10's genotype rows (`load_rolling_data`), converted to it on E10's scene
  (`from_genotype_rows`).
- Model and χ² (`jaxad.fitproblem`): each row is the base scene with its keys set; rows of one
  static config run as one batch; the loss is χ² / Σ weight, σ² = sem_row² + sem_sim².
- Gradients (`jaxad.estimators`): `Settings.estimator`, by default `DEFAULT_ESTIMATOR`, CRN
  central differences of the exact model (docs/guide/fitting.md, "Choosing the estimator",
  says why).
- Optimiser: optax Adam in ln θ, clipped to each parameter's box, from `restarts` starts (the
  first at the given start, the others log-uniform in the box, seeded); its step cosine-decayed
  from `learning_rate` to `final_learning_rate`. The start and step of lowest estimator loss
  are then polished by up to `polish_steps` Gauss–Newton steps, each kept only where it lowers
  the model's loss on the fit's seeds (`polish`); the result is the reported point.
- Uncertainty (`jaxad.uncertainty`): Gauss–Newton intervals of the estimator's model (exact for
  every estimator but "pathwise" and "annealed"), identified combinations, and a linearised
  bootstrap over seeds and measurements.

Units: velocities µm/s; parameters in the scene's units.
"""

import dataclasses
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.typing import ArrayLike
from jaxtyping import Float

from . import uncertainty
from .differentiable import mean_velocity_ratio  # noqa: F401  (the documented entry point)
from .estimators import gradient_function, temperature_at
from .fitdata import (  # noqa: F401  (re-exported: the data side of `jaxad.fit`)
    DATA_PATH,
    DEFAULT_RELATIVE_ERROR,
    E10_SHEAR_RATE_PER_S,
    E10_SPECIES,
    GENOTYPE_SETTINGS,
    GENOTYPE_SPECIES,
    DataError,
    FitData,
    Measurement,
    Row,
    from_genotype_rows,
    load_data,
    load_rolling_data,
    map_rows,
)
from .fitproblem import (  # noqa: F401  (re-exported)
    FITTABLE,
    MAX_PLAN_GROWTHS,
    PLAN_HEADROOM,
    FitParameter,
    Problem,
    Statistics,
    statistics,
)
from .fitsettings import (  # noqa: F401  (re-exported: a fit's settings)
    DEFAULT_ESTIMATOR,
    ESTIMATORS,
    QUICK,
    SETTINGS_OPTIONS,
    SMOOTHED_ESTIMATORS,
    FitError,
    Settings,
    add_settings_options,
    settings_from_options,
)


def progress_printer(label: str, settings: Settings, started: float
                     ) -> Callable[[int, int, float], None]:
    """A progress callback for `fit` that prints to stderr.

    Arguments: `label` the line's prefix; `settings` the fit's (for the numbers of starts and
    steps); `started` a `time.perf_counter()` value (s).
    Returns: `progress(restart, iteration, loss)`, printing "[label] start r/R, step i/steps:
    loss L (t s)", t the wall seconds since `started`."""
    def report(restart, iteration, loss):
        print(f"[{label}] start {restart + 1}/{settings.restarts}, step {iteration + 1}/"
              f"{settings.steps}: loss {loss:.4g} ({time.perf_counter() - started:.0f} s)",
              file=sys.stderr, flush=True)
    return report


E10_PARAMETERS = (
    FitParameter("species.selectin.wall_density_per_um2", 100.0, 1.0, 3000.0),
    FitParameter("species.integrin.kf0_per_s", 100.0, 10.0, 1000.0),
    FitParameter("species.integrin.gamma_angstrom", 0.39, 0.01, 5.0),
)
"""E10's parameters: the selectin density, the integrin's k_f0 and γ."""


def as_data(data: FitData | Iterable[Row],
            species_values: Mapping[str, Mapping[str, float]] = E10_SPECIES) -> FitData:
    """A fit's data as `FitData`.

    Arguments: `data` `FitData`, or E10 rows (`Row`); `species_values` E10's species constants
    for rows (`jaxad.fitdata.from_genotype_rows`).
    Returns: `data` itself, or the rows converted on E10's scene."""
    if isinstance(data, FitData):
        return data
    return from_genotype_rows(list(data), species_values)


def _optimise(problem, gradient, start, key, progress):
    """One start's Adam run; returns ((best loss, best ln θ, its step), loss history, ln θ
    history) and the gradient function, rebuilt if an overflow grew the plans."""
    low, high = problem.box
    settings = problem.settings
    learning_rate = settings.learning_rate
    if settings.final_learning_rate is not None:
        # The update after the last evaluation is never used: the last used one is number
        # steps − 2 (from 0), where the schedule reaches the final rate.
        learning_rate = optax.cosine_decay_schedule(
            settings.learning_rate, max(settings.steps - 2, 1),
            settings.final_learning_rate / settings.learning_rate)
    optimiser = optax.adam(learning_rate)
    log_values = jnp.asarray(start, jnp.float32)
    state = optimiser.init(log_values)
    history, path, best = [], [], (np.inf, np.asarray(start), 0)

    def rebuild():  # a grown plan needs its gradient function compiled again
        nonlocal gradient
        gradient = gradient_function(problem)

    for iteration in range(settings.steps):
        key, subkey = jax.random.split(key)
        temperature = jnp.asarray(temperature_at(settings, iteration), jnp.float32)

        def evaluate(values=log_values, key=subkey, temperature=temperature):
            value, slope, overflowed = gradient(values, key, temperature)
            return (value, slope), overflowed

        value, slope = _without_overflow(problem, evaluate, "a differentiable run", rebuild)
        value = float(value)
        history.append(value)
        path.append(np.asarray(log_values))
        if value < best[0]:
            best = (value, np.asarray(log_values), iteration)
        slope = jnp.where(jnp.isfinite(slope), slope, 0.0)
        updates, state = optimiser.update(slope, state, log_values)
        log_values = jnp.clip(optax.apply_updates(log_values, updates), low, high)
        if progress:
            progress(iteration, value)
    return (best, history, path), gradient


POLISH_MAX_LOG_STEP = 1.0
"""Largest Gauss–Newton step of `polish` in any ln θ (a factor e): the linear model is trusted
no further than that."""

POLISH_TOLERANCE = 0.01
"""`polish` stops when its Gauss–Newton step is below this in every ln θ (1%)."""


def _without_overflow(problem, attempt, what, after_growth=None):
    """`attempt()` → (result, overflowed), rerun after `Problem.grow` (and `after_growth()`,
    if given) while a run overflowed its plan's sizes; returns the result. Raises `FitError`
    naming `what` once `MAX_PLAN_GROWTHS` growths did not suffice."""
    for growths in range(MAX_PLAN_GROWTHS + 1):
        result, overflowed = attempt()
        if not bool(overflowed):
            return result
        if growths < MAX_PLAN_GROWTHS:
            problem.grow()
            if after_growth is not None:
                after_growth()
    raise FitError(f"{what} overflowed its capacity even after {MAX_PLAN_GROWTHS} growths"
                   + ("; narrow the parameter box" if problem.fit_parameters else ""))


def _sensitivities(problem, log_values, temperature):
    """`uncertainty.cell_sensitivities` at ln θ in the fit's model, the plans grown while a
    run overflows."""
    def attempt():
        found = uncertainty.cell_sensitivities(problem, log_values, problem.settings.model,
                                               temperature)
        return found, found[3]
    return _without_overflow(problem, attempt, "a fit run")


def losses_at(problem: Problem, points: Float[ArrayLike, "points parameters"],
              temperature: float) -> Float[np.ndarray, " points"]:
    """The fit's model's loss at many points, in one batch, the plans grown while a run
    overflows.

    Arguments: `problem` the fit's; `points` ln θ; `temperature` the smoothed model's T (units
    of integrated hazard; unused by the exact model).
    Returns: the loss at each point, each weighed by its own simulated sems (dimensionless).
    Raises: `FitError` if a run still overflows after `MAX_PLAN_GROWTHS` growths."""
    def attempt():  # compiled once per plan version (`Problem.compiled_cells`)
        velocity, paused, overflowed = problem.compiled_cells(
            problem.settings.model, len(points))(jnp.asarray(points, jnp.float32),
                                                 jnp.float32(temperature))
        return (velocity, paused), overflowed
    velocity, paused = _without_overflow(problem, attempt, "a fit run")
    return np.array([float(problem.residual_loss(statistics(v, p)))
                     for v, p in zip(velocity, paused, strict=True)])


def polish(problem: Problem, log_values: Float[ArrayLike, " parameters"], temperature: float
           ) -> tuple[Float[np.ndarray, " parameters"], uncertainty.Sensitivities, list[dict]]:
    """Gauss–Newton steps from the optimiser's point ln θ = `log_values`, on the fit's seeds
    (common random numbers, so the loss is one function of θ).

    Each step δ = −(JᵀJ)⁺Jᵀr (`jaxad.uncertainty`), shortened to `POLISH_MAX_LOG_STEP`, is
    tried at 2P fractions 1, ½, ¼, … of itself in one batch (for the exact model the
    batch of the sensitivities' runs, so no new program is compiled), clipped to the box;
    the lowest loss is taken if it is below the point's, else polishing stops. It also stops after
    `Settings.polish_steps` steps or when δ is below `POLISH_TOLERANCE`. Adam with a decaying
    step stops short of the optimum along a shallow direction; this finishes the descent where
    the χ² is nearly quadratic.

    Arguments: `problem` the fit's; `log_values` ln θ; `temperature` the smoothed model's T.
    Returns: (ln θ, its `jaxad.uncertainty.cell_sensitivities`, one record per step tried:
    "loss_before" and "loss_after", the "fraction" taken (0: none), and the "log_step" in
    ln θ). Raises: `FitError` if a run still overflows after `MAX_PLAN_GROWTHS` growths."""
    low, high = problem.box
    point = np.asarray(log_values, np.float64)
    found = _sensitivities(problem, point, temperature)
    fractions = 0.5 ** np.arange(2 * len(point))
    records = []
    for _ in range(problem.settings.polish_steps):
        jacobian, residuals, simulated, _, _ = uncertainty.linearised(problem, found)
        step = uncertainty.gauss_newton_step(jacobian, residuals)
        step *= min(1.0, POLISH_MAX_LOG_STEP / max(np.max(np.abs(step)), 1e-30))
        if np.max(np.abs(step)) < POLISH_TOLERANCE:
            break
        loss = float(problem.residual_loss(simulated))
        trials = np.clip(point + fractions[:, None] * step, low, high)
        losses = losses_at(problem, trials, temperature)
        best = int(np.argmin(losses))
        taken = losses[best] < loss
        records.append({"loss_before": loss, "loss_after": float(min(losses[best], loss)),
                        "fraction": float(fractions[best]) if taken else 0.0,
                        "log_step": [float(x) for x in step]})
        if not taken:
            break
        point = trials[best]
        found = _sensitivities(problem, point, temperature)
    return point, found, records


def measurement_report(problem: Problem, simulated: Statistics) -> list[dict]:
    """The report's "measurements".

    Arguments: `problem` the fit's; `simulated` its cases' statistics.
    Returns: per measurement, a JSON-ready dict: where it came from ("row", "line", "label"),
    its scene keys ("settings"), its "weight", the measured and simulated mean velocities with
    their sems and σ (µm/s), the "standardised_residual", and the measured and simulated paused
    fractions where it gives one."""
    out = []
    residuals = np.asarray(problem.residuals(simulated))
    for i, m in enumerate(problem.data.measurements):
        case = problem.case_of[i]
        entry = {"row": m.row, "line": m.line, "label": m.label, "settings": dict(m.settings),
                 "weight": m.weight, "measured_um_per_s": m.velocity_um_per_s,
                 "sem_um_per_s": m.velocity_sem_um_per_s,
                 "simulated_um_per_s": float(simulated.velocity[case]),
                 "simulated_sem_um_per_s": float(simulated.velocity_sem[case]),
                 "standardised_residual": float(residuals[i])}
        entry["sigma_um_per_s"] = float(np.hypot(m.velocity_sem_um_per_s,
                                                 entry["simulated_sem_um_per_s"]))
        if m.paused_fraction is not None:
            entry.update(measured_paused_fraction=m.paused_fraction,
                         paused_fraction_sem=m.paused_fraction_sem,
                         simulated_paused_fraction=float(simulated.paused[case]),
                         simulated_paused_fraction_sem=float(simulated.paused_sem[case]))
        out.append(entry)
    return out


def fit(data: FitData | Iterable[Row],
        fit_parameters: Sequence[FitParameter] = E10_PARAMETERS, settings: Settings = Settings(),
        species_values: Mapping[str, Mapping[str, float]] = E10_SPECIES,
        progress: Callable[[int, int, float], None] | None = None) -> dict:
    """Fit scene keys to measurements (module docstring).

    Arguments: `data` `FitData`, or E10 `Row`s on E10's scene with `species_values`
    (`as_data`); `fit_parameters` the fitted `FitParameter`s; `settings` the run settings;
    `progress(restart, iteration, loss)`, if given, is called after every optimiser step.
    Returns: the report, a JSON-ready dict. Its "loss" is that of the reported point's
    simulated statistics ("measurements"), in the estimator's model ("model");
    "optimiser_loss" and "loss_history" are the estimator's values, which for the difference
    estimators are means over their perturbed points (above the loss at the point by about
    ½ L'' h² near an optimum). "fitted" holds each parameter's
    value, curvature and bootstrap intervals (68%, 95%), and whether it is identified;
    "combinations" the identified and unidentified combinations (`jaxad.uncertainty`).
    Raises: `FitError` for no parameters, a bad parameter or data (`Problem`), or a run that
    still overflows after `MAX_PLAN_GROWTHS` growths."""
    data = as_data(data, species_values)
    if not fit_parameters:
        raise FitError("name at least one parameter to fit")
    problem = Problem(data, fit_parameters, settings)
    gradient = gradient_function(problem)
    low, high = problem.box
    generator = np.random.default_rng(settings.start_seed)
    starts = [problem.log_start]
    starts += [generator.uniform(low, high) for _ in range(settings.restarts - 1)]
    outcomes = []
    for number, start in enumerate(starts):
        report = (lambda i, v, n=number: progress(n, i, v)) if progress else None
        outcome, gradient = _optimise(problem, gradient, start,
                                      jax.random.key(settings.start_seed + number), report)
        outcomes.append(outcome)
    (best_loss, best_log, best_step), history, path = min(outcomes, key=lambda o: o[0][0])
    final_temperature = temperature_at(settings, settings.steps - 1)
    polished, sensitivities, polish_record = polish(problem, best_log, final_temperature)
    analysis = uncertainty.analyse(problem, polished, settings.model, final_temperature,
                                   settings.bootstrap, settings.start_seed, sensitivities)
    simulated = analysis.pop("simulated")
    return {
        **analysis,
        "estimator": settings.estimator,
        "model": settings.model if settings.exact else f"smoothed (T = {final_temperature:g})",
        "loss": float(problem.residual_loss(simulated)),
        "optimiser_loss": float(best_loss),
        "best_step": int(best_step),
        "polish": polish_record,
        "optimiser_point": {p.name: float(np.exp(v)) for p, v in zip(
            problem.fit_parameters, best_log, strict=True)},
        "loss_history": history,
        "parameter_history": {p.name: [float(np.exp(v[i])) for v in path]
                              for i, p in enumerate(problem.fit_parameters)},
        "restart_losses": [float(outcome[0][0]) for outcome in outcomes],
        "measurements": measurement_report(problem, simulated),
        "data": data.source,
        "settings": {**dataclasses.asdict(settings), "seeds": list(settings.seeds)},
    }


def predict(data: FitData | Iterable[Row], settings: Settings = Settings(),
            species_values: Mapping[str, Mapping[str, float]] = E10_SPECIES) -> list[dict]:
    """The exact model at every measurement, no fitting.

    Arguments: `data` and `species_values` as `fit`'s; `settings` the runs' settings (its
    `seeds`, `duration_s`, `dt_s`).
    Returns: `measurement_report`'s entries: the simulated mean velocities (µm/s) with their
    sems over `settings.seeds`, beside the measured ones. Raises: `FitError` if a run still
    overflows after `MAX_PLAN_GROWTHS` growths."""
    data = as_data(data, species_values)
    problem = Problem(data, (), settings, kinetics_modes=("exact",))
    simulated = _without_overflow(
        problem, lambda: problem.simulate(jnp.zeros((0,), jnp.float32), "exact"),
        "a prediction run")
    return measurement_report(problem, simulated)
