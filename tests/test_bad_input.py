"""Bad input through the Python API never runs (issue 9, item 5): each class of bad value gives a
`ParameterError` (a `ValueError`) naming the item and its allowed range, before any step.

Scene files and the CLI are covered in tests/test_scene.py and tests/test_cli.py (exit code 2).
"""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from jaxad import simulate as simulate_module
from jaxad.scene import SCHEMA, SPECIES_SCHEMA, SceneError, parse_scene
from jaxad.simulate import simulate
from jaxad.state import Parameters, SpeciesParameters
from jaxad.validation import (
    PARAMETER_RANGES,
    SPECIES_PARAMETER_RANGES,
    ParameterError,
    validate_parameters,
)

SCENE = parse_scene("[scene]\nduration_s = 0.001\n[species.selectin]\n")


@pytest.fixture
def never_runs(monkeypatch):
    """Fail the test if a run starts."""
    def run(*_args, **_kwargs):
        raise AssertionError("bad input reached the run")

    monkeypatch.setattr("jaxad.simulate.loop.run_batch", run)


def with_species(parameters, **changes):
    species = {name: dataclasses.replace(value, **changes)
               for name, value in parameters.species.items()}
    return dataclasses.replace(parameters, species=species)


def refused(fragments, *args, **kwargs):
    with pytest.raises(ParameterError) as caught:
        simulate(*args, **kwargs)
    assert isinstance(caught.value, ValueError) and isinstance(caught.value, SceneError)
    message = str(caught.value)
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


def test_every_parameter_field_has_a_range():
    """A new Parameters field must get its allowed range here (not only a finiteness check)."""
    assert {f.name for f in dataclasses.fields(Parameters)} - {"species"} == set(PARAMETER_RANGES)
    assert {f.name for f in dataclasses.fields(SpeciesParameters)} == set(
        SPECIES_PARAMETER_RANGES)


def bound_value(key, bound):
    """A key's closed bound `bound` ("low" or "high"), None if open, absent or not numeric."""
    if key.choices is not None or (bound == "low" and key.low_open):
        return None
    return getattr(key, bound)


def scene_at(bound):
    """Scene text with every physical key at its `bound` (where that bound is closed)."""
    tables = {section: schema for section, schema in SCHEMA.items()
              if section not in ("scene", "analysis")}
    tables["species.selectin"] = SPECIES_SCHEMA
    lines = []
    for section, schema in tables.items():
        lines.append(f"[{section}]")
        for name, key in schema.items():
            value = bound_value(key, bound)
            if value is not None:
                lines.append(f"{name} = {float(value)!r}")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("bound", ["low", "high"])
def test_scene_values_at_their_bounds_pass(bound):
    """The ranges agree with the scene file's: a scene with every physical key at its closed
    bound (float32-rounded in code units) validates."""
    validate_parameters(parse_scene(scene_at(bound)).parameters())


@pytest.mark.parametrize("value, problem", [(np.nan, "is not finite"), (np.inf, "is not finite"),
                                            (-np.inf, "is not finite")])
def test_non_finite_parameter(never_runs, value, problem):
    parameters = dataclasses.replace(SCENE.parameters(), shear_rate_per_s=jnp.float32(value))
    refused(["parameters.shear_rate_per_s", problem, "(0, 100000] 1/s"], SCENE, parameters)


def test_negative_density_names_the_cell(never_runs):
    density = jnp.asarray([10.0, 5.0, -1.0, 3.0])
    parameters = with_species(SCENE.parameters(), wall_density_per_um2=density)
    refused(["parameters.species['selectin'].wall_density_per_um2 = -1", "cell 2 of 4",
             "[0, 1e+06] 1/µm²"], SCENE, parameters, seeds=np.arange(4))


def test_zero_where_positive_is_required(never_runs):
    parameters = dataclasses.replace(SCENE.parameters(), viscosity=jnp.float32(0.0))
    refused(["parameters.viscosity = 0", "(0, 1] pN·s/µm²", "flow.viscosity_poise"],
            SCENE, parameters)
    parameters = with_species(SCENE.parameters(), unstressed_off_rate_per_s=jnp.float32(0.0))
    refused(["unstressed_off_rate_per_s = 0", "(0, 1e+06] 1/s"], SCENE, parameters)


def test_above_the_upper_bound(never_runs):
    parameters = with_species(SCENE.parameters(), unstressed_on_rate_per_s=jnp.float32(1e9))
    refused(["unstressed_on_rate_per_s = 1e+09", "[0, 1e+08] 1/s"], SCENE, parameters)


def test_wrong_batch_sizes(never_runs):
    parameters = dataclasses.replace(SCENE.parameters(), shear_rate_per_s=jnp.ones(4) * 100,
                                     radius_um=jnp.ones(3) * 5)
    refused(["different batch sizes", "shear_rate_per_s has 4", "radius_um has 3"],
            SCENE, parameters)
    parameters = dataclasses.replace(SCENE.parameters(), shear_rate_per_s=jnp.ones(4) * 100)
    refused(["seeds has 3 entries", "a batch of 4", "one seed per cell"], SCENE, parameters,
            seeds=[0, 1, 2])
    parameters = dataclasses.replace(SCENE.parameters(), shear_rate_per_s=jnp.ones((2, 2)))
    refused(["parameters.shear_rate_per_s has shape (2, 2)", "one value per cell"], SCENE,
            parameters)


@pytest.mark.parametrize("seeds, fragment", [
    ([-1], "[0, 2**32)"), ([2**32], "[0, 2**32)"), ([0.5, 1.5], "dtype float64"),
    ([np.nan], "dtype float64"), ([], "non-empty"), ([[1, 2]], "non-empty list"),
])
def test_bad_seeds(never_runs, seeds, fragment):
    refused(["seeds", fragment], SCENE, seeds=seeds)


def test_parameters_of_the_wrong_kind_or_species(never_runs):
    refused(["parameters must be a jaxad.state.Parameters", "dict"], SCENE, {"shear": 1.0})
    two = parse_scene("[scene]\nduration_s = 0.001\n[species.selectin]\n[species.integrin]\n")
    refused(["parameters.species lacks 'integrin'", "selectin, integrin"], two,
            SCENE.parameters())


@pytest.mark.parametrize("change, fragments", [
    (dict(capacity=0), ["scene.capacity = 0", "[1, 65536]"]),
    (dict(dt_s=1e-3), ["scene.dt_s = 0.001", "[1e-09, 0.0001] s", "implicit integrator's limit"]),
    (dict(dt_s=1e-5, integrator="explicit"), ["scene.dt_s", "[1e-09, 1e-06] s"]),
    (dict(dt_s=float("nan")), ["scene.dt_s = nan", "is not finite"]),
    (dict(chunk_steps=0), ["scene.chunk_steps = 0", "[1, 16777216]"]),
    (dict(integrator="rk4"), ["'rk4'", "'implicit', 'explicit'"]),
    (dict(precision="float16"), ["'float16'", "'float32', 'float64'"]),
])
def test_scene_changed_in_python(never_runs, change, fragments):
    refused(fragments, SCENE.with_static(**change))


@pytest.mark.parametrize("change, fragments", [
    (dict(duration_s=-1.0), ["scene.duration_s = -1", "[5e-05, 100000] s"]),
    (dict(duration_s=float("inf")), ["scene.duration_s = inf", "is not finite"]),
    (dict(seed=-3), ["scene.seed = -3", "[0, 2147483647]"]),
    (dict(seed=1.5), ["scene.seed must be an integer"]),
])
def test_run_settings_changed_in_python(never_runs, change, fragments):
    refused(fragments, SCENE.replace(**change))


def test_good_input_still_runs():
    """The checks refuse nothing a scene file allows: a batch at the defaults runs."""
    parameters = simulate_module.batch_parameters(SCENE.parameters(), 2)
    result = simulate(SCENE, parameters, seeds=np.array([3, 4], np.uint32))
    assert np.all(np.isfinite(result.velocity_ratio)) and list(result.seeds) == [3, 4]


@pytest.mark.parametrize("text, fragments", [
    # G = 0 made V_H = 0 and V/V_H NaN, which classify called "firm_adhesion"
    ("[flow]\nshear_rate_per_s = 0.0\n", ["flow.shear_rate_per_s", "(0, 100000] 1/s"]),
    # Δρ = 0 made the start gap (the gravity–repulsion equilibrium) and V_H infinite
    ("[cell]\ndensity_difference_g_per_cm3 = 0.0\n",
     ["cell.density_difference_g_per_cm3", "(0, 10] g/cm³"]),
])
def test_edges_that_gave_wrong_answers_are_refused(text, fragments):
    with pytest.raises(SceneError) as caught:
        parse_scene(text)
    for fragment in fragments:
        assert fragment in str(caught.value)
