"""A fit's model of its data (layer 8): fitted scene keys, the measured conditions as batched runs,
and the χ² of their mean statistics against the measurements.

- Fitted parameters (`FitParameter`) are scene keys, e.g. `species.integrin.kf0_per_s`, each in
  a box of the scene's units; the fit works in ln θ. E10's older names SPECIES.KEY
  (`selectin.density_per_um2` for the wall density) are accepted (`LEGACY_NAMES`).
- How a key reaches the model: every leaf of `jaxad.state.Parameters` is measured at the start
  and at 2× and ½× one key's start (`parse_scene`, so the scene's own unit conversions and
  derived values apply), and must be a power of that key, leaf ∝ θ^p (γ in Å → µm: p = 1; a
  decay length → its inverse: p = −1; the radius → the buoyant weight: p = 3). A key that
  reaches the model otherwise cannot be fitted (`FitError`). The run's parameters at ln θ are
  then leaf₀ · exp(Σ_k p_k (ln θ_k − ln θ_k,0)): exact, and differentiable.
- Cases: the distinct scenes among the measurements (rows that set the same keys to the same
  values share one). Cases with the same static config (the same dt, species, effects) form a
  group and run as one batch: `jaxad.differentiable.run_rows`, cases × seeds, the same seeds
  in every case (common random numbers).
- χ²: Σ_rows weight · [((V_sim − V)/σ_V)² + ((P_sim − P)/σ_P)² where the row gives a paused
  fraction], σ² = sem_row² + sem_sim² (the simulation's standard error over seeds, held out of
  the gradient); the loss is χ² / Σ weight (the mean over rows for unit weights).

Units: velocities µm/s, paused fractions dimensionless, parameters in the scene's units.
"""

import dataclasses
import math
import warnings
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike
from jaxtyping import Bool, Float, Int

from . import differentiable
from .fitdata import FitData, check_columns_against, column_key, with_settings
from .fitsettings import FitError, Settings
from .parameters import SceneError, describe, key_paths
from .scene import TimeStepWarning, dt_above_rule, parse_scene
from .state import SPECIES, Parameters, SpeciesParameters

FITTABLE = key_paths(Parameters, fittable_only=True) + key_paths(SpeciesParameters,
                                                                fittable_only=True)
"""The scene keys a fit may vary (species keys as species.NAME.KEY), from the parameters'
declarations (`jaxad.parameters`). A fit also checks that the key reaches the model as a power
law (`Problem`)."""


LEGACY_NAMES = {"density_per_um2": "wall_density_per_um2"}
"""E10's parameter names SPECIES.KEY, mapped to species.SPECIES.KEY (the wall density)."""


def canonical_name(name: str) -> str:
    """The scene key of a parameter name.

    Arguments: `name` a scene key, or E10's SPECIES.KEY (`LEGACY_NAMES`).
    Returns: the scene key: species.SPECIES.KEY for E10's SPECIES.KEY, else `name`."""
    species, _, key = name.partition(".")
    if species in SPECIES and key and "." not in key:
        return f"species.{species}.{LEGACY_NAMES.get(key, key)}"
    return name


@dataclasses.dataclass(frozen=True)
class FitParameter:
    """A fitted scene key `name` (E10's SPECIES.KEY is read as its scene key,
    `canonical_name`) with its start and box, 0 < low ≤ start ≤ high < ∞ (scene units).
    Raises `FitError` for a key a fit may not vary (`FITTABLE`) or a bad box."""

    name: str
    start: float
    low: float
    high: float

    def __post_init__(self):
        object.__setattr__(self, "name", canonical_name(self.name))
        parts = self.name.split(".")
        if parts[0] == "species":
            known = (len(parts) == 3 and parts[1] in SPECIES
                     and f"species.NAME.{parts[2]}" in FITTABLE)
        else:
            known = self.name in FITTABLE
        if not known:
            raise FitError(f"parameter {self.name!r} is not a fittable scene key: a numeric key "
                           "such as species.integrin.kf0_per_s or flow.shear_rate_per_s "
                           "(`jaxad scene-keys` lists them; [scene] and [analysis] keys cannot "
                           "be fitted)")
        if not 0 < self.low <= self.start <= self.high < math.inf:
            raise FitError(f"parameter {self.name}: need 0 < low ≤ start ≤ high < inf, got "
                           f"low {self.low:g}, start {self.start:g}, high {self.high:g}")


class Statistics(NamedTuple):
    """Per case, over seeds: mean velocity (µm/s) and its standard error, mean paused fraction
    and its standard error (dimensionless); each (cases,)."""

    velocity: Float[jax.Array, " cases"]
    velocity_sem: Float[jax.Array, " cases"]
    paused: Float[jax.Array, " cases"]
    paused_sem: Float[jax.Array, " cases"]


def statistics(velocity: Float[ArrayLike, "cases seeds"],
               paused: Float[ArrayLike, "cases seeds"]) -> Statistics:
    """Means and standard errors over seeds of per-cell values.

    Arguments: `velocity` (µm/s) and `paused` (paused fraction, dimensionless) per case and
    seed.
    Returns: their `Statistics`; a standard error is s / √n, s the standard deviation over
    the n seeds (ddof 1), and 0 for one seed."""
    seeds = velocity.shape[-1]
    scale = 1.0 / math.sqrt(max(seeds - 1, 1))
    return Statistics(jnp.mean(velocity, -1), jnp.std(velocity, -1) * scale,
                      jnp.mean(paused, -1), jnp.std(paused, -1) * scale)


EXACT_PAUSE_SMOOTHING_UM_PER_S = 1e-3
"""Width of the paused-window indicator in exact-model runs: a hard count to 1e-3 of the
threshold (the smoothed model's is `jaxad.differentiable.DEFAULT_PAUSE_SMOOTHING_UM_PER_S`)."""

PLAN_HEADROOM = 4.0
"""Capacity and event supply of a fit's runs, as a multiple of `jaxad.simulate`'s choice at the
starting parameters."""

PLAN_GROWTH = 4
"""Factor by which a fit grows capacity and event supply when a run overflowed (then it
recompiles and repeats the step), at most `MAX_PLAN_GROWTHS` times per fit."""

MAX_PLAN_GROWTHS = 3

POWER_LAW_RTOL = 1e-4
"""How closely a parameter leaf must follow leaf₀ (θ/θ₀)^p at ½ θ₀ (float32 leaves)."""


def _quiet_parse(document, source):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TimeStepWarning)
        return parse_scene(document, source=source)


def _leaves(scene):
    return np.array([float(leaf) for leaf in jax.tree_util.tree_leaves(scene.parameters())])


class Problem:
    """Measurements (`FitData`), fitted parameters and run settings as batched runs and a χ².

    Points are ln θ, one value per fitted parameter (θ in the scene's units); a batch of them
    is (points, parameters).
    """

    data: FitData
    settings: Settings
    fit_parameters: tuple[FitParameter, ...]
    log_start: Float[np.ndarray, " parameters"]
    """ln θ at the parameters' starts."""
    cases: tuple[tuple[tuple[str, float], ...], ...]
    """The distinct scenes among the measurements, each as its sorted (scene key, value) pairs
    (module docstring, "Cases")."""
    case_of: Int[np.ndarray, " measurements"]
    """The case (index into `cases`) of each measurement."""
    groups: list[dict]
    """One per static config: its `scene`, its `cases` (indices), the `Parameters` leaves at the
    starts `base` (cases, leaves) with their `exponents` (cases, leaves, parameters), the run
    `plans` (`jaxad.differentiable.Plan`) by kinetics mode, and the leaves' `treedef`."""
    order: Int[np.ndarray, " cases"]
    """Where each case lies in the groups' cases concatenated (`cells_at` reorders by it)."""
    modes: tuple[str, ...]
    """The kinetics modes with run plans: "smoothed", "exact"."""
    velocity: Float[np.ndarray, " measurements"]
    """Measured mean velocities (µm/s); `velocity_sem` their sems."""
    velocity_sem: Float[np.ndarray, " measurements"]
    has_paused: Bool[np.ndarray, " measurements"]
    """Whether each measurement gives a paused fraction (`paused`, sem `paused_sem`;
    dimensionless; 0 and 1 where not given)."""
    paused: Float[np.ndarray, " measurements"]
    paused_sem: Float[np.ndarray, " measurements"]
    weight: Float[np.ndarray, " measurements"]
    """Each measurement's weight in the χ²."""

    def __init__(self, data: FitData, fit_parameters: Sequence[FitParameter],
                 settings: Settings, kinetics_modes: Sequence[str] | None = None) -> None:
        """Arguments: `data` the measurements; `fit_parameters` the fitted `FitParameter`s (none
        for a prediction); `settings` the run settings (a `jaxad.fit.Settings`);
        `kinetics_modes` the run plans to build ("smoothed", "exact"; default both).
        Raises: `FitError` for no measurements, a parameter named twice, a data column or
        parameter the base scene has no key for, a box outside the key's range, or a parameter
        that changes the compiled program or does not reach the model as a power law;
        `jaxad.fitdata.DataError` for a parameter that is also a data column. Warns
        (`jaxad.scene.TimeStepWarning`) for a dt above the rule at the rows' highest shear
        rate, unless jaxad chose it (`warn_dt` false)."""
        if not data.measurements:
            raise FitError(f"{data.source}: no measurements to fit")
        self.data, self.settings = data, settings
        self.fit_parameters = tuple(fit_parameters)
        names = [p.name for p in self.fit_parameters]
        if len(set(names)) != len(names):
            raise FitError(f"a parameter is named twice: {', '.join(names)}")
        check_columns_against(data, names)
        self.log_start = np.log([p.start for p in self.fit_parameters])
        run = [("scene.duration_s", settings.duration_s)]
        if settings.dt_s is not None:
            run.append(("scene.dt_s", settings.dt_s))
        self._run = tuple(run)
        cases = {}
        self.case_of = np.array([cases.setdefault(tuple(sorted(m.settings)), len(cases))
                                 for m in data.measurements])
        self.cases = tuple(cases)
        self._check_keys()
        scenes = [self._scene(case) for case in self.cases]
        chosen_by_jaxad = settings.dt_s is not None and not getattr(settings, "warn_dt", True)
        for static in dict.fromkeys(scene.static for scene in scenes):  # one warning at most
            rates = [dict(s.values)["shear_rate_per_s"] for s in scenes if s.static == static]
            if not chosen_by_jaxad and dt_above_rule(static.dt_s, max(rates), stacklevel=2,
                                                        integrator=static.integrator):
                break
        self.groups = []
        for static in dict.fromkeys(scene.static for scene in scenes):
            members = [c for c, scene in enumerate(scenes) if scene.static == static]
            base = np.stack([_leaves(scenes[c]) for c in members])
            exponents = np.stack([self._exponents(self.cases[c], base[i], static)
                                  for i, c in enumerate(members)])
            self.groups.append(dict(
                scene=scenes[members[0]], cases=np.array(members), base=base,
                exponents=exponents, plans={},
                treedef=jax.tree_util.tree_structure(scenes[members[0]].parameters())))
        self.order = np.argsort(np.concatenate([g["cases"] for g in self.groups]))
        self.modes = tuple(kinetics_modes or ("smoothed", "exact"))
        self._compiled, self._plan_version = {}, 0
        for group in self.groups:
            start = self._parameters(group, jnp.asarray(self.log_start, jnp.float32))
            group["plans"] = {mode: differentiable.plan(group["scene"], start, kinetics=mode,
                                                        headroom=PLAN_HEADROOM)
                              for mode in self.modes}
        self._measured_arrays()

    # -- scenes and the parameter map ------------------------------------------------------

    def _scene(self, case, values=None):
        """The parsed scene of a case with the fitted keys at `values` (default the starts)."""
        values = [p.start for p in self.fit_parameters] if values is None else values
        fitted = tuple((p.name, float(v)) for p, v in zip(self.fit_parameters, values,
                                                          strict=True))
        try:
            return _quiet_parse(with_settings(self.data.document, (*case, *self._run, *fitted)),
                                f"{self.data.source}, case {dict(case)}")
        except SceneError as error:
            raise FitError(f"{self.data.source}: a measured condition with the fitted "
                           f"parameters at {dict(fitted)}: {error}") from None

    def _check_keys(self):
        """Every data column and every parameter is a key of the base scene (so that setting it
        adds no species), and every parameter's box lies inside the key's allowed range."""
        scene = _quiet_parse(with_settings(self.data.document, self._run), self.data.source)
        for column in self.data.columns:
            try:
                column_key(column, scene)
            except SceneError as error:
                raise FitError(f"{self.data.source}: data column {column}: "
                               f"{str(error).removeprefix('[sweep] ')}") from None
        for parameter in self.fit_parameters:
            try:
                key = column_key(parameter.name, scene)
            except SceneError as error:
                raise FitError(f"parameter {parameter.name}: "
                               f"{str(error).removeprefix('[sweep] ')}") from None
            low_bad = key.low is not None and (parameter.low <= key.low if key.low_open
                                               else parameter.low < key.low)
            if low_bad or (key.high is not None and parameter.high > key.high):
                raise FitError(f"parameter {parameter.name}: box [{parameter.low:g}, "
                               f"{parameter.high:g}] leaves its allowed range {describe(key)}")

    def _exponents(self, case, base, static):
        """(leaves, parameters) exponents p with leaf ∝ θ_k^p (module docstring)."""
        columns = []
        for k, parameter in enumerate(self.fit_parameters):
            probes = {}
            for factor in (2.0, 0.5):
                values = [p.start for p in self.fit_parameters]
                values[k] = parameter.start * factor
                scene = self._scene(case, values)
                if scene.static != static:
                    raise FitError(f"parameter {parameter.name} changes the compiled program "
                                   "(time step, species or sizes); it cannot be fitted")
                probes[factor] = _leaves(scene)
            with np.errstate(divide="ignore", invalid="ignore"):
                exponent = np.where(base != 0, np.log(probes[2.0] / base) / math.log(2.0), 0.0)
                predicted = base * 0.5 ** exponent
            if not (np.all(np.isfinite(exponent))
                    and np.allclose(probes[0.5], predicted, rtol=POWER_LAW_RTOL, atol=0)
                    and np.all((base != 0) | ((probes[2.0] == 0) & (probes[0.5] == 0)))):
                raise FitError(f"parameter {parameter.name} does not enter the model as a "
                               "power of itself; it cannot be fitted")
            columns.append(np.where(np.abs(exponent) < 1e-5, 0.0, exponent))
        return np.stack(columns, axis=-1) if columns else np.zeros((base.size, 0))

    def _parameters(self, group, points):
        """A group's batched `Parameters` at `points` (n, P) of ln θ: leaves (n · cases,), the
        cases of point 0 first."""
        points = jnp.asarray(points, jnp.float32)
        points = points[None] if points.ndim == 1 else points
        shift = points - jnp.asarray(self.log_start, jnp.float32)
        factor = jnp.exp(jnp.einsum("clk,nk->ncl", jnp.asarray(group["exponents"], jnp.float32),
                                    shift))
        dtype = group["scene"].static.dtype
        leaves = (jnp.asarray(group["base"], dtype)[None] * factor.astype(dtype))
        leaves = leaves.reshape(-1, group["base"].shape[1]).T
        return jax.tree_util.tree_unflatten(group["treedef"], list(leaves))

    # -- runs ------------------------------------------------------------------------------

    def cells_at(self, points: Float[ArrayLike, "points parameters"], kinetics: str = "smoothed",
                 temperature: ArrayLike | None = None, seeds: ArrayLike | None = None
                 ) -> tuple[Float[jax.Array, "points cases seeds"],
                            Float[jax.Array, "points cases seeds"], Bool[jax.Array, ""]]:
        """Per-cell statistics at many points, all in one batch per group; traceable (jit,
        differentiable in `points`).

        Arguments: `points` ln θ; `kinetics` "smoothed" or "exact" (one of `modes`);
        `temperature` the smoothed model's T (units of integrated hazard; default the
        settings'); `seeds` the seeds every case runs (default the settings').
        Returns: (velocity (µm/s), paused fraction (dimensionless), whether any run overflowed
        its sizes)."""
        seeds = self.settings.seeds if seeds is None else seeds
        seeds = seeds if isinstance(seeds, jax.Array) else jnp.asarray(np.asarray(seeds,
                                                                                 np.uint32))
        temperature = self.settings.temperature if temperature is None else temperature
        smoothing = (differentiable.DEFAULT_PAUSE_SMOOTHING_UM_PER_S if kinetics == "smoothed"
                     else EXACT_PAUSE_SMOOTHING_UM_PER_S)
        count = jnp.shape(points)[0]
        velocities, paused, overflowed = [], [], jnp.zeros((), bool)
        for group in self.groups:
            run_plan = group["plans"][kinetics]
            parameters = self._parameters(group, points)
            run = differentiable.run_rows(run_plan, parameters, seeds, temperature, smoothing)
            hydrodynamic = jax.vmap(lambda p: p.hydrodynamic_velocity_um_per_s())(parameters)
            shape = (count, len(group["cases"]), len(seeds))
            velocities.append((run.velocity_ratio * hydrodynamic[:, None]).reshape(shape))
            paused.append(run.paused_fraction.reshape(shape))
            overflowed = overflowed | jnp.any(run.overflowed(run_plan))
        return (jnp.concatenate(velocities, 1)[:, self.order],
                jnp.concatenate(paused, 1)[:, self.order], overflowed)

    def cells(self, log_values: Float[ArrayLike, " parameters"], kinetics: str = "smoothed",
              temperature: ArrayLike | None = None, seeds: ArrayLike | None = None
              ) -> tuple[Float[jax.Array, "cases seeds"], Float[jax.Array, "cases seeds"],
                         Bool[jax.Array, ""]]:
        """`cells_at` of one point.

        Arguments: `log_values` ln θ; the others as `cells_at`'s.
        Returns: (velocity (µm/s), paused fraction, overflowed)."""
        velocity, paused, overflowed = self.cells_at(jnp.asarray(log_values)[None], kinetics,
                                                     temperature, seeds)
        return velocity[0], paused[0], overflowed

    def compiled_cells(self, kinetics: str, points: int, seeds: ArrayLike | None = None
                       ) -> Callable[[ArrayLike, ArrayLike],
                                     tuple[jax.Array, jax.Array, jax.Array]]:
        """`cells_at`, jit-compiled once per (model, number of points, number of seeds, sizes)
        and kept; other seeds of the same number reuse the program.

        Arguments: `kinetics` "smoothed" or "exact"; `points` how many points a call takes;
        `seeds` the seeds (default the settings').
        Returns: (points (points, parameters) of ln θ, T) → `cells_at`'s (velocity, paused,
        overflowed)."""
        seeds = jnp.asarray(np.asarray(self.settings.seeds if seeds is None else seeds,
                                       np.uint32))
        key = (kinetics, points, len(seeds), self._plan_version)
        if key not in self._compiled:
            self._compiled[key] = jax.jit(
                lambda values, temperature, chosen: self.cells_at(values, kinetics, temperature,
                                                                  chosen))
        program = self._compiled[key]
        return lambda values, temperature: program(values, temperature, seeds)

    def simulate(self, log_values: Float[ArrayLike, " parameters"], kinetics: str = "smoothed",
                 temperature: ArrayLike | None = None, seeds: ArrayLike | None = None
                 ) -> tuple[Statistics, Bool[jax.Array, ""]]:
        """The cases' statistics over seeds at one point.

        Arguments: as `cells`'.
        Returns: (`Statistics` per case, whether any run overflowed its sizes)."""
        velocity, paused, overflowed = self.cells(log_values, kinetics, temperature, seeds)
        return statistics(velocity, paused), overflowed

    def hydrodynamic_velocity_um_per_s(self) -> Float[np.ndarray, " cases"]:
        """The free hydrodynamic velocity V_H of each case at the starts.

        Returns: (cases,) in µm/s."""
        out = np.zeros(len(self.cases))
        for group in self.groups:
            parameters = self._parameters(group, self.log_start)
            out[group["cases"]] = np.asarray(
                jax.vmap(lambda p: p.hydrodynamic_velocity_um_per_s())(parameters))
        return out

    def grow(self) -> None:
        """Rebuild every run plan with `PLAN_GROWTH` × its sizes (capacities and events), after
        an overflow; the next `compiled_cells` compiles afresh."""
        self._plan_version += 1
        for group in self.groups:
            group["plans"] = {
                mode: dataclasses.replace(
                    run_plan, static=dataclasses.replace(
                        run_plan.static,
                        events_per_chunk=PLAN_GROWTH * run_plan.static.events_per_chunk,
                    ).with_capacities({name: PLAN_GROWTH * slots for name, slots
                                       in run_plan.static.capacities.items()}))
                for mode, run_plan in group["plans"].items()}

    # -- the χ² ----------------------------------------------------------------------------

    def _measured_arrays(self):
        measurements = self.data.measurements
        self.velocity = np.array([m.velocity_um_per_s for m in measurements])
        self.velocity_sem = np.array([m.velocity_sem_um_per_s for m in measurements])
        self.has_paused = np.array([m.paused_fraction is not None for m in measurements])
        self.paused = np.array([m.paused_fraction or 0.0 for m in measurements])
        self.paused_sem = np.array([m.paused_fraction_sem or 1.0 for m in measurements])
        self.weight = np.array([m.weight for m in measurements])

    def residuals(self, simulated: Statistics, noise: Statistics | None = None
                  ) -> Float[jax.Array, " residuals"]:
        """Standardised residuals √weight (sim − measured)/σ, σ² = sem_row² + sem_sim².

        Arguments: `simulated` the cases' statistics; `noise` the statistics whose sems are
        sem_sim (default `simulated`), held out of the gradient.
        Returns: the velocity residual of every measurement, then the paused-fraction residual
        of those that give one (dimensionless)."""
        noise = jax.lax.stop_gradient(simulated if noise is None else noise)
        case = self.case_of
        root = np.sqrt(self.weight)
        velocity = root * (simulated.velocity[case] - self.velocity) / jnp.sqrt(
            self.velocity_sem**2 + noise.velocity_sem[case] ** 2)
        rows = np.flatnonzero(self.has_paused)
        paused = root[rows] * (simulated.paused[case[rows]] - self.paused[rows]) / jnp.sqrt(
            self.paused_sem[rows] ** 2 + noise.paused_sem[case[rows]] ** 2)
        return jnp.concatenate([velocity, paused])

    def residual_loss(self, simulated: Statistics, noise: Statistics | None = None
                      ) -> Float[jax.Array, ""]:
        """The loss χ² / Σ weight (module docstring).

        Arguments: as `residuals`'.
        Returns: the loss (dimensionless)."""
        return jnp.sum(self.residuals(simulated, noise) ** 2) / float(np.sum(self.weight))

    def loss(self, log_values: Float[ArrayLike, " parameters"], kinetics: str = "smoothed",
             temperature: ArrayLike | None = None, seeds: ArrayLike | None = None
             ) -> tuple[Float[jax.Array, ""], Bool[jax.Array, ""]]:
        """The loss at one point.

        Arguments: as `cells`'.
        Returns: (`residual_loss` of the point's statistics, whether any run overflowed)."""
        simulated, overflowed = self.simulate(log_values, kinetics, temperature, seeds)
        return self.residual_loss(simulated), overflowed

    @property
    def box(self) -> tuple[Float[np.ndarray, " parameters"], Float[np.ndarray, " parameters"]]:
        """(ln low, ln high) of the fitted parameters."""
        return (np.log([p.low for p in self.fit_parameters]),
                np.log([p.high for p in self.fit_parameters]))
