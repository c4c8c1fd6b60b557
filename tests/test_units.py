"""Units and dimensions: code-unit constants, and the scaling of every load with radius,
viscosity and shear rate (a lost factor of a³ or μ must fail here)."""

import numpy as np
import pytest

from jaxad import units
from jaxad.physics import forces, hydrodynamics
from jaxad.scene import parse_scene


def test_code_unit_constants():
    assert units.thermal_energy(298.0) == pytest.approx(4.114e-3, rel=1e-3)  # pN·µm
    assert units.ANGSTROM == 1e-4 and units.NANOMETRE == 1e-3  # µm
    assert 100 * units.DYN_PER_CM == 1e5  # pN/µm
    assert 0.01 * units.POISE == 1e-3  # pN·s/µm²
    # the orders of magnitude of docs/design/overview.md: weight of a 5 µm sphere with Δρ 0.05 g/cm³
    assert forces.buoyant_weight(5.0, 0.05) == pytest.approx(0.257, rel=2e-3)


def loads(radius, viscosity, shear_rate, gap_over_radius=0.045):
    _, shear = hydrodynamics.sphere_wall_resistance(
        gap_over_radius * radius, radius, viscosity, shear_rate)
    return np.asarray(shear), float(forces.buoyant_weight(radius, 0.05))


@pytest.mark.parametrize("factor", [0.5, 2.0, 3.0])
def test_loads_scale_as_the_formulas_say(factor):
    shear, weight = loads(5.0, 1e-3, 100.0)
    # radius (at fixed δ/a): shear force 6πμa·h·G·f_s ∝ a², shear torque 4πμa³G·t_s ∝ a³,
    # weight ∝ a³
    scaled, scaled_weight = loads(5.0 * factor, 1e-3, 100.0)
    assert scaled[0] == pytest.approx(shear[0] * factor**2, rel=1e-12)
    assert scaled[4] == pytest.approx(shear[4] * factor**3, rel=1e-12)
    assert scaled_weight == pytest.approx(weight * factor**3, rel=1e-12)
    # viscosity and shear rate: both loads linear
    for index in (0, 4):
        assert loads(5.0, 1e-3 * factor, 100.0)[0][index] == pytest.approx(
            shear[index] * factor, rel=1e-12)
        assert loads(5.0, 1e-3, 100.0 * factor)[0][index] == pytest.approx(
            shear[index] * factor, rel=1e-12)
    # and the shear load on the sphere held near contact is "about 84 pN" (docs/design/overview.md)
    # (82.2 pN at the resting δ/a = 0.045, where f_s = 1.668 rather than its contact 1.70)
    assert shear[0] == pytest.approx(84.0, rel=0.05)


def test_free_velocity_scales_with_shear_rate_and_radius_not_viscosity():
    """V_H = G h · U(δ/a): linear in G, independent of μ, and ∝ a at fixed δ/a."""
    base = float(hydrodynamics.free_motion(0.225, 5.0, 1e-3, 100.0)[0])
    assert float(hydrodynamics.free_motion(0.225, 5.0, 1e-3, 250.0)[0]) == pytest.approx(
        2.5 * base, rel=1e-12)
    assert float(hydrodynamics.free_motion(0.225, 5.0, 7e-3, 100.0)[0]) == pytest.approx(
        base, rel=1e-12)
    assert float(hydrodynamics.free_motion(0.45, 10.0, 1e-3, 100.0)[0]) == pytest.approx(
        2 * base, rel=1e-12)


def test_scene_converts_user_units_to_code_units():
    scene = parse_scene("""
[flow]
viscosity_poise = 0.02
[bonds]
spring_constant_dyn_per_cm = 50.0
rest_length_nm = 30.0
[species.selectin]
gamma_angstrom = 2.0
""")
    parameters = scene.parameters()
    assert float(parameters.viscosity) == pytest.approx(2e-3)
    assert float(parameters.spring_constant) == pytest.approx(5e4)
    assert float(parameters.rest_length_um) == pytest.approx(0.03)
    assert float(parameters.species["selectin"].reactive_compliance_um) == pytest.approx(2e-4)
    # τ from the decay length 5 Å: 1 / 5e-4 µm
    assert float(parameters.repulsion_decay_per_um) == pytest.approx(2000.0)
