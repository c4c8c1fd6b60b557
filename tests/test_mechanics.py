"""Mechanics: tethered balance, explicit against implicit, implicit at large dt, free motion.

Configurations are hand-placed, unbreakable bonds (no formation, no breakage), so each test
isolates the mechanics of `jaxad.step`.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import run_steps, tethered

from jaxad.integrators import INTEGRATORS
from jaxad.physics import forces, hydrodynamics
from jaxad.scene import parse_scene
from jaxad.simulate import simulate
from jaxad.step import FLAG_GAP_GUARD, make_step


def scene_text(integrator="implicit", precision="float64", dt=1e-6):
    return f"""
[scene]
dt_s = {dt}
integrator = "{integrator}"
precision = "{precision}"
[model]
preset = "literal"    # the source's 100 dyn/cm force law: a tether carries ~1e3 pN
[species.integrin]
kr0_per_s = 1e-30
kf0_per_s = 0.0
"""


def ring_bonds(count, radius_um=0.4, half_angle=0.5):
    """Wall anchors on an arc behind the contact point (x < 0), where rolling bonds sit."""
    angles = np.linspace(-half_angle, half_angle, count) if count > 1 else [0.0]
    return [(-radius_um * np.cos(a), radius_um * np.sin(a)) for a in angles]


def tensions(state, parameters):
    bonds = state.bonds["integrin"]
    geometry = forces.bond_geometry(bonds.wall_anchor_x, bonds.wall_anchor_y,
                                    bonds.extension_x, bonds.extension_y, state.tip_gap_um,
                                    parameters.tip_radius_um)
    return jnp.where(bonds.active, forces.bond_tension(geometry.length,
                                                       parameters.species["integrin"].bond_spring_constant,
                                                       parameters.rest_length_um), 0.0)


def total_load(state, parameters):
    """Generalized force on the sphere from all terms, computed from the physics layer alone."""
    bonds = state.bonds["integrin"]
    geometry = forces.bond_geometry(bonds.wall_anchor_x, bonds.wall_anchor_y,
                                    bonds.extension_x, bonds.extension_y, state.tip_gap_um,
                                    parameters.tip_radius_um)
    bond_load, _, _ = forces.bond_load_and_stiffness(geometry, bonds.active,
                                                     parameters.species["integrin"].bond_spring_constant,
                                                     parameters.rest_length_um)
    _, shear_load = hydrodynamics.sphere_wall_resistance(
        parameters.smooth_gap_um(state.tip_gap_um), parameters.radius_um,
        parameters.viscosity, parameters.shear_rate_per_s)
    normal = forces.repulsion_force(state.tip_gap_um, parameters.repulsion_force_scale_pn_um,
                                    parameters.repulsion_decay_per_um) - parameters.weight_pn
    return bond_load + shear_load + jnp.zeros(6).at[2].set(normal), shear_load


def record(parameters):
    return lambda state: (state.distance_um, tensions(state, parameters).sum())


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_tethered_sphere_reaches_force_and_torque_balance(precision, float64):
    static, parameters, state = tethered(scene_text("implicit", precision, 1e-5),
                                         ring_bonds(1, radius_um=0.41))
    step = jax.jit(make_step(static))
    final, (distance, _) = run_steps(step, state, parameters, 2000, record(parameters))
    load, shear_load = total_load(final, parameters)
    # Scales: the shear force on a sphere held at contact (~84 pN) and torque (~148 pN·µm).
    force_scale, torque_scale = float(shear_load[0]), float(shear_load[4])
    assert 70 < force_scale < 100 and 120 < torque_scale < 180
    # float64: the implicit fixed point balances to round-off of the ~1e3 pN bond tension;
    # float32: to ~1e-7 × 1e3 pN × lever arms (5 µm), i.e. 1e-3 of the scales.
    tolerance = 1e-9 if precision == "float64" else 2e-3
    assert np.all(np.abs(np.asarray(load[:3])) < tolerance * force_scale)
    assert np.all(np.abs(np.asarray(load[3:])) < tolerance * torque_scale)
    # It has stopped: over the last 5 ms it moves less than 1e-6 µm (float64) or creeps at the
    # float32 round-off floor (~3e-3 µm/s measured, docs/results/accuracy.md).
    creep = float(distance[-1] - distance[-500])
    assert abs(creep) < (1e-6 if precision == "float64" else 5e-5)
    # One bond holds the sphere with ~1e3 pN: the torque balance about the centre needs
    # T |p_x| ≈ a F_s + T_s with the anchor p_x ≈ −0.56 µm behind the centre.
    tension = float(tensions(final, parameters).sum())
    anchor_x = float(final.bonds["integrin"].wall_anchor_x[0])
    lever = (float(parameters.radius_um) * force_scale + torque_scale) / abs(anchor_x)
    assert tension == pytest.approx(lever, rel=0.05)


def test_explicit_and_implicit_agree_at_small_dt(float64):
    """The transient of a fresh tether: both integrators converge to the same curve."""
    curves = {}
    for integrator, dt in [("explicit", 1e-8), ("explicit", 1e-7), ("implicit", 1e-7),
                           ("implicit", 1e-6)]:
        static, parameters, state = tethered(scene_text(integrator, "float64", dt),
                                             ring_bonds(1, radius_um=0.41))
        steps_per_sample = round(1e-5 / dt)
        step = jax.jit(make_step(static))

        def sample(current, _, step=step, parameters=parameters, n=steps_per_sample):
            current, _ = run_steps(step, current, parameters, n, lambda s: 0.0)
            return current, (current.distance_um, tensions(current, parameters).sum())

        _, curve = jax.lax.scan(sample, state, None, length=100)  # 1 ms in 10 µs samples
        curves[(integrator, dt)] = np.asarray(curve)
    reference = curves[("explicit", 1e-8)]
    for key, curve in curves.items():
        # Euler's first-order error: relative deviation ~ dt / (bond relaxation time, ~1e-6 s
        # for one bond) over the transient; 1e-7 s gives a few %, 1e-6 s (implicit) ~10%
        # in the first microseconds, less once the tether has settled.
        dt = key[1]
        tolerance = 0.02 if dt <= 1e-7 else 0.1
        assert np.allclose(curve[0], reference[0], rtol=tolerance, atol=1e-4), key
        assert np.allclose(curve[1], reference[1], rtol=tolerance, atol=5.0), key
        # and they converge at first order: in the slow phase (last 0.5 ms, time scale
        # ~1 ms) the deviation is ~dt / 1e-3 s: 1e-4 for dt = 1e-7 s, 1e-3 for 1e-6 s
        assert np.allclose(curve[1][50:], reference[1][50:], rtol=max(2e-5, dt / 1e-3)), key


def test_implicit_is_stable_and_accurate_at_100_times_explicit_stable_dt(float64):
    """Ten bonds: explicit Euler is stable at 1e-7 s and not at 2e-7 s (docs/design/overview.md:
    ~2e-6 s / bonds); the linearly implicit step at 1e-5 s (100×) lands on the same steady
    tether."""
    bonds = ring_bonds(10)

    def run(integrator, dt, duration=2e-3):
        static, parameters, state = tethered(scene_text(integrator, "float64", min(dt, 1e-6)),
                                             bonds)
        static = dataclasses.replace(static, dt_s=dt)
        step = jax.jit(make_step(static))
        final, (distance, tension) = run_steps(step, state, parameters, round(duration / dt),
                                               record(parameters))
        return final, np.asarray(distance), np.asarray(tension)

    _, distance_stable, tension_stable = run("explicit", 1e-7)
    _, _, tension_unstable = run("explicit", 4e-7)
    final, distance_implicit, tension_implicit = run("implicit", 1e-5)
    steady = tension_stable[-1]
    assert 1000 < steady < 1500  # ten bonds share ~1.3e3 pN
    # explicit at 4e-7 s overshoots by more than half the steady tension and has not settled
    assert tension_unstable.max() > 1.5 * steady
    assert abs(tension_unstable[-1] - steady) > 0.01 * steady
    # implicit at 1e-5 s: monotone approach, no overshoot, same steady state to 1e-8
    assert tension_implicit.max() <= steady * (1 + 1e-8)
    assert tension_implicit[-1] == pytest.approx(steady, rel=1e-8)
    assert distance_implicit[-1] == pytest.approx(distance_stable[-1], rel=1e-8)
    assert int(final.flags) & FLAG_GAP_GUARD == 0


@pytest.mark.parametrize("integrator,dt", [("implicit", 1e-5), ("explicit", 1e-6)])
def test_free_sphere_translates_at_hydrodynamic_velocity(integrator, dt):
    """With no bonds (k_f0 = 0) the sphere stays at its equilibrium gap and moves at V_H."""
    scene = parse_scene(f"""
[scene]
duration_s = 0.01
dt_s = {dt}
integrator = "{integrator}"
[species.selectin]
kf0_per_s = 0.0
""")
    result = simulate(scene, progress=False)
    # float32: the per-step motion (3.4e-3 µm at 1e-5 s) summed with Kahan compensation; the
    # gap's equilibrium is exact, so the only error is round-off (1e-6 relative).
    assert result.velocity_ratio[0] == pytest.approx(1.0, rel=1e-5)
    assert result.formations["selectin"][0] == 0
    velocity, _ = hydrodynamics.free_motion(
        0.225 + float(scene.parameters().equilibrium_tip_gap_um()), 5.0, 1e-3, 100.0)
    assert result.mean_velocity_um_per_s[0] == pytest.approx(float(velocity), rel=1e-5)


def _linear_problem(seed=0):
    """A random 6-coordinate linear system R dq/dt = F + K q: R symmetric positive definite
    (the resistance's role), K symmetric negative definite (bond stiffness), F a load; scaled
    so that the relaxation rates of R⁻¹K span about 1e4–1e6 1/s, as bonds do."""
    generator = np.random.default_rng(seed)
    basis = np.linalg.qr(generator.normal(size=(6, 6)))[0]
    resistance = basis @ np.diag(generator.uniform(0.5, 2.0, 6)) @ basis.T
    basis = np.linalg.qr(generator.normal(size=(6, 6)))[0]
    stiffness = -basis @ np.diag(10.0 ** generator.uniform(4, 6, 6)) @ basis.T
    return resistance, stiffness, generator.normal(size=6)


def _exact_linear_displacement(resistance, stiffness, load, dt):
    """q(dt) of R dq/dt = F + K q from q = 0: dt φ₁(dt R⁻¹K) R⁻¹F, from the exponential of the
    augmented matrix [[A, b], [0, 0]] (Van Loan 1978), independent of any integrator."""
    from scipy.linalg import expm

    augmented = np.zeros((7, 7))
    augmented[:6, :6] = np.linalg.solve(resistance, stiffness) * dt
    augmented[:6, 6] = np.linalg.solve(resistance, load) * dt
    return expm(augmented)[:6, 6]


@pytest.mark.parametrize("integrator", ["implicit", "pade"])
def test_linear_step_error_has_the_schemes_order(integrator, float64):
    """One step on a linear system against its exact solution: implicit Euler approximates
    φ₁(z) by 1/(1 − z), a relative error O(z) (halving dt halves it); the [1/2] Padé step
    matches φ₁ to O(z²), a relative error O(z³) (halving dt divides it by ~8). In the stiff
    limit (dt ≫ every relaxation time) both land on the equilibrium displacement −K⁻¹F."""
    resistance, stiffness, load = _linear_problem()
    scheme = INTEGRATORS[integrator]

    def error(dt):
        approximate = np.asarray(scheme.displacement(jnp.asarray(resistance),
                                                     jnp.asarray(stiffness),
                                                     jnp.asarray(load), dt))
        exact = _exact_linear_displacement(resistance, stiffness, load, dt)
        return np.max(np.abs(approximate - exact)) / np.max(np.abs(exact))

    # dt·rate from ~0.01 to ~1 at 1e-6 s: the regime of a bond's relaxation at the defaults
    ratios = [error(dt) / error(dt / 2) for dt in (4e-7, 2e-7)]
    low, high = (1.6, 2.4) if integrator == "implicit" else (6.0, 10.0)
    assert all(low < ratio < high for ratio in ratios), ratios
    stiff = np.asarray(scheme.displacement(jnp.asarray(resistance), jnp.asarray(stiffness),
                                           jnp.asarray(load), 10.0))
    equilibrium = -np.linalg.solve(stiffness, load)
    assert np.allclose(stiff, equilibrium, rtol=1e-3, atol=1e-3 * np.abs(equilibrium).max())
