"""Fitting on rates, densities and stiffnesses to measured mean rolling velocities (layer 8).

- Data: a CSV in the format of `jaxad/data/in_vivo_rolling.csv` (`load_rolling_data`); a
  malformed file raises `DataError` naming the line and the column.
- Genotype → scene (`genotype_scene`): "CD18-/-" simulates selectin bonds only (no β2
  integrins); "E-selectin-/-" integrin bonds only; "wild-type" both. Rows of other genotypes
  are not used (`map_rows` says which rows are used and why not the others).
- Model: E10 of docs/results/studies.md at G = 1000 1/s (`E10_SPECIES`), overridable.
- Loss: mean over used rows of ((V_sim − V_measured)/σ)², σ² = sem² + (simulation standard
  error over seeds)², with `DEFAULT_RELATIVE_ERROR` × V_measured where the row gives no sem.
- Optimiser: optax Adam in log-parameter space, clipped to each parameter's box, from several
  starts (the first at the given start, the others log-uniform in the box, seeded); its step
  constant or cosine-decayed to `Settings.final_learning_rate`.
- Gradients: "pathwise" (smoothed kinetics, `jaxad.differentiable`; forward mode for up to
  `jaxad.differentiable.FORWARD_MODE_MAX_PARAMETERS` parameters, reverse mode beyond) or
  "spsa" (simultaneous perturbation of the exact stochastic model with common random numbers:
  the same seeds on both sides; Spall 1992, IEEE TAC 37:332; two exact runs per step whatever
  the number of parameters P) or "differences" (central differences of the exact model in each
  log-parameter in turn, with common random numbers; 2P exact runs per step, but no parameter's
  difference leaks into another's estimate, as SPSA's does: its estimate of ∂L/∂θ_k is
  ∂L/∂θ_k + Σ_{j≠k} ∂L/∂θ_j Δ_j Δ_k, whose second term has a random sign and, for a parameter the
  loss is less sensitive to than to another, dominates), chosen by `estimator`.
- Uncertainty: Gauss–Newton curvature at the optimum, cov(log θ) = (Jᵀ W J)⁺ with J = ∂V_sim/∂
  log θ (pathwise) and W = diag(1/σ²); a direction the data do not constrain is reported as
  unidentified (eigenvalue of Jᵀ W J below `IDENTIFIABLE_CURVATURE`).

Units: velocities µm/s; parameters in the scene's units (`FITTABLE`).
"""

import csv
import dataclasses
import math
import sys
import time
import warnings
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import differentiable
from .differentiable import mean_velocity_ratio  # noqa: F401  (the documented entry point)
from .scene import TimeStepWarning, parse_scene
from .units import ANGSTROM, DYN_PER_CM

DATA_PATH = Path(__file__).parent / "data" / "in_vivo_rolling.csv"
COLUMNS = ("source", "genotype", "mean_um_per_s", "sem_um_per_s", "wall_shear_rate_per_s",
           "note")

GENOTYPE_SPECIES = {
    "wild-type": ("selectin", "integrin"),
    "CD18-/-": ("selectin",),
    "E-selectin-/-": ("integrin",),
}
"""Bond species simulated for each genotype (E10): CD18-/- cells lack β2 integrins, so only
selectin bonds; E-selectin-/- mice lack the selectin, so only integrin bonds."""

E10_SHEAR_RATE_PER_S = 1000.0
E10_SPECIES = {
    "selectin": dict(gamma_angstrom=0.18, kr0_per_s=2.4, kf0_per_s=84.0),
    "integrin": dict(kr0_per_s=0.1),
}
"""E10's constants (docs/results/studies.md): E-selectin γ = 0.18 Å, k_r0 = 2.4 1/s,
k_f0 = 84 1/s; activated integrin k_r0 = 0.1 1/s; the rest the defaults of
docs/design/overview.md."""

DEFAULT_RELATIVE_ERROR = 0.2
"""σ of a row that gives no sem, as a fraction of its mean (a typical spread of in vivo mean
rolling velocities between studies of the same model, e.g. wild-type 4.8 vs 7 µm/s)."""

IDENTIFIABLE_CURVATURE = 1e-6
"""Eigenvalues of Jᵀ W J (per unit log θ squared) below this are directions the data do not
constrain."""

FITTABLE = {
    "kf0_per_s": ("unstressed_on_rate_per_s", 1.0),
    "kr0_per_s": ("unstressed_off_rate_per_s", 1.0),
    "gamma_angstrom": ("reactive_compliance_um", ANGSTROM),
    "bond_stiffness_dyn_per_cm": ("bond_spring_constant", DYN_PER_CM),
    "density_per_um2": (None, 1.0),
}
"""Fittable parameters, named SPECIES.KEY in the scene's units; density_per_um2 is the species'
limiting side's density."""


class DataError(ValueError):
    """A rolling-velocity CSV is malformed; the message names the line and the column."""


class FitError(ValueError):
    """A fit was asked for something invalid (unknown parameter, empty box, no usable rows)."""


@dataclasses.dataclass(frozen=True)
class Row:
    """One measured mean velocity (µm/s) with its sem (None if not given) and shear rate."""

    line: int
    source: str
    genotype: str
    mean_um_per_s: float
    sem_um_per_s: float | None
    wall_shear_rate_per_s: float | None
    note: str


def _number(text, path, line, column, required, positive):
    if text.strip() == "":
        if required:
            raise DataError(f"{path}: line {line}, column {column}: empty; a number is required")
        return None
    try:
        value = float(text)
    except ValueError:
        raise DataError(f"{path}: line {line}, column {column}: {text!r} is not a number") \
            from None
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        allowed = "(0, inf)" if positive else "[0, inf)"
        raise DataError(f"{path}: line {line}, column {column}: {value:g} is out of range; "
                        f"allowed {allowed}")
    return value


def load_rolling_data(path=DATA_PATH):
    """Rows of a rolling-velocity CSV (lines starting with # are comments); `DataError` if
    malformed."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as error:
        raise DataError(f"{path}: not UTF-8 text: {error}") from None
    numbered = [(number, text) for number, text in enumerate(lines, 1)
                if text.strip() and not text.lstrip().startswith("#")]
    if not numbered:
        raise DataError(f"{path}: no header line; expected columns {', '.join(COLUMNS)}")
    header_line, header_text = numbered[0]
    header = [name.strip() for name in next(csv.reader([header_text]))]
    missing = [name for name in COLUMNS if name not in header]
    if missing:
        raise DataError(f"{path}: line {header_line}, column {missing[0]}: missing from the "
                        f"header; expected columns {', '.join(COLUMNS)}")
    rows = []
    for line, text in numbered[1:]:
        fields = next(csv.reader([text]))
        if len(fields) != len(header):
            raise DataError(f"{path}: line {line}: {len(fields)} fields, the header has "
                            f"{len(header)} (column {header[min(len(fields), len(header) - 1)]})")
        record = dict(zip(header, fields, strict=True))
        if not record["genotype"].strip():
            raise DataError(f"{path}: line {line}, column genotype: empty")
        rows.append(Row(
            line=line, source=record["source"].strip(), genotype=record["genotype"].strip(),
            mean_um_per_s=_number(record["mean_um_per_s"], path, line, "mean_um_per_s",
                                  required=True, positive=True),
            sem_um_per_s=_number(record["sem_um_per_s"], path, line, "sem_um_per_s",
                                 required=False, positive=False),
            wall_shear_rate_per_s=_number(record["wall_shear_rate_per_s"], path, line,
                                          "wall_shear_rate_per_s", required=False,
                                          positive=True),
            note=record["note"].strip(),
        ))
    if not rows:
        raise DataError(f"{path}: no data rows after the header (line {header_line})")
    return rows


def map_rows(rows, genotypes=tuple(GENOTYPE_SPECIES)):
    """(used rows, {line: reason} for the rows not used)."""
    used, skipped = [], {}
    for row in rows:
        if row.genotype in genotypes:
            used.append(row)
        else:
            skipped[row.line] = (f"{row.genotype!r} maps to no scene (used: "
                                 + ", ".join(genotypes) + ")")
    return used, skipped


@dataclasses.dataclass(frozen=True)
class Settings:
    """Run settings of a fit: simulated time per cell (s), dt (s; None: the scene default at each
    group's shear rate, `jaxad.scene.default_dt_s`, 5e-6 s at E10's 1000 1/s), seeds, optimiser
    steps and restarts, Adam's learning rate (per unit log θ), the smoothing temperature, the
    estimator (`ESTIMATORS`), the exact-model estimators' perturbation (log units: SPSA's ± c
    and the central differences' ± h), the random seed of the starts, and the learning rate at
    the last step (None: constant; otherwise a cosine decay to it, Loshchilov & Hutter 2017,
    so that a fit on noisy gradients settles instead of jittering by ± the learning rate)."""

    duration_s: float = 2.0
    dt_s: float | None = None
    seeds: tuple = tuple(range(8))
    steps: int = 60
    restarts: int = 3
    learning_rate: float = 0.1
    temperature: float = differentiable.DEFAULT_TEMPERATURE
    estimator: str = "pathwise"
    perturbation: float = 0.1
    start_seed: int = 0
    final_learning_rate: float | None = None
    warn_dt: bool = True
    """Whether a `dt_s` above the measured 2% rule gives a `jaxad.scene.TimeStepWarning`:
    false for a dt that jaxad chose itself (`QUICK`'s), so that no one is warned about a
    setting they never made."""

    def __post_init__(self):
        for name in ("learning_rate", "perturbation", "duration_s"):
            if not getattr(self, name) > 0:
                raise FitError(f"fit setting {name} must be > 0, got {getattr(self, name)!r}")
        for name in ("steps", "restarts"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise FitError(f"fit setting {name} must be an integer ≥ 1, got "
                               f"{getattr(self, name)!r}")
        if self.estimator not in ESTIMATORS:
            raise FitError(f"estimator {self.estimator!r} is not one of "
                           + ", ".join(ESTIMATORS))
        if len(self.seeds) == 0:
            raise FitError("fit setting seeds must name at least one seed")
        if self.final_learning_rate is not None and not self.final_learning_rate > 0:
            raise FitError("fit setting final_learning_rate must be > 0 (or None for a "
                           f"constant learning rate), got {self.final_learning_rate!r}")

    @property
    def exact(self):
        """Whether the estimator runs the exact model (SPSA, central differences)."""
        return self.estimator in EXACT_ESTIMATORS


ESTIMATORS = ("pathwise", "spsa", "differences")
EXACT_ESTIMATORS = ("spsa", "differences")


QUICK = Settings(duration_s=0.1, dt_s=1e-5, seeds=(0, 1), steps=8, restarts=2,
                 learning_rate=0.25, warn_dt=False)
"""A smoke test of the fitting pipeline (`jaxad fit --quick`) on this project's 2-core CI, not
a fit: 8 steps on 0.1-s runs over 2 seeds are too few and too short for the optimiser to
settle, and its loss may rise, so that it returns its start, the best point it saw (in the
run reported in issue 33 the loss rose from 19 to 72). Its dt is 1e-5 s, 2× the measured 2%
rule's 5e-6 s at E10's 1000 1/s (a V/V_H bias of about −3%); jaxad chose it, so it gives no
`jaxad.scene.TimeStepWarning` (`Settings.warn_dt`). At the rule's dt the quick E10 run would
take about 2× its 2–3 minutes here."""


SETTINGS_OPTIONS = {
    "duration": ("duration_s", float, "simulated s per run"),
    "seeds": ("seeds", int, "seeds per group (0, 1, …, N − 1)"),
    "steps": ("steps", int, "optimiser steps per start"),
    "restarts": ("restarts", int, "starts (the first at the given start, the others random "
                                  "in the box)"),
    "learning_rate": ("learning_rate", float, "Adam's step per unit ln θ"),
    "final_learning_rate": ("final_learning_rate", float,
                            "Adam's step at the last step (cosine decay; default constant)"),
    "estimator": ("estimator", str, "gradient: pathwise (smoothed), spsa or differences "
                                    "(exact model, common random numbers)"),
    "perturbation": ("perturbation", float, "the exact-model estimators' ± step in ln θ"),
}
"""Command-line options of a fit's `Settings` (option dest → field, type, help)."""


def add_settings_options(parser, defaults, omit=()):
    """Add `SETTINGS_OPTIONS` but those named in `omit` to an argparse `parser`; `defaults` (a
    `Settings`) is shown in each help text, and an option left out keeps it
    (`settings_from_options`)."""
    for dest, (field, kind, text) in SETTINGS_OPTIONS.items():
        if dest in omit:
            continue
        shown = getattr(defaults, field)
        shown = len(shown) if field == "seeds" else shown
        parser.add_argument("--" + dest.replace("_", "-"), dest=dest, type=kind, default=None,
                            choices=ESTIMATORS if field == "estimator" else None,
                            help=text + ("" if shown is None else f" (default {shown})"))


def settings_from_options(arguments, base):
    """`base` (a `Settings`) with the fields given on the command line replaced."""
    given = {field: getattr(arguments, dest) for dest, (field, _, _) in SETTINGS_OPTIONS.items()
             if getattr(arguments, dest, None) is not None}
    if "seeds" in given:
        given["seeds"] = tuple(range(given["seeds"]))
    return dataclasses.replace(base, **given)


def progress_printer(label, settings, started):
    """A `fit` progress callback printing "[label] start r/R, step i/steps: loss L (t s)" to
    stderr, t in wall seconds since `started` (a `time.perf_counter()` value)."""
    def report(restart, iteration, loss):
        print(f"[{label}] start {restart + 1}/{settings.restarts}, step {iteration + 1}/"
              f"{settings.steps}: loss {loss:.4g} ({time.perf_counter() - started:.0f} s)",
              file=sys.stderr, flush=True)
    return report


def genotype_scene(genotype, shear_rate_per_s=E10_SHEAR_RATE_PER_S, settings=Settings(),
                   species_values=E10_SPECIES):
    """The scene of one genotype (`GENOTYPE_SPECIES`) at `shear_rate_per_s`."""
    if genotype not in GENOTYPE_SPECIES:
        raise FitError(f"genotype {genotype!r} maps to no scene; allowed: "
                       + ", ".join(GENOTYPE_SPECIES))
    run = {"duration_s": settings.duration_s}
    if settings.dt_s is not None:
        run["dt_s"] = settings.dt_s
    document = {
        "scene": run,
        "flow": {"shear_rate_per_s": shear_rate_per_s},
        "species": {name: dict(species_values.get(name, {}))
                    for name in GENOTYPE_SPECIES[genotype]},
    }
    with warnings.catch_warnings():
        if not settings.warn_dt:
            warnings.simplefilter("ignore", TimeStepWarning)
        return parse_scene(document, source=f"<{genotype} at G = {shear_rate_per_s:g} 1/s>")


@dataclasses.dataclass(frozen=True)
class FitParameter:
    """A fitted parameter SPECIES.KEY (`FITTABLE`) with its start and box (scene units)."""

    name: str
    start: float
    low: float
    high: float

    def __post_init__(self):
        species, _, key = self.name.partition(".")
        if species not in ("selectin", "integrin") or key not in FITTABLE:
            raise FitError(f"parameter {self.name!r} is not SPECIES.KEY with SPECIES selectin or"
                           f" integrin and KEY one of {', '.join(FITTABLE)}")
        if not 0 < self.low <= self.start <= self.high < math.inf:
            raise FitError(f"parameter {self.name}: need 0 < low ≤ start ≤ high < inf, got "
                           f"low {self.low:g}, start {self.start:g}, high {self.high:g}")


E10_PARAMETERS = (
    FitParameter("selectin.density_per_um2", 100.0, 1.0, 3000.0),
    FitParameter("integrin.kf0_per_s", 100.0, 10.0, 1000.0),
    FitParameter("integrin.gamma_angstrom", 0.39, 0.01, 5.0),
)


def set_parameter(scene, parameters, name, value):
    """`parameters` with SPECIES.KEY set to `value` (scene units); unchanged when the scene
    does not simulate SPECIES."""
    species, _, key = name.partition(".")
    if species not in parameters.species:
        return parameters
    field, unit = FITTABLE[key]
    if field is None:
        field = f"{dict(scene.static.species)[species]}_density_per_um2"
    return eqx.tree_at(lambda p: getattr(p.species[species], field), parameters,
                       jnp.asarray(value * unit, scene.static.dtype))


PLAN_HEADROOM = 4.0
"""Capacity and event supply of a fit's runs, as a multiple of `jaxad.simulate`'s choice at the
starting parameters."""

PLAN_GROWTH = 4
"""Factor by which a fit grows capacity and event supply when a run overflowed (then it
recompiles and repeats the step), at most `MAX_PLAN_GROWTHS` times per fit."""

MAX_PLAN_GROWTHS = 3


class Problem:
    """The rows grouped by (genotype, shear rate), each with its scene and run plan."""

    def __init__(self, rows, fit_parameters, settings=Settings(), species_values=E10_SPECIES,
                 kinetics_modes=None):
        """`kinetics_modes`: which run plans to build ("smoothed" for pathwise gradients,
        "exact" for SPSA and predictions); by default what the estimator needs."""
        if not rows:
            raise FitError("no usable data rows (genotypes: " + ", ".join(GENOTYPE_SPECIES) + ")")
        self.rows, self.fit_parameters, self.settings = rows, tuple(fit_parameters), settings
        modes = kinetics_modes or (("smoothed", "exact") if settings.exact else ("smoothed",))
        keys = sorted({(row.genotype, row.wall_shear_rate_per_s or E10_SHEAR_RATE_PER_S)
                       for row in rows})
        self.groups = []
        for genotype, shear_rate in keys:
            scene = genotype_scene(genotype, shear_rate, settings, species_values)
            plans = {mode: self._plan(scene, mode, PLAN_HEADROOM) for mode in modes}
            members = [i for i, row in enumerate(rows)
                       if (row.genotype, row.wall_shear_rate_per_s or E10_SHEAR_RATE_PER_S)
                       == (genotype, shear_rate)]
            self.groups.append(dict(genotype=genotype, shear_rate=shear_rate, scene=scene,
                                    plans=plans, rows=members))
        self.measured = np.array([row.mean_um_per_s for row in rows])
        self.sem = np.array([row.sem_um_per_s if row.sem_um_per_s is not None
                             else DEFAULT_RELATIVE_ERROR * row.mean_um_per_s for row in rows])

    def _plan(self, scene, mode, headroom):
        """A run plan sized at the fitted parameters' starts (`jaxad.differentiable.plan`)."""
        parameters = scene.parameters()
        for parameter in self.fit_parameters:
            parameters = set_parameter(scene, parameters, parameter.name, parameter.start)
        return differentiable.plan(scene, parameters, kinetics=mode, headroom=headroom)

    def grow(self):
        """Rebuild every run plan with `PLAN_GROWTH` × its headroom, after an overflow."""
        for group in self.groups:
            group["plans"] = {
                mode: dataclasses.replace(
                    run_plan, static=dataclasses.replace(
                        run_plan.static,
                        events_per_chunk=PLAN_GROWTH * run_plan.static.events_per_chunk,
                    ).with_capacities({name: PLAN_GROWTH * slots for name, slots
                                       in run_plan.static.capacities.items()}))
                for mode, run_plan in group["plans"].items()}

    def simulate(self, log_values, kinetics="smoothed"):
        """Per group: (mean V over seeds, its standard error over seeds) in µm/s, and whether
        any run overflowed its sizes."""
        means, errors, overflowed = [], [], False
        for group in self.groups:
            scene, run_plan = group["scene"], group["plans"][kinetics]
            parameters = scene.parameters()
            for parameter, log_value in zip(self.fit_parameters, log_values, strict=True):
                parameters = set_parameter(scene, parameters, parameter.name,
                                           jnp.exp(log_value))
            run = differentiable.run_cells(run_plan, parameters, self.settings.seeds,
                                           self.settings.temperature)
            velocity = run.velocity_ratio * parameters.hydrodynamic_velocity_um_per_s()
            means.append(jnp.mean(velocity))
            errors.append(jnp.std(velocity) / math.sqrt(max(len(self.settings.seeds) - 1, 1)))
            overflowed = overflowed | jnp.any(run.overflowed(run_plan))
        return jnp.stack(means), jnp.stack(errors), overflowed

    def loss(self, log_values, kinetics="smoothed"):
        """Mean squared standardised residual over rows, and the overflow flag."""
        means, errors, overflowed = self.simulate(log_values, kinetics)
        return self.residual_loss(means, errors), overflowed

    def residual_loss(self, means, errors):
        """Mean over rows of ((V_sim − V_measured)/σ)² from each group's simulated mean and sem
        over seeds (µm/s), σ² = sem_row² + sem_sim² (the sim's part without a gradient)."""
        simulated = jnp.stack([means[g] for g, group in enumerate(self.groups)
                               for _ in group["rows"]])
        measured = np.concatenate([self.measured[group["rows"]] for group in self.groups])
        sem = np.concatenate([self.sem[group["rows"]] for group in self.groups])
        noise = jnp.stack([errors[g] for g, group in enumerate(self.groups)
                           for _ in group["rows"]])
        variance = sem**2 + jax.lax.stop_gradient(noise) ** 2
        return jnp.mean((simulated - measured) ** 2 / variance)

    def report(self, means, errors):
        """Per group: genotype, shear rate, the dt used (s), simulated V ± sem (µm/s) and its
        measured rows."""
        return [{"genotype": group["genotype"], "shear_rate_per_s": group["shear_rate"],
                 "dt_s": group["scene"].static.dt_s,
                 "simulated_um_per_s": float(means[g]),
                 "simulated_sem_um_per_s": float(errors[g]),
                 "rows": [{"line": self.rows[i].line, "source": self.rows[i].source,
                           "measured_um_per_s": self.rows[i].mean_um_per_s,
                           "sigma_um_per_s": float(self.sem[i])} for i in group["rows"]]}
                for g, group in enumerate(self.groups)]

    @property
    def box(self):
        return (np.log([p.low for p in self.fit_parameters]),
                np.log([p.high for p in self.fit_parameters]))


def central_differences(function, values, step):
    """(f(θ + h eᵢ) − f(θ − h eᵢ)) / 2h for each coordinate i, stacked on the last axis;
    `function` returns an array (or a scalar)."""
    offsets = step * jnp.eye(len(values), dtype=values.dtype)
    return jnp.stack([(function(values + offset) - function(values - offset)) / (2 * step)
                      for offset in offsets], axis=-1)


def _exact_losses(problem, points):
    """The exact model's loss at each of `points` (log θ), all with one noise term: each
    group's simulated sem averaged over the points, and whether any run overflowed.

    The loss weighs a residual by 1/(sem_row² + sem_sim²). Were each point to use its own
    sem_sim, a difference of losses would also measure how the seeds' spread changes with θ,
    and where sem_sim dominates (a row measured to ± 0.3 µm/s against a simulated ± 2) the
    optimiser would seek a wider spread, not a better fit. The pathwise estimator holds the
    noise with a stop-gradient for the same reason."""
    runs = [problem.simulate(point, "exact") for point in points]
    noise = sum(errors for _, errors, _ in runs) / len(runs)
    losses = jnp.stack([problem.residual_loss(means, noise) for means, _, _ in runs])
    return losses, jnp.any(jnp.stack([overflowed for _, _, overflowed in runs]))


def _gradient_function(problem):
    """(log θ, key) → (loss, gradient, overflowed) for the problem's estimator, jitted. The
    exact-model estimators report the mean of their perturbed losses as the loss."""
    estimator, step = problem.settings.estimator, problem.settings.perturbation
    if estimator == "pathwise":
        def pathwise(log_values, key):
            del key
            return differentiable.value_and_gradient(problem.loss, log_values)
        return jax.jit(pathwise)

    def exact(log_values, key):
        if estimator == "differences":
            directions = jnp.eye(len(log_values), dtype=log_values.dtype)
        else:  # one random ±1 direction (Spall 1992)
            directions = jax.random.rademacher(key, (1, len(log_values)), log_values.dtype)
        points = jnp.concatenate([log_values + step * directions,
                                  log_values - step * directions])
        losses, overflowed = _exact_losses(problem, points)
        slopes = (losses[:len(directions)] - losses[len(directions):]) / (2 * step)
        # differences: slope i is ∂L/∂θ_i; SPSA: the one slope times each Δ_i (1/Δ_i = Δ_i)
        gradient = slopes @ directions
        return jnp.mean(losses), gradient, overflowed
    return jax.jit(exact)


def _optimise(problem, gradient_function, start, key, progress):
    """One start's Adam run; returns ((best loss, best log θ), loss history, log θ history)
    and the gradient function, rebuilt if an overflow grew the plans."""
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
    history, path, best = [], [], (np.inf, np.asarray(start))
    for iteration in range(problem.settings.steps):
        key, subkey = jax.random.split(key)
        value, gradient, overflowed = gradient_function(log_values, subkey)
        growths = 0
        while bool(overflowed):
            if growths == MAX_PLAN_GROWTHS:
                raise FitError("a differentiable run overflowed its capacity even after "
                               f"{MAX_PLAN_GROWTHS} growths; narrow the parameter box")
            problem.grow()
            growths += 1
            gradient_function = _gradient_function(problem)
            value, gradient, overflowed = gradient_function(log_values, subkey)
        value = float(value)
        history.append(value)
        path.append(np.asarray(log_values))
        if value < best[0]:
            best = (value, np.asarray(log_values))
        gradient = jnp.where(jnp.isfinite(gradient), gradient, 0.0)
        updates, state = optimiser.update(gradient, state, log_values)
        log_values = jnp.clip(optax.apply_updates(log_values, updates), low, high)
        if progress:
            progress(iteration, value)
    return (best, history, path), gradient_function


def _curvature(problem, log_values):
    """At `log_values`: the Gauss–Newton covariance of log θ, pinv(JᵀWJ), its information's
    eigenvalues, and the simulated means and sems per group.

    The model is the estimator's: a pathwise fit differentiates the smoothed model (one
    compiled pass); an exact-model fit (SPSA, differences) takes the exact model's means and
    central differences of them over ± `perturbation` in each log-parameter, on the fit's seeds
    (common random numbers), so that its interval and simulated means belong to the model it
    fitted."""
    def simulated(values, kinetics="smoothed"):
        means, errors, _ = problem.simulate(values, kinetics)
        per_row = jnp.stack([means[g] for g, group in enumerate(problem.groups)
                             for _ in group["rows"]])
        return per_row, (means, errors)

    values = jnp.asarray(log_values, jnp.float32)
    if problem.settings.exact:
        exact = jax.jit(lambda v: simulated(v, "exact"))
        _, (means, errors) = exact(values)
        jacobian = central_differences(lambda v: exact(v)[0], values,
                                       problem.settings.perturbation)
    else:
        jacobian, (means, errors) = jax.jit(lambda v: differentiable.jacobian(simulated, v))(
            values)
    jacobian = np.asarray(jacobian, np.float64)
    noise = np.concatenate([np.full(len(group["rows"]), float(errors[g]))
                            for g, group in enumerate(problem.groups)])
    sem = np.concatenate([problem.sem[group["rows"]] for group in problem.groups])
    weights = 1.0 / (sem**2 + noise**2)
    information = jacobian.T @ (weights[:, None] * jacobian)
    return np.linalg.pinv(information), np.linalg.eigvalsh(information), means, errors


def fit(rows, fit_parameters=E10_PARAMETERS, settings=Settings(), species_values=E10_SPECIES,
        progress=None):
    """Fit `fit_parameters` to the used `rows`; returns a JSON-ready dict (see module doc).

    Its "loss" is that of the reported point's simulated means ("groups"); "optimiser_loss" and
    "loss_history" are the estimator's values, which for the exact-model estimators are means
    over their perturbed points, so above the loss at the point by about ½ L'' h² near an
    optimum.

    `progress(restart, iteration, loss)` is called after every optimiser step if given."""
    used, skipped = map_rows(rows)
    problem = Problem(used, fit_parameters, settings, species_values)
    gradient_function = _gradient_function(problem)
    low, high = problem.box
    generator = np.random.default_rng(settings.start_seed)
    starts = [np.log([p.start for p in problem.fit_parameters])]
    starts += [generator.uniform(low, high) for _ in range(settings.restarts - 1)]
    outcomes = []
    for number, start in enumerate(starts):
        report = (lambda i, v, n=number: progress(n, i, v)) if progress else None
        outcome, gradient_function = _optimise(problem, gradient_function, start,
                                               jax.random.key(settings.start_seed + number),
                                               report)
        outcomes.append(outcome)
    (best_loss, best_log), history, path = min(outcomes, key=lambda outcome: outcome[0][0])
    covariance, eigenvalues, means, errors = _curvature(problem, best_log)
    log_sigma = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    identified = eigenvalues.min() > IDENTIFIABLE_CURVATURE if len(eigenvalues) else True
    fitted = {
        p.name: {"value": float(np.exp(v)), "log_sigma": float(s),
                 "interval_68": [float(np.exp(v - s)), float(np.exp(v + s))],
                 "box": [p.low, p.high]}
        for p, v, s in zip(problem.fit_parameters, best_log, log_sigma, strict=True)
    }
    return {
        "fitted": fitted,
        "identified": bool(identified),
        "curvature_eigenvalues": [float(e) for e in eigenvalues],
        "loss": float(problem.residual_loss(means, errors)),
        "optimiser_loss": float(best_loss),
        "loss_history": history,
        "parameter_history": {p.name: [float(np.exp(v[i])) for v in path]
                              for i, p in enumerate(problem.fit_parameters)},
        "restart_losses": [float(outcome[0][0]) for outcome in outcomes],
        "groups": problem.report(means, errors),
        "rows_not_used": {str(line): reason for line, reason in skipped.items()},
        "settings": {**dataclasses.asdict(settings), "seeds": list(settings.seeds)},
    }


def predict(rows, settings=Settings(), species_values=E10_SPECIES):
    """Simulated mean velocities (µm/s, with sem over seeds) of the used `rows`' groups at
    `species_values` with exact kinetics, no fitting: a list of dicts per (genotype, shear
    rate) group."""
    used, _ = map_rows(rows)
    problem = Problem(used, (), settings, species_values, kinetics_modes=("exact",))
    for _ in range(MAX_PLAN_GROWTHS + 1):
        means, errors, overflowed = problem.simulate(jnp.zeros((0,), jnp.float32), "exact")
        if not bool(overflowed):
            break
        problem.grow()
    else:
        raise FitError("a prediction run overflowed its capacity even after "
                       f"{MAX_PLAN_GROWTHS} growths")
    return problem.report(means, errors)
