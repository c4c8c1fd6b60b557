"""Scenes: TOML validated into a frozen config; defaults in code units; errors name key and range.

Nothing here runs a simulation: parsing and `Scene.parameters()` only, so the file is fast.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import pytest

from jaxad import parameters as parameters_module
from jaxad import scene as scene_module
from jaxad.scene import (
    DT_LIMIT_S,
    EFFECTS,
    SCHEMA,
    SPECIES_SCHEMA,
    Scene,
    SceneError,
    StaticConfig,
    example_scene_path,
    load_scene,
    parse_scene,
    schema_table,
)

ISSUE_EXAMPLE = """
[scene]
duration_s = 10.0
dt_s = 5e-5
integrator = "implicit"        # or "explicit"
seed = 0
precision = "float32"          # or "float64"
effects = ["gravity", "repulsion", "slip_on_rate"]   # also: "trajectory"

[flow]
shear_rate_per_s = 100.0

[cell]
radius_um = 5.0

[species.selectin]             # a species absent from the file is not simulated at all
wall_density_per_um2 = 10.0
kr0_per_s = 2.4
gamma_angstrom = 0.39
kf0_per_s = 84.0

[species.integrin]
wall_density_per_um2 = 4.0
kr0_per_s = 0.1
gamma_angstrom = 0.39
kf0_per_s = 1000.0
"""

BOTH_SPECIES = "[species.selectin]\n[species.integrin]\n"


def rel(expected, tolerance=1e-9):
    return pytest.approx(expected, rel=tolerance)


def scene_error(text):
    """The message of the SceneError that parsing `text` raises."""
    with pytest.raises(SceneError) as caught:
        parse_scene(text)
    return str(caught.value)


def with_value(section, name, value):
    """A scene text setting one key (species keys go into their species table)."""
    return f"[{section}]\n{name} = {value}\n"


# --- the contract parses ----------------------------------------------------------------------


def test_issue_example_parses_into_frozen_scene():
    scene = parse_scene(ISSUE_EXAMPLE)
    assert isinstance(scene, Scene)
    assert isinstance(scene.static, StaticConfig)
    assert scene.duration_s == 10.0 and scene.seed == 0
    static = scene.static
    assert static.dt_s == 5e-5
    assert static.integrator == "implicit"
    assert static.precision == "float32" and static.dtype == jnp.float32
    assert static.effects == frozenset({"gravity", "repulsion", "slip_on_rate"})
    assert static.has("gravity") and static.has("repulsion") and static.has("slip_on_rate")
    assert not static.has("trajectory")
    assert static.trajectory_stride_steps == 0
    assert static.species == (("selectin", "wall"), ("integrin", "wall"))
    assert static.species_names == ("selectin", "integrin")
    assert scene.total_steps == 200_000  # 10 s at 5e-5 s
    values = scene.value_dict()
    assert values["shear_rate_per_s"] == 100.0
    assert values["radius_um"] == 5.0
    selectin, integrin = values["species"]["selectin"], values["species"]["integrin"]
    assert selectin["wall_density_per_um2"] == 10.0
    assert selectin["unstressed_off_rate_per_s"] == 2.4
    assert selectin["reactive_compliance_um"] == rel(3.9e-5)
    assert selectin["unstressed_on_rate_per_s"] == 84.0
    assert integrin["wall_density_per_um2"] == 4.0
    assert integrin["unstressed_off_rate_per_s"] == 0.1
    assert integrin["reactive_compliance_um"] == rel(3.9e-5)
    assert integrin["unstressed_on_rate_per_s"] == 1000.0


def test_issue_example_is_the_shipped_two_receptor_scene():
    example = parse_scene(ISSUE_EXAMPLE)
    shipped = load_scene(example_scene_path("two_receptor"))
    assert shipped.static == example.static
    assert shipped.values == example.values
    assert (shipped.duration_s, shipped.seed) == (example.duration_s, example.seed)
    assert shipped.source == str(example_scene_path("two_receptor"))


def test_parse_accepts_an_already_parsed_dict():
    import tomllib

    assert parse_scene(tomllib.loads(ISSUE_EXAMPLE)) == parse_scene(ISSUE_EXAMPLE)


def test_shipped_scenes_load():
    for name in ("two_receptor", "selectin_rolling"):
        path = example_scene_path(name)
        assert path.is_file(), path
        assert path.parent.name == "scenes" and path.suffix == ".toml"
    rolling = load_scene(example_scene_path("selectin_rolling"))
    assert rolling.static.species == (("selectin", "wall"),)
    assert set(rolling.parameters().species) == {"selectin"}
    assert rolling.static.has("trajectory")
    assert rolling.static.trajectory_stride_steps == 20  # 1 ms at 5e-5 s
    assert rolling.duration_s == 1.0


def test_module_docstring_lists_every_key():
    doc = scene_module.__doc__
    for section, schema in SCHEMA.items():
        assert f"[{section}]" in doc
        for name in schema:
            assert name in doc, f"{section}.{name} missing from the scene.py docstring"
    for name in SPECIES_SCHEMA:
        assert name in doc


# --- defaults, in code units (µm, s, pN) ------------------------------------------------------


def test_defaults_arrive_in_code_units():
    scene = parse_scene(BOTH_SPECIES)
    values = scene.value_dict()
    assert values["radius_um"] == 5.0  # a = 5 µm
    assert values["shear_rate_per_s"] == 100.0  # G = 100 1/s
    assert values["viscosity"] == rel(1e-3)  # 0.01 P = 1e-3 pN·s/µm²
    assert values["temperature_kelvin"] == 298.0
    assert values["spring_constant"] == rel(1e5)  # 100 dyn/cm = 1e5 pN/µm
    assert values["rest_length_um"] == rel(0.02)  # 20 nm
    selectin, integrin = values["species"]["selectin"], values["species"]["integrin"]
    assert selectin["unstressed_off_rate_per_s"] == rel(2.4)
    assert selectin["reactive_compliance_um"] == rel(3.9e-5)  # 0.39 Å
    assert selectin["unstressed_on_rate_per_s"] == rel(84.0)
    assert integrin["unstressed_off_rate_per_s"] == rel(0.1)
    assert integrin["reactive_compliance_um"] == rel(3.9e-5)
    assert integrin["unstressed_on_rate_per_s"] == rel(1000.0)


def test_default_parameters_in_code_units():
    parameters = parse_scene(BOTH_SPECIES).parameters()
    assert float(parameters.radius_um) == rel(5.0, 1e-6)
    assert float(parameters.shear_rate_per_s) == rel(100.0, 1e-6)
    assert float(parameters.viscosity) == rel(1e-3, 1e-6)
    assert float(parameters.thermal_energy) == rel(4.114e-3, 1e-3)  # kT at 298 K, pN·µm
    assert float(parameters.thermal_energy) == rel(1.380649e-5 * 298.0, 1e-6)
    assert float(parameters.spring_constant) == rel(1e5, 1e-6)
    assert float(parameters.rest_length_um) == rel(0.02, 1e-6)
    # weight in water of a 5 µm sphere with Δρ = 0.05 g/cm³: (4/3)π a³ Δρ g ≈ 0.257 pN
    assert float(parameters.weight_pn) == rel(0.257, 2e-3)
    weight = 4.0 / 3.0 * math.pi * 5.0**3 * 0.05e3 * 9.80665 * 1e-6
    assert float(parameters.weight_pn) == rel(weight, 1e-6)
    assert set(parameters.species) == {"selectin", "integrin"}
    selectin, integrin = parameters.species["selectin"], parameters.species["integrin"]
    assert float(selectin.unstressed_off_rate_per_s) == rel(2.4, 1e-6)
    assert float(selectin.reactive_compliance_um) == rel(3.9e-5, 1e-6)
    assert float(selectin.unstressed_on_rate_per_s) == rel(84.0, 1e-6)
    assert float(integrin.unstressed_off_rate_per_s) == rel(0.1, 1e-6)
    assert float(integrin.reactive_compliance_um) == rel(3.9e-5, 1e-6)
    assert float(integrin.unstressed_on_rate_per_s) == rel(1000.0, 1e-6)
    assert parameters.radius_um.dtype == jnp.float32


def test_default_run_settings():
    scene = parse_scene(BOTH_SPECIES)
    static = scene.static
    assert scene.duration_s == 10.0 and scene.seed == 0
    assert static.dt_s == 5e-5 and static.integrator == "implicit"
    assert static.precision == "float32"
    # the calibrated model's effects (docs/design/model.md): slip is part of the model
    assert static.effects == frozenset({"gravity", "repulsion", "slip_on_rate"})
    assert static.capacity == 64 and static.chunk_steps == 5000
    assert static.pause_window_steps == round(0.033 / 5e-5)
    assert float(scene.parameters().pause_threshold_um_per_s) == 1.0  # a runtime leaf
    assert static.trajectory_stride_steps == 0
    assert static.species == (("selectin", "wall"), ("integrin", "wall"))


def test_given_values_override_defaults_and_convert():
    scene = parse_scene("""
[flow]
viscosity_poise = 0.02
temperature_kelvin = 310
[bonds]
spring_constant_dyn_per_cm = 50
rest_length_nm = 40
[cell]
radius_um = 4
[species.integrin]
gamma_angstrom = 1.0
limiting = "cell"
cell_density_per_um2 = 50
""")
    values = scene.value_dict()
    assert values["viscosity"] == rel(2e-3)
    assert values["temperature_kelvin"] == 310.0
    assert values["spring_constant"] == rel(5e4)
    assert values["rest_length_um"] == rel(0.04)
    assert values["radius_um"] == 4.0 and isinstance(values["radius_um"], float)
    integrin = values["species"]["integrin"]
    assert integrin["reactive_compliance_um"] == rel(1e-4)
    assert integrin["cell_density_per_um2"] == 50.0
    assert integrin["unstressed_off_rate_per_s"] == rel(0.1)  # still the default
    assert scene.static.species == (("integrin", "cell"),)
    assert float(scene.parameters().thermal_energy) == rel(1.380649e-5 * 310, 1e-6)


@pytest.mark.parametrize(
    "text, names",
    [
        ("[species.selectin]\n", ("selectin",)),
        ("[species.integrin]\n", ("integrin",)),
        (BOTH_SPECIES, ("selectin", "integrin")),
        ("[species.integrin]\n[species.selectin]\n", ("selectin", "integrin")),
    ],
)
def test_absent_species_are_absent(text, names):
    scene = parse_scene(text)
    assert scene.static.species_names == names
    assert tuple(name for name, _ in scene.static.species) == names
    assert tuple(scene.value_dict()["species"]) == names
    assert tuple(scene.parameters().species) == names


def test_effects_and_trajectory_stride():
    scene = parse_scene("""
[scene]
dt_s = 2e-5
effects = ["slip_on_rate", "trajectory"]
trajectory_interval_s = 2e-3
""")
    assert scene.static.effects == frozenset({"slip_on_rate", "trajectory"})
    assert not scene.static.has("gravity")
    assert scene.static.trajectory_stride_steps == 100
    assert parse_scene('[scene]\neffects = []\n').static.effects == frozenset()
    assert set(EFFECTS) == {"gravity", "repulsion", "slip_on_rate", "tether_extraction",
                            "trajectory"}


def test_float64_precision():
    static = parse_scene('[scene]\nprecision = "float64"\n').static
    assert static.precision == "float64" and static.dtype == jnp.float64


# --- frozen and hashable ----------------------------------------------------------------------


def test_static_config_is_hashable_and_frozen():
    first, second = parse_scene(ISSUE_EXAMPLE), parse_scene(ISSUE_EXAMPLE)
    assert hash(first.static) == hash(second.static)
    assert first.static == second.static
    assert {first.static: 1}[second.static] == 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        first.static.dt_s = 1e-6
    with pytest.raises(dataclasses.FrozenInstanceError):
        first.static.capacity = 1
    assert isinstance(first.static.effects, frozenset)
    assert isinstance(first.static.species, tuple)
    # usable as a static argument of jax.jit (it keys the compile cache)
    scaled = jax.jit(lambda static, x: x * static.capacity, static_argnums=0)
    assert float(scaled(first.static, 2.0)) == 128.0


def test_scene_is_frozen_and_hashable():
    scene = parse_scene(ISSUE_EXAMPLE)
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.duration_s = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.seed = 3
    assert hash(scene) == hash(parse_scene(ISSUE_EXAMPLE))
    assert isinstance(scene.values, tuple)
    changed = scene.replace(seed=5)
    assert changed.seed == 5 and scene.seed == 0
    other = scene.with_static(capacity=8)
    assert other.static.capacity == 8 and scene.static.capacity == 64
    assert other.static != scene.static
    # value_dict returns a fresh copy: editing it does not touch the scene
    values = scene.value_dict()
    values["radius_um"] = 1.0
    values["species"]["selectin"]["unstressed_off_rate_per_s"] = 0.0
    assert scene.value_dict()["radius_um"] == 5.0
    assert scene.value_dict()["species"]["selectin"]["unstressed_off_rate_per_s"] == 2.4


# --- errors name the key and the allowed range -------------------------------------------------


def test_scene_error_is_a_value_error():
    assert issubclass(SceneError, ValueError)


@pytest.mark.parametrize(
    "text, fragments",
    [
        # unknown key / table / species / effect
        ("[scene]\nduraton_s = 1.0\n", ["scene.duraton_s", "duration_s", "dt_s"]),
        ("[species.selectin]\nkoff_per_s = 1.0\n",
         ["species.selectin.koff_per_s", "kr0_per_s", "kf0_per_s"]),
        ("[fluid]\nshear_rate_per_s = 1.0\n", ["[fluid]", "flow", "species"]),
        ("[species.cadherin]\nkr0_per_s = 1.0\n", ["cadherin", "selectin, integrin"]),
        ('[scene]\neffects = ["gravity", "magnetism"]\n',
         ["scene.effects", "'magnetism'",
          "gravity, repulsion, slip_on_rate, tether_extraction, trajectory"]),
        ('[scene]\neffects = "gravity"\n', ["scene.effects", "'gravity', 'repulsion'"]),
        ("[scene]\neffects = [1]\n", ["scene.effects", "'trajectory'"]),
        # wrong choice
        ('[scene]\nintegrator = "rk4"\n', ["scene.integrator", "'rk4'", "'implicit', 'explicit'"]),
        ('[scene]\nprecision = "float16"\n',
         ["scene.precision", "'float16'", "'float32', 'float64'"]),
        ("[scene]\nprecision = 32\n", ["scene.precision", "'float32', 'float64'"]),
        ('[species.integrin]\nlimiting = "both"\n',
         ["species.integrin.limiting", "'both'", "'wall', 'cell'"]),
        # wrong type
        ('[cell]\nradius_um = "5"\n', ["cell.radius_um", "(0, 100] µm"]),
        ("[flow]\nshear_rate_per_s = [100.0]\n", ["flow.shear_rate_per_s", "(0, 100000] 1/s"]),
        ("[flow]\nshear_rate_per_s = true\n", ["flow.shear_rate_per_s", "(0, 100000] 1/s"]),
        ("[bonds]\nrest_length_nm = false\n", ["bonds.rest_length_nm", "(0, 1000] nm"]),
        ("[species.selectin]\nkf0_per_s = true\n", ["species.selectin.kf0_per_s", "[0, 1e+08]"]),
        ("[scene]\nseed = true\n", ["scene.seed", "integer", "[0, "]),
        # integers given floats
        ("[scene]\nseed = 1.0\n", ["scene.seed", "integer", "[0, "]),
        ("[scene]\ncapacity = 64.0\n", ["scene.capacity", "integer", "[1, 65536]"]),
        ("[scene]\nchunk_steps = 10.5\n", ["scene.chunk_steps", "integer", "[1, "]),
        # negative, zero where positive, too large
        ("[species.selectin]\nkr0_per_s = -2.4\n",
         ["species.selectin.kr0_per_s", "-2.4", "(0, 1e+06] 1/s"]),
        ("[species.integrin]\nwall_density_per_um2 = -1\n",
         ["species.integrin.wall_density_per_um2", "[0, 1e+06] 1/µm²"]),
        ("[flow]\nviscosity_poise = 0\n", ["flow.viscosity_poise", "(0, 10] P"]),
        ("[flow]\nshear_rate_per_s = -100\n", ["flow.shear_rate_per_s", "(0, 100000] 1/s"]),
        ("[cell]\nradius_um = 101\n", ["cell.radius_um", "101", "(0, 100] µm"]),
        ("[scene]\nseed = -1\n", ["scene.seed", "-1", "[0, "]),
        ("[scene]\nseed = 2147483648\n", ["scene.seed", "[0, "]),
        ("[scene]\ncapacity = 0\n", ["scene.capacity", "[1, 65536]"]),
        ("[repulsion]\ndecay_length_angstrom = 0.05\n",
         ["repulsion.decay_length_angstrom", "[0.1, 1000] Å"]),
        ("[analysis]\npause_window_s = -0.033\n", ["analysis.pause_window_s", "(0, 100] s"]),
        # NaN and infinities
        ("[species.integrin]\ngamma_angstrom = nan\n",
         ["species.integrin.gamma_angstrom", "nan", "[0, 100] Å"]),
        ("[flow]\ntemperature_kelvin = nan\n", ["flow.temperature_kelvin", "(0, 400] K"]),
        ("[scene]\nduration_s = inf\n", ["scene.duration_s", "inf", "(0, 100000] s"]),
        ("[cell]\nroughness_nm = -inf\n", ["cell.roughness_nm", "[0, 1000] nm"]),
        ("[scene]\ndt_s = inf\n", ["scene.dt_s", "[1e-09, 0.0001] s (implicit)"]),
        # dt beyond the integrator's limit, duration shorter than dt
        ('[scene]\nintegrator = "explicit"\ndt_s = 2e-6\n',
         ["scene.dt_s", "explicit", "[1e-09, 1e-06] s"]),
        ('[scene]\nintegrator = "explicit"\n', ["scene.dt_s", "5e-05", "[1e-09, 1e-06] s"]),
        ("[scene]\ndt_s = 2e-4\n", ["scene.dt_s", "implicit", "[1e-09, 0.0001] s"]),
        ('[scene]\nintegrator = "implicit"\ndt_s = 1.5e-4\n', ["scene.dt_s", "[1e-09, 0.0001] s"]),
        ("[scene]\ndt_s = 0\n", ["scene.dt_s", "[1e-09, 0.0001] s (implicit)"]),
        ("[scene]\ndt_s = -1e-5\n", ["scene.dt_s", "[1e-09, 1e-06] s (explicit)"]),
        ("[scene]\nduration_s = 5e-6\n", ["scene.duration_s", "scene.dt_s", "[5e-05, 1e5] s"]),
        ("[scene]\nduration_s = 1e-5\ndt_s = 2e-5\n",
         ["scene.duration_s", "scene.dt_s", "[2e-05, 1e5] s"]),
        # structure
        ("flow = 5\n", ["[flow]", "table"]),
        ("species = 5\n", ["[species]", "[species.selectin]"]),
    ],
)
def test_error_names_key_and_allowed_range(text, fragments):
    message = scene_error(text)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"


def test_invalid_toml_is_a_scene_error():
    message = scene_error("[scene\nduration_s = 1\n")
    assert "not valid TOML" in message
    with pytest.raises(SceneError, match="scene.duration_s"):
        parse_scene("[scene]\nduration_s = 1979-05-27\n")


def _numeric_keys():
    for section, schema in SCHEMA.items():
        for name, key in schema.items():
            if key.choices is None:
                yield pytest.param(section, name, key, id=f"{section}.{name}")
    for species in ("selectin", "integrin"):
        for name, key in SPECIES_SCHEMA.items():
            if key.choices is None:
                yield pytest.param(f"species.{species}", name, key, id=f"{species}.{name}")


@pytest.mark.parametrize("section, name, key", list(_numeric_keys()))
def test_every_numeric_key_is_validated(section, name, key):
    """Every numeric key rejects wrong types, non-finite values and values out of its range
    with a message naming the key and the range, and accepts its closed bounds."""
    path = f"{section}.{name}"
    allowed = parameters_module.describe(key)
    integer = isinstance(key.default, int) and not isinstance(key.default, bool)
    bad = ['"1"', "true", "[1]", "nan", "inf", "-inf"]
    if integer:
        bad.append("1.0")
    if key.low is not None:
        bad.append(repr(key.low - 1 if integer else key.low - max(1.0, abs(key.low))))
        if key.low_open:
            bad.append(repr(key.low))
    if key.high is not None:
        bad.append(repr(key.high + 1 if integer else key.high * 2))
    for value in bad:
        message = scene_error(with_value(section, name, value))
        assert path in message, (value, message)
        assert allowed in message, (value, message)
    bounds = [] if key.low is None or key.low_open else [key.low]
    if key.high is not None:
        bounds.append(key.high)
    for value in bounds:
        literal = repr(int(value)) if integer else repr(float(value))
        parse_scene(with_value(section, name, literal))  # a closed bound is allowed


def test_range_texts():
    """Spot checks that the range text says which bounds are open."""
    describe = parameters_module.describe
    assert describe(SCHEMA["scene"]["duration_s"]) == "(0, 100000] s"
    assert describe(SCHEMA["flow"]["shear_rate_per_s"]) == "(0, 100000] 1/s"
    assert describe(SCHEMA["scene"]["integrator"]) == "one of 'implicit', 'explicit', 'pade'"


def test_dt_limits_are_the_documented_ones():
    assert DT_LIMIT_S == {"explicit": 1e-6, "implicit": 1e-4, "pade": 1e-4}
    assert parse_scene('[scene]\nintegrator = "explicit"\ndt_s = 1e-6\n').static.dt_s == 1e-6
    assert parse_scene('[scene]\nintegrator = "pade"\ndt_s = 1e-4\n').static.dt_s == 1e-4
    assert parse_scene('[scene]\nintegrator = "implicit"\ndt_s = 1e-4\n').static.dt_s == 1e-4
    assert parse_scene('[scene]\nintegrator = "explicit"\ndt_s = 5e-7\n').static.dt_s == 5e-7


def test_duration_equal_to_dt_is_allowed():
    scene = parse_scene("[scene]\nduration_s = 1e-5\ndt_s = 1e-5\n")
    assert scene.total_steps == 1


def test_integer_values_for_float_keys_become_floats():
    scene = parse_scene("[scene]\nduration_s = 1\n[flow]\nshear_rate_per_s = 50\n")
    assert scene.duration_s == 1.0 and isinstance(scene.duration_s, float)
    assert isinstance(scene.value_dict()["shear_rate_per_s"], float)
    seeded = parse_scene("[scene]\nseed = 2147483647\ncapacity = 65536\n")
    assert seeded.seed == 2**31 - 1 and seeded.static.capacity == 1 << 16
    assert isinstance(seeded.seed, int) and isinstance(seeded.static.capacity, int)


def test_species_error_names_the_species_key():
    message = scene_error("[species.integrin]\nkr0_per_s = 0\n")
    assert "species.integrin.kr0_per_s" in message and "(0, 1e+06] 1/s" in message
    message = scene_error("[species.selectin]\n[species.integrin]\ngamma_angstrom = 101\n")
    assert "species.integrin.gamma_angstrom" in message and "[0, 100] Å" in message


def test_load_scene_errors(tmp_path):
    with pytest.raises(OSError):
        load_scene(tmp_path / "missing.toml")
    path = tmp_path / "broken.toml"
    path.write_text("[scene\n", encoding="utf-8")
    with pytest.raises(SceneError, match="broken.toml"):
        load_scene(path)
    path.write_text("[scene]\ndt_s = 1e-3\n", encoding="utf-8")
    with pytest.raises(SceneError, match=r"scene\.dt_s"):
        load_scene(path)
    path.write_text(ISSUE_EXAMPLE, encoding="utf-8")
    assert load_scene(path).source == str(path)


def test_schema_table_lists_every_key():
    table = schema_table()
    for section, schema in SCHEMA.items():
        for name in schema:
            assert f"| {section}.{name} |" in table
    for name in SPECIES_SCHEMA:
        assert f"| species.NAME.{name} |" in table


# --- known gaps (see the report); strict, so a fix turns them into failures to un-mark --------


def test_species_entry_that_is_not_a_table():
    message = scene_error("[species]\nselectin = 5\n")
    assert "species.selectin" in message


def test_scene_without_species_is_a_free_sphere():
    """No [species.NAME] table: nothing binds, and the sphere moves at V_H (float32 rounding)."""
    from jaxad.simulate import simulate

    for text in ("species = {}\n", "[scene]\nduration_s = 0.001\n"):
        scene = parse_scene(text + ("[scene]\nduration_s = 0.001\n" if "species" in text else ""))
        assert scene.static.species == () and scene.parameters().species == {}
    result = simulate(scene, progress=False)
    assert result.mean_bonds == {} and abs(result.velocity_ratio[0] - 1.0) < 1e-5


def test_non_utf8_file_is_a_scene_error(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b"\xff\xfe[scene]\n")
    with pytest.raises(SceneError, match="latin1.toml"):
        load_scene(path)


def test_integer_ranges_are_printed_exactly():
    assert "[0, 2147483647]" in scene_error("[scene]\nseed = -1\n")
    assert "[1, 16777216]" in scene_error("[scene]\nchunk_steps = 0\n")
