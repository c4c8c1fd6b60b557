"""Checks of input that bypasses the scene file (layer 3, beside `jaxad.scene`).

A scene file is validated key by key when it is parsed (`jaxad.scene.parse_scene`). A
`jaxad.state.Parameters` built or edited in Python, or a `Scene` changed with `replace` /
`with_static`, is checked here before `jaxad.simulate` runs anything:

- `validate_parameters(parameters)`: every leaf finite and inside its allowed range, in code
  units. The ranges are the scene keys' ranges converted into the units of the `Parameters`
  field, both from the field's declaration (`jaxad.parameters`), so a scene and its
  Parameters accept the same values;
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

from .parameters import Key, SceneError, code_ranges, describe
from .scene import DT_LIMIT_S, DT_MIN_S, SCHEMA, Scene, check_total_steps
from .state import Parameters, SpeciesParameters

ROUNDING_TOLERANCE = 1e-6
"""Relative slack on every bound: a scene value at its bound, converted into code units and
rounded to float32 (relative error 6e-8), must still pass."""


class ParameterError(SceneError):
    """A `Parameters` value or a run setting given in Python is non-finite or out of range."""


PARAMETER_RANGES = code_ranges(Parameters)
"""Allowed range of each `Parameters` field, in code units (µm, s, pN): its declaration's
scene-key range converted as its value is (`jaxad.parameters.code_ranges`)."""

SPECIES_PARAMETER_RANGES = code_ranges(SpeciesParameters)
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
    allowed = describe(key) + (f" ({key.doc})" if key.doc else "") if key else "finite values"
    bad = ~np.isfinite(values)
    if key is not None:
        bad |= _outside(values, key)
    if np.any(bad):
        cell = int(np.argmax(bad))
        where = f" (cell {cell} of {len(values)})" if len(values) > 1 else ""
        value = values[cell]
        problem = "is not finite" if not np.isfinite(value) else "is out of range"
        raise ParameterError(f"{path} = {value:g}{where} {problem}; allowed {allowed}")


def validate_parameters(parameters: Parameters) -> Parameters:
    """Raise `ParameterError` unless every leaf of `parameters` is finite and in its range.

    Ranges are `PARAMETER_RANGES` and `SPECIES_PARAMETER_RANGES` (a field missing there must be
    finite). Traced leaves (under jit or grad) are skipped.

    Arguments: `parameters` a `jaxad.state.Parameters` in code units (leaves scalars or one
    value per cell).
    Returns: `parameters`, unchanged.
    Raises: `ParameterError` naming the field, the cell and the allowed range.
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


def validate_scene(scene: Scene) -> Scene:
    """Raise `ParameterError` unless the run settings of `scene` are in the ranges a scene file
    allows.

    Arguments: `scene` a `jaxad.scene.Scene`, maybe changed in Python.
    Returns: `scene`, unchanged.
    Raises: `ParameterError` naming the setting and its allowed range."""
    static = scene.static
    run = SCHEMA["scene"]
    if static.integrator not in DT_LIMIT_S:
        raise ParameterError(f"scene integrator {static.integrator!r} is not allowed; it must "
                             f"be {describe(run['integrator'])}")
    if static.precision not in run["precision"].choices:
        raise ParameterError(f"scene precision {static.precision!r} is not allowed; it must "
                             f"be {describe(run['precision'])}")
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
            raise ParameterError(f"{path} must be an integer in {describe(key)}, got {value!r}")
        _check_leaf(path, value, key)
    check_total_steps(scene.duration_s, static.dt_s, error=ParameterError)
    return scene
