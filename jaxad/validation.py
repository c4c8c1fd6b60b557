"""Checks of input that bypasses the scene file (layer 3, beside `jaxad.scene`).

A scene file is validated key by key when it is parsed (`jaxad.scene.parse_scene`). A
`jaxad.state.Parameters` built or edited in Python, or a `Scene` changed with `replace` /
`with_static`, is checked here before `jaxad.simulate` runs anything:

- `validate_parameters(parameters)`: every leaf finite and inside its allowed range, in code
  units. The ranges are the scene keys' ranges (`jaxad.scene.SCHEMA`) converted into the units
  of the `Parameters` field, so a scene and its Parameters accept the same values;
- `validate_scene(scene)`: the run settings a `Scene` object carries (duration, dt within
  [`jaxad.scene.DT_MIN_S`, the integrator's limit], at most `jaxad.scene.MAX_TOTAL_STEPS`
  steps, capacity, chunk length, seed).

Both raise `ParameterError` (a `SceneError`, hence a `ValueError`; the CLI's exit code 2) naming
the item, the offending cell of a batch and the allowed range. Other layers (sweep axes, fits)
call `validate_parameters` on what they build.
"""

import dataclasses

import jax
import numpy as np

from .physics import forces
from .scene import (
    DT_LIMIT_S,
    DT_MIN_S,
    SCHEMA,
    SPECIES_SCHEMA,
    Key,
    SceneError,
    _describe,
    check_total_steps,
)
from .units import ANGSTROM, BOLTZMANN_PN_UM_PER_K, DYN_PER_CM, NANOMETRE, POISE

ROUNDING_TOLERANCE = 1e-6
"""Relative slack on every bound: a scene value at its bound, converted into code units and
rounded to float32 (relative error 6e-8), must still pass."""


class ParameterError(SceneError):
    """A `Parameters` value or a run setting given in Python is non-finite or out of range."""


def _converted(section, name, factor, unit, schema=None):
    """The Key of scene key `section.name` with its bounds multiplied by `factor`."""
    key = (schema or SCHEMA[section])[name]
    scale = lambda bound: None if bound is None else bound * factor  # noqa: E731
    return Key(None, low=scale(key.low), high=scale(key.high), unit=unit, low_open=key.low_open,
               doc=f"scene key {section}.{name}")


def _weight_range():
    """Buoyant weight (pN): from 0 to that of the largest, densest sphere a scene allows."""
    high = forces.buoyant_weight(SCHEMA["cell"]["radius_um"].high,
                                 SCHEMA["cell"]["density_difference_g_per_cm3"].high)
    return Key(None, low=0.0, high=float(high), unit="pN",
               doc="scene keys cell.radius_um and cell.density_difference_g_per_cm3")


def _decay_range():
    """τ = 1/decay length (1/µm) over the scene's decay lengths."""
    key = SCHEMA["repulsion"]["decay_length_angstrom"]
    return Key(None, low=1.0 / (key.high * ANGSTROM), high=1.0 / (key.low * ANGSTROM),
               unit="1/µm", doc="1 / scene key repulsion.decay_length_angstrom")


PARAMETER_RANGES = {
    "shear_rate_per_s": _converted("flow", "shear_rate_per_s", 1.0, "1/s"),
    "viscosity": _converted("flow", "viscosity_poise", POISE, "pN·s/µm²"),
    "thermal_energy": _converted("flow", "temperature_kelvin", BOLTZMANN_PN_UM_PER_K, "pN·µm"),
    "radius_um": _converted("cell", "radius_um", 1.0, "µm"),
    "sphere_roughness_um": _converted("cell", "roughness_nm", NANOMETRE, "µm"),
    "wall_roughness_um": _converted("wall", "roughness_nm", NANOMETRE, "µm"),
    "spring_constant": _converted("bonds", "spring_constant_dyn_per_cm", DYN_PER_CM, "pN/µm"),
    "rest_length_um": _converted("bonds", "rest_length_nm", NANOMETRE, "µm"),
    "weight_pn": _weight_range(),
    "repulsion_force_scale_pn_um": _converted("repulsion", "force_scale_pn_um", 1.0, "pN·µm"),
    "repulsion_decay_per_um": _decay_range(),
    "slip_encounter_length_um": _converted("slip_on_rate", "encounter_length_nm", NANOMETRE,
                                           "µm"),
    "slip_diffusivity_um2_per_s": _converted("slip_on_rate", "diffusivity_um2_per_s", 1.0,
                                             "µm²/s"),
    "slip_rest_fraction": _converted("slip_on_rate", "rest_fraction", 1.0, ""),
    "tether_crossover_force_pn": _converted("tether_extraction", "crossover_force_pn", 1.0,
                                            "pN"),
    "tether_viscosity_pn_s_per_um": _converted("tether_extraction",
                                               "effective_viscosity_pn_s_per_um", 1.0,
                                               "pN·s/µm"),
}
"""Allowed range of each `Parameters` field, in code units (µm, s, pN)."""

SPECIES_PARAMETER_RANGES = {
    "wall_density_per_um2": _converted("species.NAME", "wall_density_per_um2", 1.0, "1/µm²",
                                       SPECIES_SCHEMA),
    "cell_density_per_um2": _converted("species.NAME", "cell_density_per_um2", 1.0, "1/µm²",
                                       SPECIES_SCHEMA),
    "unstressed_off_rate_per_s": _converted("species.NAME", "kr0_per_s", 1.0, "1/s",
                                            SPECIES_SCHEMA),
    "reactive_compliance_um": _converted("species.NAME", "gamma_angstrom", ANGSTROM, "µm",
                                         SPECIES_SCHEMA),
    "unstressed_on_rate_per_s": _converted("species.NAME", "kf0_per_s", 1.0, "1/s",
                                           SPECIES_SCHEMA),
    "bond_spring_constant": _converted("species.NAME", "bond_stiffness_dyn_per_cm", DYN_PER_CM,
                                       "pN/µm", SPECIES_SCHEMA),
    "reach_area_um2": _converted("species.NAME", "reach_area_nm2", NANOMETRE**2, "µm²",
                                 SPECIES_SCHEMA),
    "max_enhancement": _converted("species.NAME", "max_enhancement", 1.0, "", SPECIES_SCHEMA),
}
"""Allowed range of each `SpeciesParameters` field, in code units."""


def _outside(values, key):
    """Boolean mask of `values` outside `key`'s range (with `ROUNDING_TOLERANCE` slack)."""
    outside = np.zeros(values.shape, bool)
    if key.low is not None:
        low = key.low - ROUNDING_TOLERANCE * abs(key.low)
        outside |= values <= low if key.low_open else values < low
    if key.high is not None:
        outside |= values > key.high + ROUNDING_TOLERANCE * abs(key.high)
    return outside


def _check_leaf(path, leaf, key):
    if isinstance(leaf, jax.core.Tracer):
        return  # traced (inside jit or grad): values are not known here
    values = np.asarray(leaf)
    if values.ndim > 1:
        raise ParameterError(f"{path} has shape {values.shape}; a scalar, or one value per cell "
                             "(a leading batch axis), is allowed")
    if not np.issubdtype(values.dtype, np.number) or np.issubdtype(values.dtype,
                                                                    np.complexfloating):
        raise ParameterError(f"{path} must hold real numbers, got dtype {values.dtype}")
    values = np.atleast_1d(values).astype(np.float64)
    allowed = _describe(key) + (f" ({key.doc})" if key.doc else "") if key else "finite values"
    bad = ~np.isfinite(values)
    if key is not None:
        bad |= _outside(values, key)
    if np.any(bad):
        cell = int(np.argmax(bad))
        where = f" (cell {cell} of {len(values)})" if len(values) > 1 else ""
        value = values[cell]
        problem = "is not finite" if not np.isfinite(value) else "is out of range"
        raise ParameterError(f"{path} = {value:g}{where} {problem}; allowed {allowed}")


def validate_parameters(parameters):
    """Raise `ParameterError` unless every leaf of `parameters` is finite and in its range.

    `parameters` is a `jaxad.state.Parameters` (leaves scalars or one value per cell); ranges
    are `PARAMETER_RANGES` and `SPECIES_PARAMETER_RANGES` (a field missing there must be finite).
    Traced leaves (under jit or grad) are skipped. Returns `parameters`.
    """
    if not dataclasses.is_dataclass(parameters) or not hasattr(parameters, "species"):
        raise ParameterError(f"parameters must be a jaxad.state.Parameters, got "
                             f"{type(parameters).__name__}")
    for field in dataclasses.fields(parameters):
        if field.name == "species":
            continue
        _check_leaf(f"parameters.{field.name}", getattr(parameters, field.name),
                    PARAMETER_RANGES.get(field.name))
    for name, species in parameters.species.items():
        for field in dataclasses.fields(species):
            _check_leaf(f"parameters.species[{name!r}].{field.name}",
                        getattr(species, field.name), SPECIES_PARAMETER_RANGES.get(field.name))
    return parameters


def validate_scene(scene):
    """Raise `ParameterError` unless the run settings of `scene` (a `jaxad.scene.Scene`, maybe
    changed in Python) are in the ranges a scene file allows. Returns `scene`."""
    static = scene.static
    run = SCHEMA["scene"]
    if static.integrator not in DT_LIMIT_S:
        raise ParameterError(f"scene integrator {static.integrator!r} is not allowed; it must "
                             f"be {_describe(run['integrator'])}")
    if static.precision not in run["precision"].choices:
        raise ParameterError(f"scene precision {static.precision!r} is not allowed; it must "
                             f"be {_describe(run['precision'])}")
    limit = DT_LIMIT_S[static.integrator]
    checks = [
        ("scene.dt_s", static.dt_s, Key(None, low=DT_MIN_S, high=limit, unit="s",
                                       doc=f"the {static.integrator} integrator's limit")),
        ("scene.duration_s", scene.duration_s, Key(None, low=static.dt_s, high=run["duration_s"]
                                                   .high, unit="s", doc="at least scene.dt_s")),
        ("scene.capacity", static.capacity, run["capacity"]),
        ("scene.chunk_steps", static.chunk_steps, run["chunk_steps"]),
        ("scene.seed", scene.seed, run["seed"]),
    ]
    for path, value, key in checks:
        integer = isinstance(key.default, int) and not isinstance(key.default, bool)
        if integer and (isinstance(value, bool) or not isinstance(value, (int, np.integer))):
            raise ParameterError(f"{path} must be an integer in {_describe(key)}, got {value!r}")
        _check_leaf(path, value, key)
    check_total_steps(scene.duration_s, static.dt_s, error=ParameterError)
    return scene
