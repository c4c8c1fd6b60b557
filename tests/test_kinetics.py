"""Bond kinetics (jaxad.physics.kinetics, jaxad.numerics.kahan_add) and bond breakage through
the real step (jaxad.step, docs/design/model.md, "Bonds"; docs/design/algorithms.md, item 2).

What is checked:
- Bell's off rate and Dembo's on rate against their closed forms and the table of
  docs/design/overview.md;
- Kahan summation in float32 under jit + lax.scan against the exact (float64) sum over 1e6
  steps, and naive float32 summation failing the same bound (the compensation survives XLA);
- bond lifetimes at constant force through `jaxad.step.make_step`: each bond breaks at the step
  where its float64-predicted hazard k_r·t passes its Exp(1) threshold, the lifetimes are
  exponential (KS) with mean 1/k_r, k_r = k_r0 exp(γF/kT), in float32 and float64, while the
  tension stays constant;
- a hazard accumulated over 1e5 (default) and 1e6 (slow) float32 steps.

Statistical tests use fixed seeds (deterministic); means are allowed 4.5 standard errors
(two-sided 7e-6 under the null hypothesis), KS tests need p > ALPHA = 1e-4.

Units: µm, s, pN; kT in pN·µm.
"""

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxad import simulate
from jaxad.numerics import kahan_add
from jaxad.physics import forces, kinetics
from jaxad.scene import parse_scene
from jaxad.step import make_step
from jaxad.units import ANGSTROM, DYN_PER_CM, NANOMETRE, thermal_energy

KT = thermal_energy(298.0)  # 4.114e-3 pN·µm
GAMMA = 0.39 * ANGSTROM  # selectin reactive compliance
SIGMA = 100 * DYN_PER_CM
REST = 20 * NANOMETRE
ALPHA = 1e-4
Z_MAX = 4.5


# ------------------------------------------------------------------------------------------
# 1. Closed forms
# ------------------------------------------------------------------------------------------
def test_bell_off_rate_matches_design_table():
    """A 100 pN bond with γ = 0.39 Å at 298 K: k_r/k_r0 = e^(γF/kT) = e^0.948, the
    'e^0.95' of docs/design/overview.md (given to 2 digits, hence ±0.005 on the exponent); the
    exponent itself to 1e-12 relative of its independent value γF/kT (float64 rounding)."""
    ratio = kinetics.bell_off_rate(2.4, GAMMA, 100.0, KT) / 2.4
    exponent = GAMMA * 100.0 / KT
    assert math.log(ratio) == pytest.approx(exponent, rel=1e-12)
    assert abs(exponent - 0.95) <= 0.005
    # kT at 298 K as docs/design/units.md gives it, to 3 digits
    assert abs(KT - 4.11e-3) <= 0.005e-3


def test_bell_off_rate_limits_and_symmetry():
    """k_r(0) = k_r0 exactly; k_r depends on |F| only (compression also pushes apart); ln k_r is
    linear in |F| with slope γ/kT (1e-12, float64 rounding); γ = 0 gives k_r0 at any load.
    The JAX float32 path agrees to 1e-6 relative (exp of an exponent ≤ 10 carries a few
    float32 ulps, 6e-8 each, of the result and of the exponent, whose error the exponential
    turns into a relative one: 3e-7 · (1 + γ|F|/kT), up to 29 here, with γ = 4 Å)."""
    force = np.linspace(-300.0, 300.0, 61)
    rate = kinetics.bell_off_rate(2.4, GAMMA, force, KT)
    assert kinetics.bell_off_rate(2.4, GAMMA, 0.0, KT) == 2.4
    np.testing.assert_array_equal(rate, rate[::-1])
    np.testing.assert_allclose(np.log(rate / 2.4), GAMMA * np.abs(force) / KT, rtol=1e-12,
                               atol=1e-15)
    np.testing.assert_array_equal(kinetics.bell_off_rate(2.4, 0.0, force, KT), 2.4)
    rate32 = kinetics.bell_off_rate(jnp.float32(2.4), jnp.float32(4 * ANGSTROM),
                                    jnp.asarray(force, jnp.float32), jnp.float32(KT))
    assert rate32.dtype == jnp.float32
    exact = kinetics.bell_off_rate(2.4, 4 * ANGSTROM, force, KT)
    tolerance = 3e-7 * (1 + 4 * ANGSTROM * np.abs(force) / KT)
    assert np.all(np.abs(np.asarray(rate32, np.float64) / exact - 1) <= tolerance)


@pytest.mark.parametrize("gamma", [0.0, GAMMA, 4 * ANGSTROM])
def test_dembo_on_rate_peak_and_symmetry(gamma):
    """k_f = k_f0 exp[σ x (γ − x/2)/kT], x = |L − λ|:
    - k_f(λ) = k_f0 exactly (an unstretched bond forms at the intrinsic rate);
    - symmetric in L − λ (1e-10 relative: rounding of L − λ, ~1e-18 µm, times the exponent's
      slope ≤ 1e4 /µm);
    - the maximum over L is at L = λ ± γ (on a 1e-3 Å grid: to within one grid step) with
      value k_f0 e^(σγ²/2kT);
    - ln(k_f/k_f0) = σγ²/2kT − σ(x − γ)²/2kT, a Gaussian of width sqrt(kT/σ) about λ ± γ
      (1e-12 absolute on the exponent: float64 rounding of terms ≤ 30)."""
    k0 = 84.0
    assert kinetics.dembo_on_rate(k0, gamma, SIGMA, REST, REST, KT) == k0
    offsets = np.linspace(0.0, 2 * NANOMETRE, 20_001)  # 1e-3 Å steps
    above = kinetics.dembo_on_rate(k0, gamma, SIGMA, REST, REST + offsets, KT)
    below = kinetics.dembo_on_rate(k0, gamma, SIGMA, REST, REST - offsets, KT)
    np.testing.assert_allclose(above, below, rtol=1e-10)
    step = offsets[1]
    assert abs(offsets[np.argmax(above)] - gamma) <= step
    assert abs(offsets[np.argmax(below)] - gamma) <= step
    peak = kinetics.dembo_on_rate(k0, gamma, SIGMA, REST, REST + gamma, KT)
    assert peak == pytest.approx(k0 * math.exp(SIGMA * gamma**2 / (2 * KT)), rel=1e-13)
    assert np.all(above <= peak * (1 + 1e-15))
    gaussian = SIGMA * gamma**2 / (2 * KT) - SIGMA * (offsets - gamma) ** 2 / (2 * KT)
    np.testing.assert_allclose(np.log(above / k0), gaussian, rtol=0, atol=1e-12)


def test_slip_on_rate_factor_is_first_order_in_peclet():
    """Enhancement 1 + Pe, Pe = |v| ℓ / D (Chang & Hammer 1999 at small Pe): 1 at rest, linear
    in speed with slope ℓ/D (exact up to float64 rounding, 1e-15)."""
    speed = np.array([0.0, 1.0, 10.0, 100.0])  # µm/s
    factor = kinetics.slip_on_rate_factor(speed, 10 * NANOMETRE, 0.1)
    np.testing.assert_allclose(factor, 1.0 + speed * 0.01 / 0.1, rtol=1e-15)
    assert factor[0] == 1.0


# ------------------------------------------------------------------------------------------
# 2. Kahan accumulation under XLA
# ------------------------------------------------------------------------------------------
@jax.jit
def scanned_sums(increments):
    """(Kahan total, naive total) of float32 increments, one addition per scan step."""
    def body(carry, increment):
        total, compensation, naive = carry
        total, compensation = kahan_add(total, compensation, increment)
        return (total, compensation, naive + increment), None

    zero = jnp.zeros((), increments.dtype)
    (total, _, naive), _ = jax.lax.scan(body, (zero, zero, zero), increments)
    return total, naive


@pytest.mark.parametrize("varying", [False, True])
def test_kahan_sum_survives_jit_and_scan(varying):
    """1e6 float32 increments of ~1e-6 (the hazard of a bond with k_r dt = 1e-6 over its
    lifetime, docs/design/algorithms.md, item 2): the compensated total equals the exact sum of the
    same float32 increments (float64, exact to 1e-16) within 1e-6 relative (Kahan's bound is 2 ulps
    = 1.2e-7 plus n ε² ≈ 1e-8); the naive float32 sum misses it by > 1e-4, 100 times that bound
    (each addition to a total near 1 rounds the increment to a multiple of 6e-8, by up to 3%; with a
    constant increment it errs the same way for a whole binade). Measured: Kahan ≤ 6e-8, naive
    1.5e-2 (constant) and 2.3e-4 (varying increments)."""
    steps = 1_000_000
    increments = np.full(steps, 1e-6, np.float32)
    if varying:  # increments of 0.5e-6 to 1.5e-6, so that no rounding pattern repeats
        increments = (1e-6 * (1 + 0.5 * np.sin(np.arange(steps) * 0.37))).astype(np.float32)
    exact = np.sum(increments.astype(np.float64))
    total, naive = scanned_sums(jnp.asarray(increments))
    assert total.dtype == jnp.float32
    assert abs(float(total) / exact - 1) <= 1e-6
    assert abs(float(naive) / exact - 1) >= 1e-4


# ------------------------------------------------------------------------------------------
# 3. Bond lifetimes at constant force through the real step
# ------------------------------------------------------------------------------------------
UNSTRESSED_OFF_RATE = 10.0  # 1/s: the law tested holds for any k_r0; selectin's 2.4 /s would
# take 4× the steps (the run lasts until the largest of 1000 Exp(1) thresholds, ~7.5 / k_r)
LIFETIME_DT = 1e-4  # s, the implicit integrator's limit: k_r dt ≤ 6.7e-3 up to 200 pN
VISCOSITY = 1e12  # pN·s/µm², 1e15 × water. The bonds pull the sphere down at N F M_zz, with
# M_zz ≈ δ/(6πμa²) the normal mobility; over the run it creeps by M_zz Σ F t_i = M_zz N F / k_r,
# which relaxes every tension by σ times that: 6e-7 pN here (1000 bonds at 200 pN), but
# 0.6 pN with μ = 1e6 and 6e-4 pN with μ = 1e9 (measured).


def held_cell(precision, dt, count, off_rate, gamma, force):
    """(static, parameters, state) of a cell that cannot move, holding `count` vertical bonds
    of tension `force` (pN), with no shear, gravity, repulsion or formation (k_f0 = 0)."""
    scene = parse_scene({"scene": {"effects": [], "precision": precision, "dt_s": dt},
                         "species": {"selectin": {}}})
    static = dataclasses.replace(scene.static, events_per_chunk=4, capacity=count)
    dtype = static.dtype
    parameters = scene.parameters()
    species = dataclasses.replace(
        parameters.species["selectin"],
        unstressed_off_rate_per_s=jnp.asarray(off_rate, dtype),
        reactive_compliance_um=jnp.asarray(gamma, dtype),
        unstressed_on_rate_per_s=jnp.asarray(0.0, dtype),
    )
    parameters = dataclasses.replace(
        parameters, viscosity=jnp.asarray(VISCOSITY, dtype),
        shear_rate_per_s=jnp.asarray(0.0, dtype), species={"selectin": species},
    )
    state = simulate.initial_state(static, parameters)
    # a vertical bond of length L = λ + F/σ has its anchors at the radius where the tip sphere
    # is L above the wall: r² = h (2 a_tip − h), h = L − ε; spread evenly in angle
    gap, tip = float(state.tip_gap_um), float(parameters.tip_radius_um)
    height = (float(parameters.rest_length_um)
              + force / float(parameters.species["selectin"].bond_spring_constant) - gap)
    radius = math.sqrt(height * (2 * tip - height))
    angle = 2 * math.pi * np.arange(count) / count
    bonds = dataclasses.replace(
        state.bonds["selectin"], active=jnp.ones(count, bool),
        wall_anchor_x=jnp.asarray(radius * np.cos(angle), dtype),
        wall_anchor_y=jnp.asarray(radius * np.sin(angle), dtype),
    )
    return static, parameters, dataclasses.replace(state, bonds={"selectin": bonds})


def with_thresholds(state, thresholds):
    bonds = dataclasses.replace(state.bonds["selectin"], threshold=jnp.asarray(thresholds))
    return dataclasses.replace(state, bonds={"selectin": bonds})


def tensions(state, parameters):
    """Tension (pN) of every slot, from `jaxad.physics.forces`."""
    bonds = state.bonds["selectin"]
    geometry = forces.bond_geometry(bonds.wall_anchor_x, bonds.wall_anchor_y, bonds.extension_x,
                                    bonds.extension_y, state.tip_gap_um,
                                    parameters.tip_radius_um)
    return forces.bond_tension(geometry.length,
                               parameters.species["selectin"].bond_spring_constant,
                               parameters.rest_length_um)


@functools.cache
def compiled_runner(static):
    """Jitted `run(parameters, state, max_steps)`: the real step until every bond broke (or
    `max_steps`). Returns the final state, each slot's breaking step (0-based: it broke during
    that step, at time (n + 1) dt; −1 if never) and the extreme tensions of active bonds over
    the run. Cached per static config: each compiles once (~3 s)."""
    step = make_step(static)

    def run(parameters, state, max_steps):
        velocity = parameters.hydrodynamic_velocity_um_per_s()

        def running(carry):
            return jnp.any(carry[0].bonds["selectin"].active) & (carry[0].step_index
                                                                 < max_steps)

        def body(carry):
            current, broke_at, low, high = carry
            new = step(current, parameters, velocity)
            was, now = current.bonds["selectin"].active, new.bonds["selectin"].active
            broke_at = jnp.where(was & ~now, current.step_index, broke_at)
            tension = tensions(new, parameters)
            low = jnp.minimum(low, jnp.min(jnp.where(now, tension, jnp.inf)))
            high = jnp.maximum(high, jnp.max(jnp.where(now, tension, -jnp.inf)))
            return new, broke_at, low, high

        initial = tensions(state, parameters)
        carry = (state, jnp.full(initial.shape, -1, jnp.int32), jnp.min(initial),
                 jnp.max(initial))
        return jax.lax.while_loop(running, body, carry)

    return jax.jit(run)


def check_lifetimes(precision, force, count, seed):
    """Lifetimes of `count` bonds at `force` pN: per bond, in distribution and in the mean."""
    with jax.enable_x64(precision == "float64"):
        static, parameters, state = held_cell(precision, LIFETIME_DT, count,
                                              UNSTRESSED_OFF_RATE, GAMMA, force)
        thresholds = np.random.default_rng(seed).exponential(size=count).astype(static.dtype)
        state = with_thresholds(state, thresholds)
        kT = float(parameters.thermal_energy)
        off_rate = UNSTRESSED_OFF_RATE * math.exp(GAMMA * force / kT)  # float64, independent
        per_step = off_rate * LIFETIME_DT
        max_steps = int(thresholds.max() / per_step) + 10
        final, broke_at, low, high = compiled_runner(static)(parameters, state, max_steps)
        broke_at = np.asarray(broke_at)
        low, high = float(low), float(high)

    # every bond broke, none formed, nothing was flagged (no gap guard, no non-finite step)
    assert np.all(broke_at >= 0)
    assert int(final.flags) == 0
    reducers = final.reducers.species["selectin"]
    assert int(reducers.breakages) == count and int(reducers.formations) == 0

    # the tension stayed at F: float32 resolves a 20 nm bond to 1 ulp = 1.9e-9 µm, i.e.
    # σ·ulp = 1.9e-4 pN; allowed 1e-3 pN (≈ 5 ulps), which moves k_r by γ·1e-3/kT = 1e-5.
    # float64: 1e-5 pN, above the creep of ≤ 7e-7 pN (see VISCOSITY; measured 1.4e-7 pN).
    tolerance = 1e-3 if precision == "float32" else 1e-5
    assert force - tolerance <= low <= high <= force + tolerance, (low, high)

    # per bond: it breaks in the first step whose accumulated hazard k_r (n + 1) dt reaches its
    # threshold E: n = ceil(E / (k_r dt)) − 1, predicted in float64. Off by one step at most,
    # where E / (k_r dt) is within the float32 rounding of k_r and of the sum (≤ 1e-6 relative,
    # i.e. ≤ 0.01 of a step here) of an integer.
    predicted = np.ceil(thresholds.astype(np.float64) / per_step) - 1
    assert np.max(np.abs(broke_at - predicted)) <= 1
    assert np.mean(broke_at == predicted) >= 0.99

    # in distribution: lifetimes (n + 1) dt are Exp(k_r) up to the step (k_r dt ≤ 6.7e-3 moves
    # the CDF by ≤ 6.7e-3, far below the KS test's resolution, 0.07 for 1000 bonds at ALPHA)
    lifetimes = (broke_at + 1) * LIFETIME_DT
    ks = stats.kstest(lifetimes, stats.expon(scale=1 / off_rate).cdf)
    assert ks.pvalue > ALPHA
    # mean of the discretized law, dt / (1 − e^(−k_r dt)) = 1/k_r + dt/2 + O(dt²), SE 1/(k_r √N)
    expected = LIFETIME_DT / -math.expm1(-per_step)
    assert abs(lifetimes.mean() - expected) <= Z_MAX * (1 / off_rate) / math.sqrt(count)
    # the reducer sums the same lifetimes (ages are naive float32 sums, see
    # test_float32_bond_age_is_accurate: ~1e-4 relative at these ages; float64 rounding)
    total = float(reducers.lifetime_sum_s)
    assert total == pytest.approx(lifetimes.sum(), rel=1e-3 if precision == "float32" else 1e-9)
    return dict(mean_times_rate=lifetimes.mean() * off_rate, ks_pvalue=ks.pvalue,
                exact_steps=np.mean(broke_at == predicted), tension_range=(low - force,
                                                                           high - force),
                reducer_error=total / lifetimes.sum() - 1)


LIFETIME_CASES = [("float32", 0.0), ("float32", 50.0), ("float32", 200.0), ("float64", 200.0)]


@pytest.mark.parametrize(("precision", "force"), LIFETIME_CASES)
def test_bond_lifetimes_at_constant_force(precision, force):
    """1000 bonds held at 0, 50 or 200 pN (k_r = 10, 16.1, 66.6 /s): lifetimes exponential with
    mean 1/k_r (SE 3.2%), k_r = k_r0 exp(γF/kT), each bond breaking at its predicted step.

    Measured (float32): mean·k_r = 1.009, 0.988, 0.978 (each within 0.8 SE), KS p = 1.00,
    0.30, 0.77; 100%, 99.9%, 99.8% of the bonds break at exactly the predicted step (the rest
    one step off); tension within 3.4e-4 pN of F. float64 at 200 pN: the same lifetimes (same
    thresholds), 100% exact steps, tension within 1.4e-7 pN."""
    check_lifetimes(precision, force, 1000, seed=int(force) + 1)


@pytest.mark.slow
@pytest.mark.parametrize(("precision", "force", "count", "seed"), [
    ("float64", 0.0, 1000, 1), ("float64", 50.0, 1000, 51), ("float32", 100.0, 4000, 107)])
def test_bond_lifetimes_at_constant_force_large(precision, force, count, seed):
    """As above, the remaining float64 forces (the float32 cases' thresholds) and 4000 float32
    bonds at 100 pN (SE 1.6%).

    Measured: float64 gives the float32 lifetimes (mean·k_r 1.009, 0.988), 100% exact steps,
    tension within 1.4e-7 pN; 4000 bonds at 100 pN: mean·k_r = 0.986 (0.9 SE), KS p = 0.87,
    99.98% exact steps."""
    check_lifetimes(precision, force, count, seed)


# ------------------------------------------------------------------------------------------
# 4. A hazard accumulated over 1e5 / 1e6 float32 steps
# ------------------------------------------------------------------------------------------
def check_long_hazard(steps_per_unit_hazard, threshold):
    """One bond, k_r dt = 1 / `steps_per_unit_hazard`, Exp(1) threshold `threshold`: breaking
    step through the float32 step vs float64 arithmetic, and vs a naive float32 sum."""
    dt = 1e-5
    off_rate = 1.0 / (steps_per_unit_hazard * dt)
    # γ = 0: k_r is then exactly k_r0 whatever the float32 rounding of the tension (with γ =
    # 0.39 Å, 1 ulp of tension moves k_r by 2e-6, ~2 steps in 1e6)
    static, parameters, state = held_cell("float32", dt, 1, off_rate, 0.0, 0.0)
    threshold32 = np.float32(threshold)
    state = with_thresholds(state, np.full(1, threshold32))
    per_step = off_rate * dt  # float64
    predicted = math.ceil(np.float64(threshold32) / per_step) - 1
    _, broke_at, _, _ = compiled_runner(static)(parameters, state, 2 * predicted)
    broke_at = int(broke_at[0])
    # float32 k_r dt is within 1.5 ulps (9e-8) of the float64 one: ≤ 0.1 step at 1e6 steps,
    # plus ±1 where the sum crosses the threshold. Far inside the 1e-4 relative asked for.
    assert abs(broke_at - predicted) <= 1, (broke_at, predicted)
    # the test has power: a naive float32 sum of the same increment misses by > 1e-4
    naive = np.cumsum(np.full(2 * predicted, np.float32(per_step), np.float32),
                      dtype=np.float32)
    naive_step = int(np.argmax(naive >= threshold32))
    assert abs(naive_step - predicted) > 1e-4 * predicted
    return broke_at, predicted, naive_step


@pytest.mark.hard
def test_hazard_over_1e5_float32_steps():
    """k_r dt = 1e-5, threshold 0.9: breaks at the float64-predicted step ±1. Measured: step
    89,999 as predicted; a naive float32 sum would break at 89,914 (−9.4e-4 relative)."""
    check_long_hazard(100_000, 0.9)


@pytest.mark.hard
@pytest.mark.slow
def test_hazard_over_1e6_float32_steps():
    """k_r dt = 1e-6 (k_r0 = 0.1 /s at dt = 1e-5 s, the integrin at rest), threshold 0.95:
    breaks at the float64-predicted step ±1. Measured: step 949,999 as predicted; a naive
    float32 sum would break at 941,177 (−0.93%). ~9 s."""
    check_long_hazard(1_000_000, 0.95)


def test_float32_lifetime_reducer_is_accurate():
    """A bond with k_r = 1 /s and threshold 1 breaks after 1e5 steps of 1e-5 s (±1, the
    hazard is compensated); the lifetime summed by the step's reducer is then (n + 1) dt to
    1e-5 relative. An age kept as an integer step count or a compensated sum is exact to ~1e-7;
    the naive float32 sum of dt is off by 1e-3 at 1e5 steps (each addition to an age near 1
    rounds 1e-5 to a multiple of 1.2e-7, the same way over a whole binade)."""
    static, parameters, state = held_cell("float32", 1e-5, 1, 1.0, 0.0, 0.0)
    state = with_thresholds(state, np.ones(1, np.float32))
    final, broke_at, _, _ = compiled_runner(static)(parameters, state, 200_000)
    lifetime = (int(broke_at[0]) + 1) * 1e-5
    assert abs(lifetime - 1.0) <= 2e-5
    total = float(final.reducers.species["selectin"].lifetime_sum_s)
    assert total == pytest.approx(lifetime, rel=1e-5)
