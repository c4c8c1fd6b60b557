"""Scenes: a TOML description of one experiment, validated into a frozen config (layer 3).

A scene says which species exist, which optional effects are on, what is recorded, and the
physical values. `load_scene` / `parse_scene` check every key before anything runs: an unknown
key, a wrong type, a NaN, a value out of range or a dt beyond the integrator's documented limit
raises `SceneError` naming the key and the allowed range. The result is a `Scene`, whose
`static` part (a hashable `StaticConfig`) is all the compiled step depends on; the physical
values become dynamic arrays through `Scene.parameters`.

Keys, units and defaults (defaults are the table of docs/design/overview.md; `jaxad scene-keys`
prints this table): see `SCHEMA` below, made of the run settings (`SETTINGS`) and the physical
parameters, each declared once on `jaxad.state.Parameters` (`jaxad.parameters`).
`scene.dt_s` has no fixed default: a scene without it gets `default_dt_s(G, integrator)` =
min(5e-5 s, 5e-3 / G), 1.5e-2 / G for "pade", the measured 2% rule (docs/results/accuracy.md);
an explicit dt_s above the rule is run as given, with a `TimeStepWarning`. The contract:

    [scene]   duration_s, dt_s, integrator ("implicit" | "pade" | "explicit"), seed, precision
              ("float32" | "float64"), effects (list of EFFECTS), capacity, chunk_steps,
              trajectory_interval_s, kinetics ("exact" | "smoothed"), smoothing_temperature
    [flow]    shear_rate_per_s, viscosity_poise, temperature_kelvin
    [cell]    radius_um, roughness_nm, density_difference_g_per_cm3
    [wall]    roughness_nm
    [model]   preset ("calibrated" | "literal" | "previous"), depletion, on_rate, slip_form,
              capture_limit
    [bonds]   spring_constant_dyn_per_cm, rest_length_nm
    [repulsion] force_scale_pn_um, decay_length_angstrom
    [slip_on_rate] encounter_length_nm, diffusivity_um2_per_s, max_enhancement, rest_fraction
    [tether_extraction] crossover_force_pn, effective_viscosity_pn_s_per_um
    [analysis] pause_window_s, pause_threshold_um_per_s
    [species.selectin], [species.integrin] (each optional; with neither, a free sphere):
              wall_density_per_um2, cell_density_per_um2,
              limiting ("wall" | "cell"), kr0_per_s, gamma_angstrom, kf0_per_s,
              bond_stiffness_dyn_per_cm, reach_area_nm2, max_enhancement
"""

import dataclasses
import difflib
import warnings
from collections.abc import Mapping
from pathlib import Path

import jax.numpy as jnp
import tomllib

from . import parameters as declared
from .parameters import POSITIVE, SPECIES_TABLE, Key, SceneError
from .parameters import check as _check
from .parameters import describe as _describe
from .presets import (  # noqa: F401  (re-exported: the model conventions of the scene keys)
    CALIBRATED_BOND_STIFFNESS_DYN_PER_CM,
    CALIBRATED_SPECIES,
    CAPTURE_LIMITS,
    DEFAULT_EFFECTS,
    DEFAULT_PRESET,
    DEPLETION_RULES,
    EFFECTS,
    KINETICS_MODES,
    ON_RATE_CONVENTIONS,
    PRESET_CONVENTIONS,
    PRESETS,
    PREVIOUS_SPECIES,
    SLIP_FORMS,
    preset_species,
    with_preset,
)
from .state import SPECIES, Parameters, SpeciesParameters, make_parameters

DT_LIMIT_S = {"explicit": 1e-6, "implicit": 1e-4, "pade": 1e-4}
"""Largest dt (s) each integrator accepts.

- explicit Euler (the classic reference) is stable only for dt ≲ 2e-6 s / bonds (the contact
  point's tangential mobility, about 10 µm/(pN·s), times σ = 1e5 pN/µm; docs/design/overview.md),
  and, once bonds press the tips together with ~1e3 pN, for dt ≲ 2e-7 s in the normal direction
  (repulsion stiffness F0/ε² at ε ≈ 0.05 nm times the normal mobility 0.5 µm/(pN·s)). The limit
  1e-6 s admits runs with at most two bonds; use 1e-7 s with more. Beyond stability the gap guard
  (`jaxad.step.FLAG_GAP_GUARD`) flags the run, and its result is invalid.
- the linearly implicit schemes (`implicit`, `pade`) are stable at any dt; 1e-4 s keeps
  k_r dt ≤ 0.01 for the default off rates under load and the free sphere's motion per step
  below 0.05 µm, the scale over which the formation annulus and bond forces change
  (docs/results/accuracy.md).
"""

DEFAULT_DT_S = 5e-5
"""Default time step (s) at wall shear rates up to 100 1/s: the cheapest dt with every
statistic's bias under 2% with its 95% CI on the three G = 100 1/s reference scenes (rolling,
the firm/rolling boundary, firm; paired against dt 1e-6 s; the measurements are in
docs/results/accuracy.md, "Defaults"). It is the rule dt·G = 5e-3 (`DEFAULT_DT_SHEAR_PRODUCT`)
at 100 1/s, so one law covers 100–1000 1/s. Below 100 1/s the dt stays at this value (no
larger dt was checked). A millisecond is 20 steps, so the default 1-ms trajectory is sampled
exactly and a 10-s run is 200 000 steps."""

DEFAULT_DT_SHEAR_PRODUCT = 5e-3
"""Default dt × G (dimensionless) above 100 1/s: the bias is first order in the per-step motion
V_H·dt ∝ G·dt, and at G = 1000 1/s (selectin 100 /µm², 64 seeds × 1 s against dt 1e-6 s)
5e-6 s = 5e-3 / G is the largest dt with every statistic's |bias| + CI within 2%
(docs/results/accuracy.md, "High shear with 64 seeds")."""

BIAS_PER_SHEAR_PRODUCT = 0.015
"""Rough size of the V/V_H bias (fraction) per unit of dt·G / `DEFAULT_DT_SHEAR_PRODUCT`, for
`dt_above_rule`'s warning, read from the G = 1000 1/s measurements; at G = 100 1/s it
overstates (docs/results/accuracy.md, "Defaults"), so it is a guide to the order of the bias,
not a correction."""


PADE_DT_SHEAR_PRODUCT = 1.5e-2
"""Default dt × G (dimensionless) above 100 1/s for the second-order `pade` integrator
(`jaxad.integrators.Pade`): 3× `DEFAULT_DT_SHEAR_PRODUCT`, 1.5e-5 s at G = 1000 1/s, where every
statistic's |bias| + CI stays within 2% (selectin 100 /µm², 64 seeds × 1 s against pade at
dt 1e-6 s; docs/results/accuracy.md, "`pade` at high shear"). Up to 300 1/s the rule is capped
at `DEFAULT_DT_S`, the cap chosen with `implicit` at 100 1/s."""


def dt_shear_product(integrator: str = "implicit") -> float:
    """The default dt × G above 100 1/s of `integrator` (a scene's `scene.integrator`):
    `PADE_DT_SHEAR_PRODUCT` for "pade", else `DEFAULT_DT_SHEAR_PRODUCT`."""
    return PADE_DT_SHEAR_PRODUCT if integrator == "pade" else DEFAULT_DT_SHEAR_PRODUCT


def default_dt_s(shear_rate_per_s: float, integrator: str = "implicit") -> float:
    """The default time step (s) at wall shear rate G = `shear_rate_per_s` (1/s) for
    `integrator`: min(`DEFAULT_DT_S`, `dt_shear_product(integrator)` / G), the measured rule
    keeping every statistic's bias under 2% with its CI. implicit: 5e-5 s up to G = 100 1/s,
    2.5e-5 s at 200, 5e-6 s at 1000 1/s; pade: 5e-5 s up to 300 1/s, 1.5e-5 s at 1000 1/s
    (docs/results/accuracy.md, "Defaults")."""
    return min(DEFAULT_DT_S, dt_shear_product(integrator) / shear_rate_per_s)


DT_MIN_S = 1e-9
"""Smallest dt (s) a scene accepts, with either integrator. The smallest dt jaxad chooses
itself is 5e-8 s (the 2% rule, `default_dt_s`, at the largest allowed shear rate, 1e5 1/s),
and the finest the model is known to need is the explicit integrator's ~2e-7 s with many bonds
(`DT_LIMIT_S`); 1e-9 s is 50× below the former. A smaller dt resolves nothing more and only
multiplies the steps: at 1e-10 s, 10 s of one cell is 1e11 steps."""

MAX_TOTAL_STEPS = 2**31 - 1
"""Most steps one run may take, duration_s / dt_s: a cell's step counter is an int32
(`jaxad.state`), and a longer run would fail inside JAX instead of running. At the default dt
5e-5 s it allows 1e5 s, the longest duration_s."""


class TimeStepWarning(UserWarning):
    """An explicit `scene.dt_s` is larger than the measured 2% rule's (`default_dt_s`)."""


def dt_above_rule(dt_s: float, shear_rate_per_s: float, stacklevel: int = 2,
                  integrator: str = "implicit") -> bool:
    """Warn (`TimeStepWarning`) if `dt_s` (s) exceeds `default_dt_s(shear_rate_per_s,
    integrator)` (G in 1/s), naming both and the expected bias; `stacklevel` counts from the
    caller. The run is allowed: the integrator's limit (`DT_LIMIT_S`) is the only hard bound.
    Returns: whether it warned."""
    rule = default_dt_s(shear_rate_per_s, integrator)
    if dt_s <= rule * (1 + 1e-9):
        return False
    product = dt_shear_product(integrator)
    bias = BIAS_PER_SHEAR_PRODUCT * dt_s * shear_rate_per_s / product
    warnings.warn(
        f"scene.dt_s = {dt_s:g} s is above the measured 2% rule at G = {shear_rate_per_s:g} 1/s: "
        f"min({DEFAULT_DT_S:g} s, {product:g} / G) = {rule:g} s ({integrator}). Expect a V/V_H "
        f"bias of order −{100 * bias:.2g}% (docs/results/accuracy.md, \"Defaults\"); leave "
        "dt_s out to get the rule's value",
        TimeStepWarning, stacklevel=stacklevel + 1)
    return True


SETTINGS = {
    "scene": {
        "duration_s": Key(10.0, high=1e5, unit="s", doc="simulated time per run", **POSITIVE),
        "dt_s": Key(None, unit="s", doc="time step (at most 2**31 - 1 steps per run); absent: "
                    "min(5e-5 s, 5e-3 / flow.shear_rate_per_s), the measured 2% rule",
                    allowed=", ".join(f"[{DT_MIN_S:g}, {limit:g}] s ({integrator})"
                                      for integrator, limit in reversed(DT_LIMIT_S.items())),
                    **POSITIVE),
        "integrator": Key("implicit", choices=("implicit", "explicit", "pade"),
                          doc="time integrator: implicit Euler, explicit Euler, or the "
                          "second-order L-stable pade (its own dt rule, 1.5e-2 / G)"),
        "seed": Key(0, low=0, high=2**31 - 1, doc="random seed (see jaxad.simulate)"),
        "precision": Key("float32", choices=("float32", "float64"), doc="floating point type"),
        "effects": Key(list(DEFAULT_EFFECTS), choices=EFFECTS, doc="optional effects"),
        "capacity": Key(64, low=1, high=1 << 16, doc="initial bond slots per species"),
        "chunk_steps": Key(5000, low=1, high=1 << 24, doc="steps per compiled chunk"),
        "trajectory_interval_s": Key(1e-3, unit="s", doc="trajectory sampling interval",
                                     **POSITIVE),
        "kinetics": Key("exact", choices=KINETICS_MODES,
                        doc="bond kinetics: exact events, or smoothed for gradients"),
    },
    "flow": {},
    "cell": {},
    "wall": {},
    "model": {
        "preset": Key(DEFAULT_PRESET, choices=tuple(PRESETS),
                      doc="model conventions: calibrated, the source read literally, or the "
                          "previous calibrated model"),
        "depletion": Key(None, choices=DEPLETION_RULES,
                         doc="which bonds deplete the contact disk"),
        "on_rate": Key(None, choices=ON_RATE_CONVENTIONS, doc="what k_f0 is per"),
        "slip_form": Key(None, choices=SLIP_FORMS,
                         doc="form of the slip factor"),
        "capture_limit": Key(None, choices=CAPTURE_LIMITS,
                             doc="bound on a moving cell's formation rate"),
    },
    "bonds": {},
    "repulsion": {},
    "slip_on_rate": {},
    "tether_extraction": {
        "species": Key(["selectin"], choices=SPECIES,
                       doc="species whose bonds extrude tethers (docs/design/model.md)"),
    },
    "analysis": {
        "pause_window_s": Key(0.033, high=100.0, unit="s", doc="window of a pause",
                              **POSITIVE),
    },
    SPECIES_TABLE: {
        "limiting": Key("wall", choices=("wall", "cell"), doc="which side's density limits"),
    },
}
"""The scene keys that are no physical parameter: run settings, model conventions, choices and
analysis settings, table by table in the scene's table order. The physical parameters are
declared on `jaxad.state.Parameters` and `jaxad.state.SpeciesParameters` (`jaxad.parameters`)."""

SCHEMA = declared.schema(SETTINGS, Parameters, SpeciesParameters)
"""Table → key name → `Key` of every scene key: `SETTINGS` with the declared parameters."""

SPECIES_SCHEMA = SCHEMA.pop(SPECIES_TABLE)
"""The keys of each `[species.NAME]` table."""

PARAMETER_KEYS = declared.key_paths(Parameters) + declared.key_paths(SpeciesParameters)
"""Every scene key of a physical parameter (species keys as species.NAME.KEY): the keys a
fit's data column may set per row and a sweep may vary."""

SPECIES_DEFAULTS = declared.species_defaults(SpeciesParameters, SPECIES)
"""Species → key → default (scene units) of the species keys that declare one (the defaults of
docs/design/overview.md); the bond stiffness and E come from the preset (`PRESETS`)."""


@dataclasses.dataclass(frozen=True)
class StaticConfig:
    """Everything the compiled step depends on; hashable, so it keys JAX's compile cache.

    `species` is a tuple of (name, limiting side); `capacity` the bond slots per species, or
    with `species_capacities` (slots per species, in `species` order; set by
    `jaxad.simulate`'s sizing and growth through `with_capacities`) the largest of them;
    `max_formations_per_step` and `events_per_chunk` bound the formation sampler (0 means
    chosen by `jaxad.simulate`); `trajectory_stride_steps` is 0 unless "trajectory" is on;
    `pause_window_steps` the steps per pause window; `depletion`, `on_rate` and `slip_form`
    the model conventions (`DEPLETION_RULES`, `ON_RATE_CONVENTIONS`, `SLIP_FORMS`);
    `kinetics` the kinetics mode (`KINETICS_MODES`; its temperature is a runtime value,
    `jaxad.state.Parameters.smoothing_temperature`, as is the pause threshold);
    `tether_species` the species whose bonds extrude membrane tethers (effect
    "tether_extraction"; empty without it).
    """

    dt_s: float
    integrator: str
    precision: str
    effects: frozenset
    species: tuple
    capacity: int
    chunk_steps: int
    pause_window_steps: int
    trajectory_stride_steps: int = 0
    depletion: str = "contact_disk"
    on_rate: str = "per_molecule"
    slip_form: str = "one_plus_peclet"
    capture_limit: str = "none"
    max_formations_per_step: int = 1
    events_per_chunk: int = 0
    histogram_bins: int = 50
    kinetics: str = "exact"
    tether_species: tuple = ()
    species_capacities: tuple = ()

    def __post_init__(self):
        # sizes read back from JSON (a sweep's plan) come as lists; the config must be hashable
        object.__setattr__(self, "species_capacities", tuple(self.species_capacities))

    def capacity_of(self, name):
        """Bond slots of species `name`."""
        if not self.species_capacities:
            return self.capacity
        return self.species_capacities[self.species_names.index(name)]

    @property
    def capacities(self):
        """Bond slots per species name."""
        return {name: self.capacity_of(name) for name in self.species_names}

    def with_capacities(self, capacities):
        """This config with `capacities` (a dict of slots per species name, or one count for
        every species); `capacity` becomes the largest."""
        if not isinstance(capacities, dict):
            return dataclasses.replace(self, capacity=int(capacities), species_capacities=())
        slots = tuple(int(capacities[name]) for name in self.species_names)
        if len(set(slots)) <= 1:
            return dataclasses.replace(self, capacity=max(slots, default=self.capacity),
                                       species_capacities=())
        return dataclasses.replace(self, capacity=max(slots), species_capacities=slots)

    @property
    def dtype(self):
        return jnp.float64 if self.precision == "float64" else jnp.float32

    @property
    def species_names(self):
        return tuple(name for name, _ in self.species)

    def has(self, effect):
        return effect in self.effects


@dataclasses.dataclass(frozen=True)
class Scene:
    """A validated scene: run settings, the static config, and the physical values.

    `duration_s` (s); `seed` the base seed; `values` a hashable tuple of (name, value) pairs in
    code units (µm, s, pN), which `parameters()` turns into the dynamic `jaxad.state.Parameters`;
    `source` where the scene came from.
    """

    duration_s: float
    seed: int
    static: StaticConfig
    values: tuple[tuple[str, object], ...]
    source: str = "<defaults>"

    @property
    def total_steps(self) -> int:
        """Steps of one run, duration_s / dt_s rounded (at least 1)."""
        return max(1, round(self.duration_s / self.static.dt_s))

    def value_dict(self) -> dict[str, object]:
        """`values` as a dict (code units), "species" as name → {name: value}."""
        values = dict(self.values)
        values["species"] = {name: dict(fields) for name, fields in values["species"]}
        return values

    def parameters(self) -> Parameters:
        """The dynamic `jaxad.state.Parameters` of the values, in the scene's precision."""
        return make_parameters(self.value_dict(), self.static.dtype)

    def replace(self, **changes: object) -> "Scene":
        """A new `Scene` with the fields `changes` names replaced (not validated:
        `jaxad.validation.validate_scene` checks it)."""
        return dataclasses.replace(self, **changes)

    def with_static(self, **changes: object) -> "Scene":
        """A new `Scene` with the `StaticConfig` fields `changes` names replaced."""
        return dataclasses.replace(self, static=dataclasses.replace(self.static, **changes))


def _section(path, given, schema):
    if not isinstance(given, dict):
        raise SceneError(f"[{path}] must be a table")
    unknown = sorted(set(given) - set(schema))
    if unknown:
        raise SceneError(f"unknown key {path}.{unknown[0]}; allowed keys in [{path}]: "
                         + ", ".join(schema))
    return {
        name: _check(f"{path}.{name}", key, given.get(name, key.default))
        for name, key in schema.items()
        if name in given or key.default is not None
    }


def parse_scene(document: str | Mapping[str, object], source: str = "<string>") -> Scene:
    """Validate a scene given as TOML text or its parsed tables (scene units); `source` names
    it in messages and `Scene.source`. Returns: the `Scene`; `SceneError` names a bad key."""
    if isinstance(document, str):
        try:
            document = tomllib.loads(document)
        except tomllib.TOMLDecodeError as error:
            raise SceneError(f"{source}: not valid TOML: {error}") from None
        if not document:
            raise SceneError(
                f"{source}: the scene is empty (no table); a scene names at least one, "
                "such as [species.selectin] (a bond species to simulate; without any the "
                "cell is a free sphere) or [scene] with duration_s; `jaxad scene-keys` lists "
                "every key, and jaxad/scenes/two_receptor.toml is a complete example")
    # [sweep] belongs to jaxad.sweep, which validates it; a single run ignores it.
    unknown = sorted(set(document) - set(SCHEMA) - {"species", "sweep"})
    if unknown:
        raise SceneError(f"unknown table [{unknown[0]}]; allowed: "
                         + ", ".join([*SCHEMA, "species", "sweep"]))
    document = with_preset(document)
    sections = {name: _section(name, document.get(name, {}), schema)
                for name, schema in SCHEMA.items()}
    species = _species_sections(document.get("species", {}), sections, document)
    run = sections["scene"]
    run["dt_s"] = _time_step(run, sections["flow"]["shear_rate_per_s"])
    values = _physical_values(sections) + (("species", _species_values(species)),)
    return Scene(duration_s=run["duration_s"], seed=run["seed"],
                 static=_static_config(sections, species), values=values, source=source)


def _species_sections(species_tables, sections, document):
    """The checked tables of the species a scene names (name → fields), with the defaults of
    `SPECIES_DEFAULTS` and the preset's bond stiffness."""
    if not isinstance(species_tables, dict):
        raise SceneError("[species] must hold tables such as [species.selectin]")
    unknown = sorted(set(species_tables) - set(SPECIES))
    if unknown:
        raise SceneError(f"unknown species {unknown[0]!r}; allowed: " + ", ".join(SPECIES))
    species = {}
    for name in SPECIES:
        if name in species_tables:
            if not isinstance(species_tables[name], dict):
                raise SceneError(f"[species.{name}] must be a table; allowed keys: "
                                 + ", ".join(SPECIES_SCHEMA))
            fields = {**SPECIES_DEFAULTS[name], **preset_species(name, sections, document),
                      **species_tables[name]}
            species[name] = _section(f"species.{name}", fields, SPECIES_SCHEMA)
    return species


def _static_config(sections, species):
    """The `StaticConfig` of checked sections (dt already resolved) and species tables."""
    run, analysis, model = sections["scene"], sections["analysis"], sections["model"]
    effects = frozenset(run["effects"])
    return StaticConfig(
        dt_s=run["dt_s"],
        integrator=run["integrator"],
        precision=run["precision"],
        effects=effects,
        species=tuple((name, fields["limiting"]) for name, fields in species.items()),
        capacity=run["capacity"],
        chunk_steps=run["chunk_steps"],
        pause_window_steps=max(1, round(analysis["pause_window_s"] / run["dt_s"])),
        trajectory_stride_steps=(
            max(1, round(run["trajectory_interval_s"] / run["dt_s"]))
            if "trajectory" in effects else 0
        ),
        depletion=model["depletion"],
        on_rate=model["on_rate"],
        slip_form=model["slip_form"],
        capture_limit=model["capture_limit"],
        kinetics=run["kinetics"],
        tether_species=tuple(
            name for name in species if name in sections["tether_extraction"]["species"]
        ) if "tether_extraction" in effects else (),
    )


def _physical_values(sections):
    """The cell-wide physical values in code units (µm, s, pN) as (name, value) pairs."""
    return declared.code_values(Parameters, sections)


def _species_values(species):
    """Each species' physical values in code units, as nested (name, value) pairs."""
    return tuple((name, declared.code_values(SpeciesParameters, {SPECIES_TABLE: fields}))
                 for name, fields in species.items())


def _time_step(run, shear_rate_per_s):
    """The run's dt (s): `run`'s (the checked [scene] table) dt_s, with a `TimeStepWarning`
    above the rule, else `default_dt_s(shear_rate_per_s)`. `SceneError` beyond the integrator's
    limit or the duration."""
    dt = run.get("dt_s", default_dt_s(shear_rate_per_s, run["integrator"]))
    limit = DT_LIMIT_S[run["integrator"]]
    if dt > limit:
        raise SceneError(f"scene.dt_s = {dt:g} s exceeds the {run['integrator']} "
                         f"integrator's limit; allowed [{DT_MIN_S:g}, {limit:g}] s")
    if dt < DT_MIN_S:
        raise SceneError(f"scene.dt_s = {dt:g} s is below the smallest time step jaxad runs "
                         f"(jaxad.scene.DT_MIN_S); allowed [{DT_MIN_S:g}, {limit:g}] s")
    if run["duration_s"] < dt:
        raise SceneError(f"scene.duration_s = {run['duration_s']:g} s is shorter than "
                         f"scene.dt_s; allowed [{dt:g}, 1e5] s")
    check_total_steps(run["duration_s"], dt)
    if "dt_s" in run:
        dt_above_rule(dt, shear_rate_per_s, stacklevel=3, integrator=run["integrator"])
    return dt


def check_total_steps(duration_s: float, dt_s: float,
                      error: type[SceneError] = SceneError) -> int:
    """The steps of a run of `duration_s` (s) at `dt_s` (s), rounded (at least 1); raises
    `error` (a `SceneError` class) naming both and the allowed range above `MAX_TOTAL_STEPS`."""
    steps = max(1, round(duration_s / dt_s))
    if steps > MAX_TOTAL_STEPS:
        raise error(
            f"scene.duration_s / scene.dt_s = {duration_s:g} s / {dt_s:g} s = {steps:.3g} "
            f"steps, more than one run may take ({MAX_TOTAL_STEPS} = 2**31 - 1, "
            f"jaxad.scene.MAX_TOTAL_STEPS); allowed: scene.dt_s in "
            f"[{duration_s / MAX_TOTAL_STEPS:.3g}, {DT_LIMIT_S['implicit']:g}] s at this "
            f"duration, or scene.duration_s ≤ {MAX_TOTAL_STEPS * dt_s:.3g} s at this dt")
    return steps


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file, or a shipped scene by name (`shipped_scene_names`).

    Arguments: `path` a file's path or a shipped scene's name (an existing path wins).
    Returns: the `Scene`. Raises `SceneError` before anything runs; `SceneNotFoundError` (also
    a `FileNotFoundError`) lists the shipped scenes and the closest name when neither exists.
    """
    text, source = read_scene_text(path)
    return parse_scene(text, source=source)


def read_scene_text(path: str | Path) -> tuple[str, str]:
    """`(text, source)` of a scene file or a shipped scene's name `path` (`load_scene`'s
    lookup); `SceneError` for a folder, an unreadable file or one that is not UTF-8."""
    path = _scene_path(path)
    try:
        return path.read_bytes().decode("utf-8"), str(path)
    except UnicodeDecodeError as error:
        raise SceneError(f"{path}: not valid TOML (a scene file must be UTF-8): {error}") from None
    except OSError as error:  # unreadable: permissions, a special file …
        raise SceneError(f"cannot read the scene file {str(path)!r}: "
                         f"{error.strerror or error}") from None


class SceneNotFoundError(SceneError, FileNotFoundError):
    """Neither a scene file nor a shipped scene of that name exists."""


def _scene_path(text):
    """The file a scene argument names: an existing path, else the shipped scene of that name."""
    path = Path(text)
    if path.is_dir():
        raise SceneError(f"{str(text)!r} is a folder, not a scene file; give a scene TOML file "
                         "or a shipped scene's name (" + ", ".join(shipped_scene_names()) + ")")
    if path.exists():
        return path
    if example_scene_path(str(text)).exists():
        return example_scene_path(str(text))
    names = shipped_scene_names()
    closest = difflib.get_close_matches(path.stem, names, n=1)
    hint = f" Did you mean {closest[0]!r}?" if closest else ""
    raise SceneNotFoundError(
        f"no scene file {str(text)!r} and no shipped scene of that name.{hint} "
        f"Shipped scenes: {', '.join(names)}"
    )


def shipped_scene_names() -> list[str]:
    """Names of the scenes shipped with jaxad (`jaxad/scenes/*.toml`, without .toml), sorted."""
    return sorted(path.stem for path in (Path(__file__).parent / "scenes").glob("*.toml"))


def example_scene_path(name: str = "two_receptor") -> Path:
    """Path `jaxad/scenes/NAME.toml` of a scene shipped with jaxad (it may not exist)."""
    return Path(__file__).parent / "scenes" / f"{name}.toml"


def _species_defaults(name, key):
    """The default of species key `name` per species, e.g. "selectin 10, integrin 4"."""
    if key.default is not None:
        return repr(key.default)
    if name == "bond_stiffness_dyn_per_cm":
        return (", ".join(f"{species} {CALIBRATED_SPECIES[species][name]:g}"
                          for species in SPECIES)
                + " (literal preset: bonds.spring_constant_dyn_per_cm)")
    if name == "max_enhancement":
        return (", ".join(f"{species} {CALIBRATED_SPECIES[species][name]:g}"
                          for species in SPECIES)
                + " (or slip_on_rate.max_enhancement where a scene sets it; literal preset: "
                  "slip_on_rate.max_enhancement)")
    return ", ".join(f"{species} {SPECIES_DEFAULTS[species][name]:g}" for species in SPECIES)


def _preset_defaults(section, name, key):
    """The default shown for a scene key: a preset's value where the preset decides it."""
    if section == "model" and name in PRESET_CONVENTIONS:
        return ", ".join(f"{preset}: {values[name]!r}" for preset, values in PRESETS.items())
    if (section, name) == ("scene", "dt_s"):
        return f"min({DEFAULT_DT_S:g}, {DEFAULT_DT_SHEAR_PRODUCT:g} / flow.shear_rate_per_s)"
    if (section, name) == ("scene", "effects"):
        return f"{key.default!r} (literal preset: {PRESETS['literal']['effects']!r})"
    return repr(key.default)


def schema_table() -> str:
    """The scene keys as a Markdown table (key, default, allowed range, meaning).

    Species keys are listed once as `species.NAME.key`, with the default of each species.
    """
    rows = [
        f"Species (NAME): {', '.join(SPECIES)}. Each is simulated only if the scene has its "
        "[species.NAME] table; absent keys take the species' defaults below.",
        "",
        "| key | default | allowed | meaning |", "|---|---|---|---|",
    ]
    for section, schema in SCHEMA.items():
        for name, key in schema.items():
            rows.append(f"| {section}.{name} | {_preset_defaults(section, name, key)} "
                        f"| {_describe(key)} | {key.doc} |")
    for name, key in SPECIES_SCHEMA.items():
        rows.append(f"| species.NAME.{name} | {_species_defaults(name, key)} | {_describe(key)} "
                    f"| {key.doc} |")
    return "\n".join(rows)
