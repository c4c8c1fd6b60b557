"""Each physical parameter is declared once (`jaxad.parameters`, issue 34 item 2): the scene
keys, the `Parameters` fields, the validation ranges, the fittable keys and `jaxad scene-keys`
all come from the declarations on `jaxad.state.Parameters` and `SpeciesParameters`, and a new
declaration reaches every one of them."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxad import parameters as declared
from jaxad import scene as scene_module
from jaxad.fitproblem import FITTABLE, FitError, FitParameter
from jaxad.parameters import Key, parameter
from jaxad.physics import forces
from jaxad.scene import (
    PARAMETER_KEYS,
    SCHEMA,
    SETTINGS,
    SPECIES_SCHEMA,
    parse_scene,
    schema_table,
)
from jaxad.state import Parameters, SpeciesParameters
from jaxad.units import ANGSTROM, BOLTZMANN_PN_UM_PER_K, NANOMETRE
from jaxad.validation import PARAMETER_RANGES, SPECIES_PARAMETER_RANGES, validate_parameters

MODULES = {Parameters: PARAMETER_RANGES, SpeciesParameters: SPECIES_PARAMETER_RANGES}


def _key(path):
    """The `Key` of scene key `path` in SCHEMA / SPECIES_SCHEMA (species keys species.NAME.KEY)."""
    table, _, name = path.rpartition(".")
    return SPECIES_SCHEMA[name] if table == declared.SPECIES_TABLE else SCHEMA[table][name]


def _every_key():
    """(table, name, Key) of every scene key, species keys under `SPECIES_TABLE`."""
    tables = {**SCHEMA, declared.SPECIES_TABLE: SPECIES_SCHEMA}
    return [(table, name, key) for table, keys in tables.items() for name, key in keys.items()]


@pytest.mark.parametrize("module", list(MODULES), ids=lambda m: m.__name__)
def test_every_declaration_reaches_schema_fields_ranges_and_fits(module):
    """Each declared field is a scene key (the very `Key` declared), a field of the Module, a
    validation range and, if fittable, a fittable key; and each scene key's table row
    shows its declared range and doc."""
    fields = {field.name for field in dataclasses.fields(module)} - {"species"}
    found = dict(declared.declarations(module))
    assert set(found) == fields  # every field but `species` is declared
    assert set(MODULES[module]) == fields
    table = schema_table()
    for name, declaration in found.items():
        assert _key(declaration.path) is declaration.key, declaration.path
        assert (declaration.path in FITTABLE) == declaration.fittable
        assert declaration.path in PARAMETER_KEYS
        row = f"| {declaration.path} |"
        assert any(line.startswith(row) and declaration.key.doc in line
                   for line in table.splitlines()), row
        assert MODULES[module][name].unit == declaration.code_unit


def test_nothing_else_is_a_parameter():
    """Every scene key is either a setting (`SETTINGS`: run settings, conventions, choices,
    analysis) or declared on a Module, never both; the settings are no parameter: not fitted,
    not in `PARAMETER_KEYS`."""
    settings = {(table, name) for table, keys in SETTINGS.items() for name in keys}
    paths = set()
    for module in MODULES:
        for table, keys in declared.scene_keys(module).items():
            paths |= {(table, name) for name in keys}
    every = {(table, name) for table, name, _ in _every_key()}
    assert every == settings | paths and not settings & paths
    assert {f"{table}.{name}" for table, name in paths} == set(PARAMETER_KEYS)
    assert set(FITTABLE) <= set(PARAMETER_KEYS)
    assert len(set(PARAMETER_KEYS)) == len(PARAMETER_KEYS)
    for table, name in settings:
        assert f"{table}.{name}" not in FITTABLE
    # the fit's name check is FITTABLE's: a setting, a choice or an unknown key is refused
    for path in ("scene.dt_s", "analysis.pause_window_s", "species.selectin.limiting",
                 "tether_extraction.species", "species.NAME.kf0_per_s", "flow.nothing"):
        with pytest.raises(FitError, match="not a fittable scene key"):
            FitParameter(path, 1.0, 0.5, 2.0)
    assert FitParameter("slip_on_rate.max_enhancement", 10.0, 2.0, 50.0).name \
        == "slip_on_rate.max_enhancement"


def test_scene_values_follow_the_declarations():
    """A scene's values are the declared keys converted as declared, one pair per cell-wide
    declaration in field order, and the Parameters leaves are those values (derived where
    declared), each checked against its own arithmetic."""
    scene = parse_scene("[cell]\nroughness_nm = 120.0\n[repulsion]\ndecay_length_angstrom = 4.0"
                        "\n[species.selectin]\ngamma_angstrom = 0.5\n")
    names = [name for name, _ in scene.values if name != "species"]
    assert names == [d.value for _, d in declared.declarations(Parameters)]
    values = scene.value_dict()
    assert values["sphere_roughness_um"] == 120.0 * NANOMETRE
    assert values["repulsion_decay_per_um"] == 1.0 / (4.0 * ANGSTROM)
    assert values["species"]["selectin"]["reactive_compliance_um"] == 0.5 * ANGSTROM
    parameters = scene.parameters()  # float32: each leaf is its value, rounded once
    assert float(parameters.thermal_energy) == float(np.float32(BOLTZMANN_PN_UM_PER_K * 298.0))
    assert float(parameters.weight_pn) == float(np.float32(forces.buoyant_weight(5.0, 0.05)))
    assert float(parameters.sphere_roughness_um) == float(np.float32(0.12))
    assert float(parameters.species["selectin"].reactive_compliance_um) == float(
        np.float32(0.5 * ANGSTROM))


def test_each_range_is_the_converted_scene_range():
    """A field's range is its scene key's, converted as its value (kT ∝ T, 1/length swaps the
    bounds, the weight is that of the largest densest sphere), so a scene at its bounds passes
    validation (tests/test_bad_input.py) and one just past does not parse."""
    assert PARAMETER_RANGES["thermal_energy"].high == 400.0 * BOLTZMANN_PN_UM_PER_K
    decay = PARAMETER_RANGES["repulsion_decay_per_um"]
    assert (decay.low, decay.high) == (1.0 / (1e3 * ANGSTROM), 1.0 / (0.1 * ANGSTROM))
    weight = PARAMETER_RANGES["weight_pn"]
    assert (weight.low, weight.high, weight.low_open) == (0.0, forces.buoyant_weight(100.0, 10.0),
                                                          False)
    assert "cell.radius_um and cell.density_difference_g_per_cm3" in weight.doc
    reach = SPECIES_PARAMETER_RANGES["reach_area_um2"]
    assert reach.high == pytest.approx(1.0, rel=1e-12) and reach.low_open  # 1e6 nm² = 1 µm²


# --- a toy registry: a declaration added to a Module flows everywhere --------------------------


class Toy(Parameters):
    """`Parameters` with one more declared parameter, as a contributor would add it."""

    adhesion_energy_pn_um: jax.Array = parameter(
        "adhesion.energy_kt", 2.0, high=50.0, unit="kT", low=0.0, low_open=True,
        scale=4.0e-3, code_unit="pN·µm", doc="toy: an adhesion energy")
    toy_rate_per_s: jax.Array = parameter(
        "adhesion.time_ms", 10.0, low=1.0, high=100.0, unit="ms", scale=1e-3, inverse=True,
        code_unit="1/s", fittable=False, doc="toy: a rate given as its time scale")


def test_a_new_declaration_reaches_every_generated_table():
    """Declaring two parameters on a Module (`Toy`) is all it takes for them to be scene keys
    (in a new table, after the scene's own), code values, fields, validation ranges and, the
    fittable one, a fittable key; the existing declarations are unchanged."""
    tables = declared.schema(SETTINGS, Toy, SpeciesParameters)
    assert list(tables)[-1] == "adhesion" and list(tables)[:-1] == [*SCHEMA, "species.NAME"]
    assert tables["adhesion"]["energy_kt"].default == 2.0
    assert tables["adhesion"]["time_ms"].unit == "ms"
    assert {t: k for t, k in tables.items() if t != "adhesion"} == {
        **SCHEMA, declared.SPECIES_TABLE: SPECIES_SCHEMA}
    assert "adhesion.energy_kt" in declared.key_paths(Toy, fittable_only=True)
    assert "adhesion.time_ms" not in declared.key_paths(Toy, fittable_only=True)
    assert "adhesion.time_ms" in declared.key_paths(Toy)

    sections = {table: {name: key.default for name, key in keys.items()}
                for table, keys in tables.items()}
    values = dict(declared.code_values(Toy, sections))
    assert values["adhesion_energy_pn_um"] == 2.0 * 4.0e-3
    assert values["toy_rate_per_s"] == 1.0 / (10.0 * 1e-3)  # 100 1/s
    assert list(values)[:-2] == [d.value for _, d in declared.declarations(Parameters)]

    toy = declared.build(Toy, values, jnp.float32, species={})
    assert isinstance(toy, Parameters)
    assert float(toy.toy_rate_per_s) == pytest.approx(100.0, rel=1e-7)
    ranges = declared.code_ranges(Toy)
    assert ranges["adhesion_energy_pn_um"].high == 50.0 * 4.0e-3
    assert ranges["adhesion_energy_pn_um"].low_open
    rate = ranges["toy_rate_per_s"]
    assert (rate.low, rate.high) == (1.0 / (100.0 * 1e-3), 1.0 / (1.0 * 1e-3))
    assert {name: ranges[name] for name in PARAMETER_RANGES} == PARAMETER_RANGES


def test_a_declared_key_twice_is_refused():
    """A key may be a setting or a parameter, not both."""
    settings = {**SETTINGS, "flow": {"viscosity_poise": Key(1.0)}}
    with pytest.raises(ValueError, match="flow.viscosity_poise is declared twice"):
        declared.schema(settings, Parameters)


def test_scene_keys_of_the_cli_are_the_declarations(capsys):
    """`jaxad scene-keys` prints one row per scene key, the declared parameters' with their
    declared default and range."""
    from jaxad import cli

    assert cli.main(["scene-keys"]) == 0
    printed = capsys.readouterr().out
    for table, name, _ in _every_key():
        assert f"| {table}.{name} |" in printed
    viscosity = next(line for line in printed.splitlines()
                     if line.startswith("| flow.viscosity_poise |"))
    assert "| 0.01 | (0, 10] P | viscosity μ |" in viscosity


def test_scene_at_declared_defaults_validates():
    """The declared defaults are inside the declared ranges, in scene and in code units."""
    for _, _, key in _every_key():
        if key.choices is None and isinstance(key.default, float):
            assert key.low is None or key.low <= key.default
            assert key.high is None or key.default <= key.high
    parameters = parse_scene("[species.selectin]\n[species.integrin]\n").parameters()
    validate_parameters(parameters)
    assert all(math.isfinite(float(leaf)) for leaf in jax.tree_util.tree_leaves(parameters))
    assert np.isclose(float(parameters.viscosity), 1e-3)
    assert scene_module.SPECIES_DEFAULTS["integrin"]["kf0_per_s"] == 1000.0
