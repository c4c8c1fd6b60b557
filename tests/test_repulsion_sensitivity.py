"""The repulsion constants F0 and τ are our choice (the source's are garbled; docs/design/model.md);
the results must not depend on them within a factor of a few.

Chosen: F0 = 0.05 pN·µm and 1/τ = 5 Å, so that the 0.257 pN weight rests at a tip gap of
3.0 nm and a load of 1e3 pN at 0.05 nm (F ≈ F0/ε): no bond load pushes through.
"""

import dataclasses

import jax
import numpy as np
import pytest
from conftest import run_steps, tethered
from test_mechanics import ring_bonds, scene_text, tensions

from jaxad.physics import formation
from jaxad.step import make_step

FACTORS = (1 / 3, 1.0, 3.0)


def scaled(parameters, force_factor, decay_factor):
    return dataclasses.replace(
        parameters,
        repulsion_force_scale_pn_um=parameters.repulsion_force_scale_pn_um * force_factor,
        repulsion_decay_per_um=parameters.repulsion_decay_per_um * decay_factor)


def test_defaults_hold_the_weight_at_a_few_nanometres(float64):
    _, parameters, _ = tethered(scene_text(), [])
    assert float(parameters.equilibrium_tip_gap_um()) == pytest.approx(3.0e-3, rel=0.02)


@pytest.mark.parametrize("force_factor", FACTORS)
@pytest.mark.parametrize("decay_factor", FACTORS)
def test_free_velocity_and_formation_rate_are_insensitive(force_factor, decay_factor, float64):
    _, base, _ = tethered(scene_text(), [])
    parameters = scaled(base, force_factor, decay_factor)
    gap = float(parameters.equilibrium_tip_gap_um())
    assert 0.5e-3 < gap < 15e-3  # a few nm, well below λ = 20 nm
    # V_H depends on the gap only through ln(δ/a), δ ≈ 228 nm: a 10 nm shift moves it ~1.5%
    assert float(parameters.hydrodynamic_velocity_um_per_s()) == pytest.approx(
        float(base.hydrodynamic_velocity_um_per_s()), rel=0.02)
    # with the paraboloid measure dA = 2π a_tip ds the closed form does not depend on ε at all
    # while the on rate's Gaussian lies inside [ε, s_c] (ε < λ − γ − 5 widths ≈ 19 nm)
    species = base.species["integrin"]

    def rate(p):
        return float(formation.formation_rate_integral(
            p.equilibrium_tip_gap_um(), p.tip_radius_um, species.unstressed_on_rate_per_s,
            species.reactive_compliance_um, p.spring_constant, p.rest_length_um,
            p.thermal_energy))

    assert rate(parameters) == pytest.approx(rate(base), rel=1e-6)


@pytest.mark.parametrize("force_factor,decay_factor", [(1 / 3, 1 / 3), (3.0, 3.0), (3.0, 1 / 3),
                                                       (1 / 3, 3.0)])
def test_tether_force_is_insensitive(force_factor, decay_factor, float64):
    """A sphere held by one bond: the bond's steady tension (~1e3 pN) and the lever arm are set
    by the shear, not by the wall's softness."""
    results = {}
    for factors in [(1.0, 1.0), (force_factor, decay_factor)]:
        static, parameters, state = tethered(scene_text("implicit", "float64", 1e-5),
                                             ring_bonds(1, radius_um=0.41))
        parameters = scaled(parameters, *factors)
        step = jax.jit(make_step(static))
        final, _ = run_steps(step, state, parameters, 1000, lambda s: 0.0)
        results[factors] = (float(tensions(final, parameters).sum()),
                            float(final.distance_um), float(final.tip_gap_um))
    base, other = results[(1.0, 1.0)], results[(force_factor, decay_factor)]
    assert other[0] == pytest.approx(base[0], rel=0.01)  # tension within 1%
    assert other[1] == pytest.approx(base[1], abs=0.01)  # stop position within 10 nm
    assert other[2] < 1e-3 and base[2] < 1e-3  # pulled to sub-nm gaps, never through
    assert np.isfinite(other).all()
