"""How fast a moving or resting cell forms bonds (docs/design/model.md, "Formation while moving
and at rest"): the in-series slip factor, the rest fraction, the capture limit of the swept
flux, per-species E, and the pause counts that the fidelity scorecard reads."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxad.physics import formation, kinetics
from jaxad.scene import parse_scene
from jaxad.simulate import simulate
from jaxad.units import NANOMETRE

LENGTH, DIFFUSIVITY = 10 * NANOMETRE, 0.005
TRANSPORT_AT_REST = DIFFUSIVITY / LENGTH**2  # D/ℓ² = 50 1/s


def in_series(speed, on_rate, bound=20.0, rest_fraction=1.0):
    return kinetics.slip_on_rate_factor(speed, LENGTH, DIFFUSIVITY, "in_series", bound,
                                        rest_fraction, on_rate_per_s=on_rate)


def test_in_series_forward_rate_is_reaction_and_transport_in_series():
    """k_f0 × factor = k_in k_t / (k_in + k_t), k_in = E k_f0, k_t = D/ℓ² + |v|/ℓ (an
    independent evaluation of the two-step rate)."""
    for on_rate in (10.0, 84.0, 1000.0):
        for speed in (0.0, 1.0, 170.0):
            intrinsic, transport = 20.0 * on_rate, TRANSPORT_AT_REST + speed / LENGTH
            expected = intrinsic * transport / (intrinsic + transport)
            assert on_rate * in_series(speed, on_rate) == pytest.approx(expected, rel=1e-12)


def test_in_series_rate_at_rest_is_transport_limited_and_moving_one_reaction_limited():
    """At rest a fast reaction forms at ≈ D/ℓ² whatever k_f0 (within 1% for E k_f0 ≥ 100
    D/ℓ²); far above |v| = E k_f0 ℓ it forms at E k_f0."""
    rest = [on_rate * in_series(0.0, on_rate) for on_rate in (300.0, 1000.0, 3000.0)]
    assert max(rest) / min(rest) < 1.01 and rest[0] == pytest.approx(TRANSPORT_AT_REST, rel=0.01)
    for on_rate in (10.0, 1000.0):
        fast = 1e4 * 20.0 * on_rate * LENGTH
        assert in_series(fast, on_rate) == pytest.approx(20.0, rel=1e-3)
    # motion raises the rate by at most 1 + E k_f0 / (D/ℓ²): a slow reaction hardly gains,
    # a fast one gains almost that much
    gain = lambda k: in_series(1e4, k) / in_series(0.0, k)  # noqa: E731
    for on_rate in (0.01, 1000.0):
        bound = 1.0 + 20.0 * on_rate / TRANSPORT_AT_REST
        assert gain(on_rate) <= bound and gain(on_rate) == pytest.approx(bound, rel=0.2)


def test_rest_fraction_scales_the_factor_at_rest_only():
    for form in ("saturating", "one_plus_peclet"):
        factor = lambda v, e, f=form: kinetics.slip_on_rate_factor(  # noqa: E731
            v, LENGTH, 0.01, f, 20.0, e)
        assert factor(0.0, 0.3) == pytest.approx(0.3)
        assert factor(0.0, 1.0) == pytest.approx(1.0)
        fast = 1e6
        assert factor(fast, 0.3) == pytest.approx(factor(fast, 1.0), rel=1e-4)


@pytest.mark.parametrize("numpy", [True, False])
def test_swept_capture_rate_limits(numpy):
    """R₀ + F (1 − exp(−(R − R₀)/F)): the uncapped rate when R − R₀ ≪ F, R₀ + F when it is ≫ F,
    R₀ at rest (F = 0), and never above R or R₀ + F."""
    xp = np if numpy else jnp
    rest, flux = xp.asarray(2.0), xp.asarray(100.0)
    small = formation.swept_capture_rate(rest, rest + xp.asarray(0.01), flux)
    assert float(small) == pytest.approx(2.01, rel=1e-4)
    large = formation.swept_capture_rate(rest, rest + xp.asarray(1e6), flux)
    assert float(large) == pytest.approx(102.0, rel=1e-6)
    assert float(formation.swept_capture_rate(rest, rest + 5.0, xp.asarray(0.0))) == 2.0
    uncapped = xp.linspace(2.0, 1e4, 64)
    capped = np.asarray(formation.swept_capture_rate(rest, uncapped, flux))
    assert np.all(capped <= np.asarray(uncapped) * (1 + 1e-6))
    assert np.all(capped <= 102.0 * (1 + 1e-6)) and np.all(np.diff(capped) >= 0)


def test_swept_capture_rate_has_a_finite_derivative_at_rest():
    gradient = jax.grad(lambda v: formation.swept_capture_rate(
        1.0, 1.0 + 3.0 * v, formation.swept_flux(2.0, 0.2, v)))(0.0)
    assert np.isfinite(float(gradient))


def _translating(capture_limit, duration=0.02):
    """A cell that keeps moving near V_H: bonds so soft that they hold nothing and never
    break, with an on rate so fast (k_f0 5000 1/s raised up to 100× by slip: about 15 times
    the swept flux) that every swept molecule could bind many times over."""
    return parse_scene(f"""
[scene]
duration_s = {duration}
capacity = 16
[model]
slip_form = "saturating"
capture_limit = "{capture_limit}"
[species.selectin]
wall_density_per_um2 = 2.0
kr0_per_s = 1e-4
kf0_per_s = 5000.0
max_enhancement = 100.0
bond_stiffness_dyn_per_cm = 1e-6
""")


def test_a_moving_cell_binds_each_swept_molecule_at_most_once():
    """With the swept-flux limit a translating cell forms at most the molecules its disk sweeps,
    ρ · 2 r_c · (distance of the contact point over the wall), plus its rate at rest R₀ (the
    molecules already under it) and one disk's worth; without the limit, the closed-form rate
    forms more than the swept molecules (depletion by position alone does not hold it: a bond
    formed at the rim's rear leaves the disk at once)."""
    from jaxad.physics import hydrodynamics

    duration = 0.02
    capped = simulate(_translating("swept_flux", duration), seeds=np.arange(4))
    free = simulate(_translating("none", duration), seeds=np.arange(4))
    p = _translating("swept_flux").parameters()
    species = p.species["selectin"]
    gap = p.equilibrium_tip_gap_um()
    cutoff = formation.cutoff_separation(p.rest_length_um, species.reactive_compliance_um,
                                         p.spring_constant, p.thermal_energy)
    radius = float(np.sqrt(formation.contact_disk_radius_squared(gap, p.tip_radius_um, cutoff)))
    velocity, spin = hydrodynamics.free_motion(p.smooth_gap_um(gap), p.radius_um, p.viscosity,
                                               p.shear_rate_per_s)
    slip_distance = float(velocity - p.radius_um * spin) * duration
    at_rest = float(2.0 * formation.formation_rate_integral(
        gap, p.tip_radius_um, species.unstressed_on_rate_per_s, species.reactive_compliance_um,
        p.spring_constant, p.rest_length_um, p.thermal_energy)) * duration
    swept = 2.0 * 2 * radius * slip_distance + 2.0 * np.pi * radius**2
    assert np.all(capped.mean_velocity_um_per_s > 0.99 * float(velocity))  # it kept moving
    # Poisson margin: 3 standard deviations of the bound's count
    bound = swept + at_rest
    assert capped.formations["selectin"].mean() <= bound + 3 * np.sqrt(bound / 4)
    assert free.formations["selectin"].mean() > 2 * bound


def test_species_max_enhancement_defaults_to_the_shared_one_and_overrides_it():
    text = """
[slip_on_rate]
max_enhancement = 12.0
[species.selectin]
[species.integrin]
max_enhancement = 1.5
"""
    species = parse_scene(text).parameters().species
    assert float(species["selectin"].max_enhancement) == 12.0
    assert float(species["integrin"].max_enhancement) == 1.5


def test_pause_counts_match_the_trajectory():
    """The engine's pauses (runs of consecutive paused windows) and paused windows equal those
    recounted from the 1-ms trajectory, whose samples close the same 33-ms windows."""
    scene = parse_scene("""
[scene]
duration_s = 1.0
chunk_steps = 1000
effects = ["gravity", "repulsion", "slip_on_rate", "trajectory"]
[species.selectin]
wall_density_per_um2 = 10.0
[species.integrin]
wall_density_per_um2 = 1.0
""")
    result = simulate(scene, seeds=np.arange(3))
    window = scene.static.pause_window_steps // scene.static.trajectory_stride_steps
    distance = np.concatenate([np.zeros((3, 1)), result.trajectory["distance_um"]], axis=1)
    closed = (distance.shape[1] - 1) // window
    moved = distance[:, window:closed * window + 1:window] - distance[:, 0:closed * window:window]
    paused = moved / (window * 1e-3) < float(scene.parameters().pause_threshold_um_per_s)
    starts = paused & ~np.concatenate([np.zeros((3, 1), bool), paused[:, :-1]], axis=1)
    assert np.array_equal(result.windows, np.full(3, closed))
    np.testing.assert_array_equal(result.paused_fraction * result.windows, paused.sum(axis=1))
    np.testing.assert_array_equal(result.pauses, starts.sum(axis=1))
    assert np.all(result.pauses > 0)
    np.testing.assert_allclose(result.mean_pause_s, paused.sum(axis=1) * 0.033
                               / starts.sum(axis=1), rtol=1e-9)
