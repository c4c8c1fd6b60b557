"""The model conventions that decide the physics (docs/design/model.md): presets, the free-molecule
(depletion) rule, the on-rate convention, the slip factor's forms, the bond stiffness."""

import math

import numpy as np
import pytest

from jaxad.physics import formation, kinetics
from jaxad.scene import (
    CALIBRATED_BOND_STIFFNESS_DYN_PER_CM,
    CALIBRATED_SPECIES,
    SceneError,
    parse_scene,
)
from jaxad.simulate import simulate
from jaxad.units import DYN_PER_CM, NANOMETRE

DENSITIES_ONLY = """
[species.selectin]
wall_density_per_um2 = 10.0
kr0_per_s = 2.4
gamma_angstrom = 0.39
kf0_per_s = 84.0
"""


def test_a_scene_naming_only_the_source_constants_gets_the_calibrated_model():
    scene = parse_scene(DENSITIES_ONLY)
    static = scene.static
    assert static.has("slip_on_rate") and static.has("gravity") and static.has("repulsion")
    assert (static.depletion, static.on_rate, static.slip_form, static.capture_limit) == (
        "contact_disk", "per_molecule", "in_series", "swept_flux")
    species = scene.parameters().species["selectin"]
    assert float(species.bond_spring_constant) == pytest.approx(
        CALIBRATED_BOND_STIFFNESS_DYN_PER_CM["selectin"] * DYN_PER_CM, rel=1e-6)
    assert float(species.max_enhancement) == pytest.approx(
        CALIBRATED_SPECIES["selectin"]["max_enhancement"])


def test_literal_preset_reads_the_source_literally_and_keys_override_it():
    literal = parse_scene('[model]\npreset = "literal"\n' + DENSITIES_ONLY)
    assert not literal.static.has("slip_on_rate")
    assert literal.static.depletion == "all_bonds"
    parameters = literal.parameters()
    # the force law's stiffness is the on rate's σ (100 dyn/cm)
    assert float(parameters.species["selectin"].bond_spring_constant) == pytest.approx(
        float(parameters.spring_constant))
    mixed = parse_scene('[model]\npreset = "literal"\ndepletion = "contact_disk"\n'
                        + DENSITIES_ONLY + "bond_stiffness_dyn_per_cm = 2.0\n")
    assert mixed.static.depletion == "contact_disk"
    assert float(mixed.parameters().species["selectin"].bond_spring_constant) == pytest.approx(
        2.0 * DYN_PER_CM)


def test_previous_preset_is_the_model_before_the_search_and_keys_override_it():
    """`preset = "previous"` (docs/design/model.md, "Presets"): saturating slip without a
    capture limit, D 0.01 µm²/s, E 20 and σ_b 0.73 dyn/cm for both species; a key the scene
    sets wins, table keys (D) and species keys (σ_b) alike."""
    previous = parse_scene('[model]\npreset = "previous"\n' + DENSITIES_ONLY
                           + "[species.integrin]\n")
    assert (previous.static.slip_form, previous.static.capture_limit) == ("saturating", "none")
    parameters = previous.parameters()
    assert float(parameters.slip_diffusivity_um2_per_s) == pytest.approx(0.01)
    for name in ("selectin", "integrin"):
        assert float(parameters.species[name].bond_spring_constant) == pytest.approx(
            0.73 * DYN_PER_CM, rel=1e-6)
        assert float(parameters.species[name].max_enhancement) == pytest.approx(20.0)
    mixed = parse_scene('[model]\npreset = "previous"\n[slip_on_rate]\n'
                        'diffusivity_um2_per_s = 0.002\n' + DENSITIES_ONLY
                        + "bond_stiffness_dyn_per_cm = 2.0\n")
    assert float(mixed.parameters().slip_diffusivity_um2_per_s) == pytest.approx(0.002)
    assert float(mixed.parameters().species["selectin"].max_enhancement) == pytest.approx(20.0)
    assert float(mixed.parameters().species["selectin"].bond_spring_constant) == pytest.approx(
        2.0 * DYN_PER_CM)


@pytest.mark.parametrize("text, named", [
    ('[model]\npreset = "published"', "model.preset"),
    ('[model]\ndepletion = "nowhere"', "model.depletion"),
    ('[model]\nslip_form = "cubic"', "model.slip_form"),
    ("[species.selectin]\nbond_stiffness_dyn_per_cm = 0.0", "bond_stiffness_dyn_per_cm"),
    ("[slip_on_rate]\nmax_enhancement = 1.0", "max_enhancement"),
])
def test_bad_convention_keys_are_named(text, named):
    with pytest.raises(SceneError, match=named):
        parse_scene(text)


def test_saturating_slip_factor_is_linear_at_small_peclet_and_bounded():
    """E (1 + Pe) / (E + Pe): 1 at rest, slope (E − 1)/E at Pe → 0, E as Pe → ∞."""
    length, diffusivity, bound = 10 * NANOMETRE, 0.01, 20.0

    def factor(speed):
        return kinetics.slip_on_rate_factor(speed, length, diffusivity, "saturating", bound)

    assert factor(0.0) == pytest.approx(1.0)
    small = 1e-6  # Pe = 1e-6
    slope = (factor(small * diffusivity / length) - 1.0) / small
    assert slope == pytest.approx((bound - 1.0) / bound, rel=1e-5)
    assert factor(1e9) == pytest.approx(bound, rel=1e-6)
    speeds = np.linspace(0.0, 1e4, 50)
    assert np.all(np.diff(factor(speeds)) > 0) and np.all(factor(speeds) < bound)
    # the other forms
    speed = 340.0
    peclet = speed * length / diffusivity
    assert kinetics.slip_on_rate_factor(speed, length, diffusivity) == pytest.approx(1 + peclet)
    assert kinetics.slip_on_rate_factor(speed, length, diffusivity, "peclet") == pytest.approx(
        peclet)


def test_per_pair_on_rate_is_k_f0_times_partners_within_reach():
    scene = parse_scene('[model]\non_rate = "per_pair"\n' + DENSITIES_ONLY
                        + "cell_density_per_um2 = 500.0\nreach_area_nm2 = 2000.0\n")
    species = scene.parameters().species["selectin"]
    expected = 84.0 * 500.0 * 2000.0 * NANOMETRE**2
    assert float(species.on_rate_per_limiting_molecule("wall", "per_pair")) == pytest.approx(
        expected, rel=1e-6)
    assert float(species.on_rate_per_limiting_molecule("wall", "per_molecule")) == 84.0


def test_bonds_in_contact_disk_counts_by_wall_anchor_position():
    radius_squared = 0.2
    x = np.array([0.0, 0.3, 0.5, -0.44, 0.0])
    y = np.array([0.0, 0.3, 0.0, 0.0, 0.1])
    active = np.array([True, True, True, True, False])
    # inside: (0, 0) and (0.3, 0.3) [r² 0.18]; outside: 0.25 and 0.1936 < 0.2 is inside
    assert formation.bonds_in_contact_disk(x, y, active, radius_squared) == 3
    height = 0.02
    assert formation.contact_disk_radius_squared(0.0, 5.175, height) == pytest.approx(
        height * (2 * 5.175 - height))


def _translating_scene(depletion):
    """A sphere that keeps moving: bonds so soft that they hold nothing, and that never break
    in the run, at a fast on rate (raised ~18× by the saturating slip factor at the free
    sphere's speed, with no capture limit: the test is of depletion by position alone)."""
    return parse_scene(f"""
[scene]
duration_s = 0.02
capacity = 8
[model]
depletion = "{depletion}"
slip_form = "saturating"
capture_limit = "none"
[slip_on_rate]
diffusivity_um2_per_s = 0.01
max_enhancement = 20.0
[species.selectin]
wall_density_per_um2 = 3.0
kr0_per_s = 1e-4
kf0_per_s = 1000.0
bond_stiffness_dyn_per_cm = 1e-6
""")


def test_a_translating_cell_keeps_forming_bonds_after_its_first_disk_of_molecules():
    """Free molecules are counted by position: bonds left behind a moving cell do not deplete
    the disk under it. Under the old "all_bonds" rule formation stops at ρ·A_c."""
    moving = simulate(_translating_scene("contact_disk"), seeds=np.arange(2))
    static = _translating_scene("contact_disk")
    parameters = static.parameters()
    species = parameters.species["selectin"]
    cutoff = formation.cutoff_separation(parameters.rest_length_um,
                                         species.reactive_compliance_um,
                                         parameters.spring_constant, parameters.thermal_energy)
    disk_molecules = float(3.0 * formation.contact_disk_area(
        parameters.equilibrium_tip_gap_um(), parameters.tip_radius_um, cutoff))
    travelled = moving.mean_velocity_um_per_s * 0.02
    # the cell moved several disk diameters (~0.9 µm) and kept binding: far more bonds than
    # one disk holds (about 20 expected at ~1e3 formations/s, against 1.8 molecules per disk)
    assert np.all(travelled > 5.0)
    assert np.all(moving.formations["selectin"] > 5 * disk_molecules)
    assert np.all(moving.breakages["selectin"] == 0)
    assert not moving.overflow.any()  # capacity 8 was outgrown and rerun, never lost
    assert np.all(moving.capacity > 8) and np.all(moving.capacity_growths >= 1)
    capped = simulate(_translating_scene("all_bonds"), seeds=np.arange(2))
    assert np.all(capped.formations["selectin"] <= math.ceil(disk_molecules) + 2)


def test_finite_excess_side_caps_bonds_under_a_resting_cell():
    """"both_sides": the excess side's molecules over the disk are depleted too, so a finite
    cell-side density caps the bonds of a cell that is held still (no shear)."""
    def scene(depletion, cell_density):
        return parse_scene(f"""
[scene]
duration_s = 0.01
capacity = 64
effects = ["gravity", "repulsion"]
[flow]
shear_rate_per_s = 1e-3
[model]
depletion = "{depletion}"
[species.selectin]
wall_density_per_um2 = 100.0
cell_density_per_um2 = {cell_density}
kr0_per_s = 1e-4
kf0_per_s = 2000.0
""")
    wall_only = simulate(scene("contact_disk", 5.0), seeds=np.arange(2))
    both = simulate(scene("both_sides", 5.0), seeds=np.arange(2))
    parameters = scene("both_sides", 5.0).parameters()
    species = parameters.species["selectin"]
    cutoff = formation.cutoff_separation(parameters.rest_length_um,
                                         species.reactive_compliance_um,
                                         parameters.spring_constant, parameters.thermal_energy)
    largest_disk = float(formation.contact_disk_area(0.0, parameters.tip_radius_um, cutoff))
    assert np.all(both.max_bonds["selectin"] <= math.ceil(5.0 * largest_disk) + 2)
    assert np.all(wall_only.max_bonds["selectin"] > 3 * both.max_bonds["selectin"])
