"""The classic algorithm (`jaxad.reference`, NumPy) against the fast path (`jaxad.step`, JAX).

1. Mechanics, exactly: for the same bonds, the reference's force and torque sum and its one
   explicit step equal the fast step's, in float64, to rounding.
2. Statistics: for a short selectin-only run the fast path (Poisson formation over the contact
   disk with a closed-form rate, integrated-hazard breakage, linearly implicit mechanics,
   relative float32 coordinates) and the literal per-molecule algorithm agree on mean bonds,
   mean bond lifetime and mean velocity, within a multiple of their combined standard error
   plus the known model differences, quantified below. The same tolerances reject a fast path
   whose on rate or off rate is 20% off (checked in the test itself).
3. Determinism and the reference's own contract (effects, limiting side, gap guard).

Parameters of the statistical test (`STATISTICS_SCENE`) and why:
- σ = 0.5 dyn/cm (500 pN/µm) and dt = 1e-6 s: the fastest mechanical mode decays at
  dt·σ·M·N ≈ 1e-6 · 500 · 8.4 µm/(pN·s) · 120 bonds ≈ 0.5 per step, so explicit Euler is stable;
  it is also converged: with common random numbers the fast path's V, ⟨N⟩ and τ change by
  < 0.1% from dt = 1e-6 to 5e-7 s, and the implicit and explicit integrators differ by 0.05% in
  V at dt = 1e-6 s (measured when these parameters were chosen);
- G = 20 s⁻¹, ρ = 300 /µm², k_f0 = 3000 s⁻¹, k_r0 = 1000 s⁻¹, γ = 20 Å: about 120 bonds,
  lifetimes of 0.44 ms (Bell's factor ≈ 2.3, so forces matter), 0.25 formations and breakages
  per step (so a few reference cells give thousands of events), V ≈ 0.75 V_H (the bonds slow
  the cell);
- 4 ms per cell (9 lifetimes); 3 reference cells (about 6 s on an idle 2-core machine), 16
  fast cells plus 2 × 6 cells with perturbed kinetics: 28 cells, which `jaxad.simulate` runs on
  one device, so the fast path compiles once (about 5 s).
"""

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxad import reference
from jaxad.physics import forces, formation, hydrodynamics, kinetics
from jaxad.scene import parse_scene
from jaxad.simulate import initial_state, simulate
from jaxad.step import make_step

# --------------------------------------------------------------------------------------------
# 1. Mechanics: same bonds, same force, same step
# --------------------------------------------------------------------------------------------

MECHANICS_SCENE = """
[scene]
duration_s = 1e-7
dt_s = 1e-7
integrator = "explicit"
precision = "float64"
capacity = 8
[model]
preset = "literal"    # the source's 100 dyn/cm force law
[species.selectin]
kr0_per_s = 1e-6
kf0_per_s = 0.0
[species.integrin]
kr0_per_s = 1e-6
kf0_per_s = 0.0
limiting = "cell"
"""

# Bonds per species: (wall anchor x, y relative to the centre; extension x, y), µm. Stretched,
# compressed and tilted bonds, spread around the contact axis.
MECHANICS_BONDS = {
    "selectin": [(0.05, 0.02, 0.004, -0.001), (-0.10, 0.07, 0.0, 0.0),
                 (0.02, -0.15, 0.012, 0.003), (0.30, 0.01, -0.002, 0.0)],
    "integrin": [(-0.04, -0.06, 0.006, 0.002), (0.12, 0.11, -0.001, 0.005)],
}
MECHANICS_GAP_UM = 0.018  # tip gap ε: bonds at 18–30 nm, around λ = 20 nm


def _random_rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _mechanics_states():
    """The same configuration as a fast-path `CellState` and as a `ReferenceState`.

    The reference cell has an arbitrary orientation Q: its body anchors are Qᵀ p, so the test
    also checks the body-frame bookkeeping.
    """
    scene = parse_scene(MECHANICS_SCENE).with_static(events_per_chunk=4)
    constants = reference.ReferenceConstants.from_scene(scene)
    tip_radius = constants.tip_radius_um
    orientation = _random_rotation(7)
    with jax.enable_x64(True):
        parameters = scene.parameters()
        state = initial_state(scene.static, parameters)
        state = dataclasses.replace(state, tip_gap_um=jnp.asarray(MECHANICS_GAP_UM))
        fast_bonds = {}
        reference_bonds = {}
        for name, rows in MECHANICS_BONDS.items():
            rows = np.array(rows)
            count = len(rows)
            capacity = scene.static.capacity

            def slots(values, count=count, capacity=capacity):
                return jnp.asarray(np.concatenate([values, np.zeros(capacity - count)]))

            fast_bonds[name] = dataclasses.replace(
                state.bonds[name],
                active=jnp.arange(capacity) < count,
                wall_anchor_x=slots(rows[:, 0]), wall_anchor_y=slots(rows[:, 1]),
                extension_x=slots(rows[:, 2]), extension_y=slots(rows[:, 3]),
                threshold=jnp.full((capacity,), 1e30),
            )
            anchor_xy = rows[:, :2] + rows[:, 2:]
            lab_anchor = np.column_stack(
                [anchor_xy, -np.sqrt(tip_radius**2 - (anchor_xy**2).sum(axis=1))])
            wall = np.column_stack([rows[:, :2], np.full(count, constants.wall_roughness_um)])
            reference_bonds[name] = reference.ReferenceBonds(
                sphere_anchor_body_um=lab_anchor @ orientation,  # rows Qᵀ p
                wall_anchor_um=wall, age_s=np.zeros(count))
        state = dataclasses.replace(state, bonds=fast_bonds)
    reference_state = reference.ReferenceState(
        centre_um=np.array([0.0, 0.0, constants.centre_height_um(MECHANICS_GAP_UM)]),
        orientation=orientation, bonds=reference_bonds)
    return scene, parameters, state, constants, reference_state


def test_bond_load_equals_fast_representation():
    """The reference's absolute-coordinate force and torque sum equals the one the fast step
    builds from its relative slots (`forces.bond_geometry` + `bond_load_and_stiffness`).

    Tolerance: both are float64. The reference forms the bond vector's z from absolute heights
    (h ≈ 5.2 µm) instead of ε + u (≈ 0.02 µm), so it carries rounding of ~1e-15 µm, amplified in
    L − λ (~1e-3 µm) by ~1e3: relative errors ~1e-12 of a bond's force. rtol 1e-9 leaves room
    and is still a million times tighter than any geometric mistake (a wrong sign, frame or
    anchor height changes the load at order 1).
    """
    scene, parameters, state, constants, reference_state = _mechanics_states()
    effects = scene.static.effects
    load, tensions = reference.total_load(reference_state, constants, effects)
    with jax.enable_x64(True):
        fast_load = jnp.zeros(6)
        fast_tensions = {}
        for name, bonds in state.bonds.items():
            geometry = forces.bond_geometry(
                bonds.wall_anchor_x, bonds.wall_anchor_y, bonds.extension_x, bonds.extension_y,
                state.tip_gap_um, parameters.tip_radius_um)
            bond_load, _, tension = forces.bond_load_and_stiffness(
                geometry, bonds.active, parameters.species[name].bond_spring_constant,
                parameters.rest_length_um)
            fast_load = fast_load + bond_load
            fast_tensions[name] = np.asarray(tension)[np.asarray(bonds.active)]
        fast_load = fast_load.at[2].add(-parameters.weight_pn + forces.repulsion_force(
            state.tip_gap_um, parameters.repulsion_force_scale_pn_um,
            parameters.repulsion_decay_per_um))
    scale = np.abs(load).max()
    assert scale > 100.0  # bonds stretched by nanometres at 100 dyn/cm: hundreds of pN
    np.testing.assert_allclose(load, np.asarray(fast_load), rtol=1e-9, atol=1e-9 * scale)
    for name, tension in tensions.items():
        np.testing.assert_allclose(tension, fast_tensions[name], rtol=1e-9, atol=1e-9)
        assert (tension > 0).any() and (tension < 0).any() or name == "integrin"


def test_one_explicit_step_equals_fast_step():
    """One explicit step moves the cell and the bonds as the fast step does.

    The fast step's observables: the new tip gap, the distance travelled, and each bond's
    relative wall anchor (shifted by −Δxy) and extension (changed by Δxy + Δθ × p). The
    reference's: its absolute centre and rotated body anchors, turned into the same relative
    numbers. The fast step turns anchors to second order in Δθ (error |Δθ|³ a ≈ 1e-17 µm here)
    and the reference exactly; both are float64. Tolerance 1e-9 relative to each quantity's
    scale (displacements ~1e-4 µm), as in the load test.
    """
    scene, parameters, state, constants, reference_state = _mechanics_states()
    dt = scene.static.dt_s
    with jax.enable_x64(True):
        velocity = parameters.hydrodynamic_velocity_um_per_s()
        new = make_step(scene.static)(state, parameters, velocity)
        new = jax.tree_util.tree_map(np.asarray, new)
    result = reference.run_reference(scene, seed=0, duration_s=dt, dt_s=dt,
                                     initial_state=reference_state)
    final = result.final_state
    assert result.steps == 1 and result.gap_guard_engagements == 0
    displacement = final.centre_um - reference_state.centre_um
    assert abs(displacement[0]) > 1e-6  # the bonds and the shear move it measurably
    scale = np.abs(displacement).max()
    np.testing.assert_allclose(float(new.distance_um), displacement[0], rtol=0,
                               atol=1e-9 * scale)
    np.testing.assert_allclose(float(new.tip_gap_um), final.tip_gap_um(constants), rtol=0,
                               atol=1e-9 * scale)
    for name, bonds in final.bonds.items():
        count = bonds.count
        assert count == len(MECHANICS_BONDS[name])  # nothing broke, nothing formed
        anchor = final.centre_um + bonds.sphere_anchor_body_um @ final.orientation.T
        wall_relative = bonds.wall_anchor_um[:, :2] - final.centre_um[:2]
        extension = anchor[:, :2] - bonds.wall_anchor_um[:, :2]
        fast = new.bonds[name]
        np.testing.assert_allclose(fast.wall_anchor_x[:count], wall_relative[:, 0], rtol=0,
                                   atol=1e-9 * scale)
        np.testing.assert_allclose(fast.wall_anchor_y[:count], wall_relative[:, 1], rtol=0,
                                   atol=1e-9 * scale)
        np.testing.assert_allclose(fast.extension_x[:count], extension[:, 0], rtol=0,
                                   atol=1e-9 * scale)
        np.testing.assert_allclose(fast.extension_y[:count], extension[:, 1], rtol=0,
                                   atol=1e-9 * scale)
        # the reference's anchors stay on the tip sphere (rotation is exact)
        radii = np.linalg.norm(bonds.sphere_anchor_body_um, axis=1)
        np.testing.assert_allclose(radii, constants.tip_radius_um, rtol=1e-14)
    # the explicit step is what its docstring says: Δq = dt R⁻¹ (load + shear)
    load, _ = reference.total_load(reference_state, constants, scene.static.effects)
    resistance, shear = hydrodynamics.sphere_wall_resistance(
        MECHANICS_GAP_UM + constants.sphere_roughness_um + constants.wall_roughness_um,
        constants.radius_um, constants.viscosity, constants.shear_rate_per_s)
    expected = dt * np.linalg.solve(resistance, load + shear)
    np.testing.assert_allclose(displacement, expected[:3], rtol=1e-12, atol=1e-15)


# --------------------------------------------------------------------------------------------
# 2. Statistics: fast path against the literal algorithm
# --------------------------------------------------------------------------------------------

STATISTICS_SCENE = """
[scene]
duration_s = {duration}
dt_s = 1e-6
integrator = "{integrator}"
capacity = 192
chunk_steps = 10000
effects = ["gravity", "repulsion"]
[flow]
shear_rate_per_s = 20.0
[bonds]
spring_constant_dyn_per_cm = 0.5
[species.selectin]
wall_density_per_um2 = 300.0
kr0_per_s = {kr0}
gamma_angstrom = 20.0
kf0_per_s = {kf0}
"""
NOMINAL = dict(kr0=1000.0, kf0=3000.0)
PERTURBED = {
    "on rate −20%": dict(kr0=1000.0, kf0=2400.0),
    "off rate +25% (lifetime −20%)": dict(kr0=1250.0, kf0=3000.0),
}
STANDARD_ERRORS = 4.0
"""Tolerance in combined standard errors. A false alarm has probability ~6e-5 per statistic,
while the 20% perturbations sit at 7–10 combined standard errors, beyond 1.25 tolerances
(asserted below)."""


def _statistics_scene(duration, integrator="implicit", **kinetics_values):
    values = {**NOMINAL, **kinetics_values}
    scene = parse_scene(STATISTICS_SCENE.format(duration=duration, integrator=integrator,
                                                **values))
    # up to 0.25 formations per step: room for 6 in one step (Poisson tail < 1e-7)
    return scene.with_static(max_formations_per_step=max(6, scene.static.max_formations_per_step))


def formation_rate_ratio(scene, tip_gap_um, bound, dt, points=200_000):
    """Reference over fast-path expected formations per unit time, at one gap and bond count.

    Reference: (ρ π r_c² − n) ⟨1 − e^{−k_f dt}⟩ / dt, the area average over the exact sphere
    disk (midpoint rule in r², which is uniform in area). Fast path:
    `formation.formation_rate`, the paraboloid disk 2π a_tip (s_c − ε) and the closed-form
    ∫ k_f dA, integrated as a Poisson hazard. Their ratio is the known model difference.
    """
    constants = reference.ReferenceConstants.from_scene(scene)
    species = constants.species[0]
    tip_radius = constants.tip_radius_um
    height = species.cutoff_um - tip_gap_um
    disk_radius_squared = height * (2 * tip_radius - height)
    radial_squared = (np.arange(points) + 0.5) / points * disk_radius_squared
    separation = tip_gap_um + radial_squared / (tip_radius
                                                + np.sqrt(tip_radius**2 - radial_squared))
    on_rate = kinetics.dembo_on_rate(
        species.unstressed_on_rate_per_s, species.reactive_compliance_um,
        constants.spring_constant, constants.rest_length_um, separation,
        constants.thermal_energy)
    probability = -np.expm1(-on_rate * dt).mean()
    reference_rate = (species.density_per_um2 * math.pi * disk_radius_squared - bound) \
        * probability / dt
    integral = formation.formation_rate_integral(
        tip_gap_um, tip_radius, species.unstressed_on_rate_per_s,
        species.reactive_compliance_um, constants.spring_constant, constants.rest_length_um,
        constants.thermal_energy)
    area = formation.contact_disk_area(tip_gap_um, tip_radius, species.cutoff_um)
    fast_rate = formation.formation_rate(species.density_per_um2, bound, integral, area)
    return reference_rate / fast_rate


def _ratio_estimate(totals, counts):
    """Pooled ratio Σ totals / Σ counts over cells and its standard error (ratio estimator)."""
    totals, counts = np.asarray(totals, float), np.asarray(counts, float)
    ratio = totals.sum() / counts.sum()
    cells = len(counts)
    variance = ((totals - ratio * counts) ** 2).sum() / (cells * (cells - 1))
    return ratio, math.sqrt(variance) / counts.mean()


def _compare(fast, rows, references, bias):
    """Differences (reference − fast) and tolerances per statistic, for fast cells `rows`.

    - mean velocity and mean bonds: per-cell values; the standard error of the difference of
      means uses the pooled per-cell variance of both samples (two-sample t), the cells of both
      being runs of the same duration from the same initial state;
    - mean lifetime: pooled over all broken bonds; the fast path's standard error from the
      ratio estimator over cells; the reference's the larger of the i.i.d. one
      (std/sqrt(count) over its lifetimes) and the fast path's scaled to the reference's number
      of breakages (which includes the correlation of lifetimes within a cell);
    - tolerance = STANDARD_ERRORS · combined SE + |known model difference| (`bias`, relative).
    """
    outcome = {}
    for key, fast_values, reference_values in (
        ("velocity", fast.mean_velocity_um_per_s[rows],
         [r.mean_velocity_um_per_s for r in references]),
        ("bonds", fast.mean_bonds["selectin"][rows],
         [r.mean_bonds["selectin"] for r in references]),
    ):
        fast_values, reference_values = np.asarray(fast_values), np.asarray(reference_values)
        pooled = math.sqrt(
            (((fast_values - fast_values.mean()) ** 2).sum()
             + ((reference_values - reference_values.mean()) ** 2).sum())
            / (len(fast_values) + len(reference_values) - 2))
        error = pooled * math.sqrt(1 / len(fast_values) + 1 / len(reference_values))
        difference = reference_values.mean() - fast_values.mean()
        outcome[key] = dict(fast=fast_values.mean(), reference=reference_values.mean(),
                            error=error, difference=difference,
                            tolerance=STANDARD_ERRORS * error
                            + bias[key] * abs(fast_values.mean()))
    breakages = fast.breakages["selectin"][rows]
    fast_lifetime, fast_error = _ratio_estimate(
        fast.mean_lifetime_s["selectin"][rows] * breakages, breakages)
    lifetimes = np.concatenate([r.lifetimes_s["selectin"] for r in references])
    reference_error = max(lifetimes.std(ddof=1) / math.sqrt(len(lifetimes)),
                          fast_error * math.sqrt(breakages.sum() / len(lifetimes)))
    error = math.hypot(fast_error, reference_error)
    outcome["lifetime"] = dict(
        fast=fast_lifetime, reference=lifetimes.mean(), error=error,
        difference=lifetimes.mean() - fast_lifetime,
        tolerance=STANDARD_ERRORS * error + bias["lifetime"] * fast_lifetime)
    return outcome


def _known_differences(scene, references):
    """Relative model differences, reference versus fast path, for each statistic.

    - bonds: the formation-rate ratio (`formation_rate_ratio`: exact sphere disk and
      Bernoulli per molecule against the paraboloid and Poisson) at the reference's mean gap
      and mean bond count, about −0.7% here; ⟨N⟩ responds to it at most one for one;
    - lifetime: breakage is identical in distribution (each step a bond breaks with
      probability 1 − e^{−k_r dt} in both), so only through the bonds' load sharing:
      0.2%, generous;
    - velocity: the implicit against the explicit integrator (0.05% measured) and the on-rate
      difference through the bond count (dlnV/dlnN ≈ −0.1): 0.2%.
    """
    gap = float(np.mean([r.trajectory["tip_gap_um"].mean() for r in references]))
    bound = float(np.mean([r.mean_bonds["selectin"] for r in references]))
    ratio = formation_rate_ratio(scene, gap, bound, scene.static.dt_s)
    return dict(bonds=abs(ratio - 1.0), lifetime=0.002, velocity=0.002), ratio


def _fast_batch(duration, cells, perturbed_cells, integrator="implicit"):
    """One fast-path run: `cells` nominal cells, then `perturbed_cells` for each of PERTURBED,
    as one batch (the kinetics are dynamic parameters, so one compilation serves all)."""
    scenes = [_statistics_scene(duration, integrator)] * cells
    for values in PERTURBED.values():
        scenes += [_statistics_scene(duration, integrator, **values)] * perturbed_cells
    parameters = jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves),
                                        *[s.parameters() for s in scenes])
    seeds = 1000 + np.arange(len(scenes))
    result = simulate(scenes[0], parameters, seeds=seeds, progress=False)
    assert not result.overflow.any()
    rows = {"nominal": np.arange(cells)}
    for k, name in enumerate(PERTURBED):
        rows[name] = cells + k * perturbed_cells + np.arange(perturbed_cells)
    return result, rows


def _reference_runs(duration, seeds):
    scene = _statistics_scene(duration)
    return [reference.run_reference(scene, seed=int(seed), trajectory_stride_steps=100)
            for seed in seeds]


def _check_agreement(duration, reference_seeds, cells, perturbed_cells, integrators):
    scene = _statistics_scene(duration)
    references = _reference_runs(duration, reference_seeds)
    bias, ratio = _known_differences(scene, references)
    assert -0.012 < ratio - 1.0 < 0.0  # the model difference is small and of known sign
    for integrator in integrators:
        fast, rows = _fast_batch(duration, cells, perturbed_cells, integrator)
        outcome = _compare(fast, rows["nominal"], references, bias)
        report = []
        for key, values in outcome.items():
            report.append(f"{integrator} {key}: fast {values['fast']:.6g}, reference "
                          f"{values['reference']:.6g}, difference {values['difference']:.3g} "
                          f"± {values['error']:.2g} (tolerance {values['tolerance']:.3g})")
        print("\n".join(report))
        for key, values in outcome.items():
            assert abs(values["difference"]) <= values["tolerance"], (key, values)
        # the test has the power it claims: 20% errors in the fast path's kinetics fail it
        for name in PERTURBED:
            perturbed = _compare(fast, rows[name], references, bias)
            failing = [key for key, values in perturbed.items()
                       if abs(values["difference"]) > 1.25 * values["tolerance"]]
            assert ("lifetime" if "lifetime" in name else "bonds") in failing, (name, perturbed)
    breakages = sum(r.breakages["selectin"] for r in references)
    assert breakages > 200e3 * duration * len(reference_seeds)  # plentiful: > 200 per ms
    assert all(r.gap_guard_engagements == 0 for r in references)
    return references


def test_fast_path_agrees_with_reference_selectin():
    """Fast path against reference: they agree statistically on mean bonds, bond lifetime and
    mean velocity for a short selectin-only run (4 ms, 3 reference cells, 16 fast cells).

    Combined standard errors are about 1% (V), 1.7% (⟨N⟩) and 2.2% (τ); tolerances 4 of them
    plus the known model differences (0.7%, 0.2%, 0.2%). An on rate 20% low moves ⟨N⟩ by −16%,
    an off rate 25% high moves τ by −16% (Bell's factor dilutes it) and ⟨N⟩ by −12%.
    """
    started = time.perf_counter()
    _check_agreement(0.004, reference_seeds=(11, 12, 13), cells=16, perturbed_cells=6,
                     integrators=("implicit",))
    print(f"wall time {time.perf_counter() - started:.1f} s")


@pytest.mark.slow
def test_fast_path_agrees_with_reference_selectin_long():
    """The same agreement with 8 reference cells of 10 ms and 128 fast cells, for both fast
    integrators at the reference's dt: the explicit one isolates the kinetics algorithms.
    Combined standard errors about 0.35% (V), 0.7% (⟨N⟩), 0.8% (τ)."""
    _check_agreement(0.010, reference_seeds=tuple(range(21, 29)), cells=128,
                     perturbed_cells=32, integrators=("implicit", "explicit"))


# --------------------------------------------------------------------------------------------
# 3. Determinism and the reference's contract
# --------------------------------------------------------------------------------------------

SHORT_SCENE = """
[scene]
duration_s = 2e-4
dt_s = 1e-6
integrator = "explicit"
[flow]
shear_rate_per_s = 20.0
[bonds]
spring_constant_dyn_per_cm = 0.5
[species.selectin]
wall_density_per_um2 = 300.0
kr0_per_s = 1000.0
gamma_angstrom = 20.0
kf0_per_s = 3000.0
"""


def test_same_seed_same_result():
    """The reference is a deterministic function of its seed; another seed gives another run."""
    scene = parse_scene(SHORT_SCENE)
    first = reference.run_reference(scene, seed=5)
    second = reference.run_reference(scene, seed=5)
    other = reference.run_reference(scene, seed=6)
    assert first.formations["selectin"] > 20
    assert first.mean_velocity_um_per_s == second.mean_velocity_um_per_s
    assert first.mean_bonds == second.mean_bonds and first.formations == second.formations
    np.testing.assert_array_equal(first.lifetimes_s["selectin"], second.lifetimes_s["selectin"])
    np.testing.assert_array_equal(first.final_state.centre_um, second.final_state.centre_um)
    np.testing.assert_array_equal(first.final_state.bonds["selectin"].wall_anchor_um,
                                  second.final_state.bonds["selectin"].wall_anchor_um)
    assert other.final_state.centre_um[0] != first.final_state.centre_um[0]


def test_reference_raises_the_on_rate_by_slip():
    """With "slip_on_rate" the reference multiplies each on rate by the slip factor of the
    step's contact-point speed: a sliding sphere (G = 20 1/s, contact slip ~30 µm/s, Pe ~30 at
    D 0.01 µm²/s, saturating factor ~12) forms several times more bonds in the same time than
    without."""
    with_slip = parse_scene('[model]\nslip_form = "saturating"\n[slip_on_rate]\n'
                            'diffusivity_um2_per_s = 0.01\nmax_enhancement = 20.0\n'
                            + SHORT_SCENE.replace(
                                'integrator = "explicit"',
                                'integrator = "explicit"\n'
                                'effects = ["gravity", "repulsion", "slip_on_rate"]'))
    without = parse_scene(SHORT_SCENE.replace(
        'integrator = "explicit"', 'integrator = "explicit"\neffects = ["gravity", "repulsion"]'))
    slipping = reference.run_reference(with_slip, seed=3).formations["selectin"]
    resting = reference.run_reference(without, seed=3).formations["selectin"]
    assert slipping > 3 * resting > 0


@pytest.mark.parametrize("limiting", ["wall", "cell"])
def test_limiting_side_density_is_the_free_molecule_density(limiting):
    """Only the limiting side's density counts: with it at zero nothing forms; the other side
    at zero does not matter."""
    empty_side = "cell" if limiting == "cell" else "wall"
    full_side = "wall" if limiting == "cell" else "cell"
    text = SHORT_SCENE.replace("wall_density_per_um2 = 300.0",
                               f"{empty_side}_density_per_um2 = 0.0\n"
                               f"{full_side}_density_per_um2 = 300.0\n"
                               f'limiting = "{limiting}"')
    assert reference.run_reference(parse_scene(text), seed=1).formations["selectin"] == 0
    swapped = text.replace(f'limiting = "{limiting}"',
                           f'limiting = "{"wall" if limiting == "cell" else "cell"}"')
    assert reference.run_reference(parse_scene(swapped), seed=1).formations["selectin"] > 20


def test_new_bonds_are_vertical_on_the_exact_disk():
    """A bond formed in a step is vertical with length s(r) ≤ s_c, its sphere anchor on the tip
    sphere, its wall anchor on the tip plane, and at most r_c from the contact axis."""
    scene = parse_scene(SHORT_SCENE.replace("2e-4", "1e-6"))
    constants = reference.ReferenceConstants.from_scene(scene)
    state = reference.initial_reference_state(constants)
    state.orientation = _random_rotation(3)
    result = reference.run_reference(
        scene.replace(seed=2), duration_s=2e-5, initial_state=state)
    # formation happened after the last move; check the bonds younger than one step
    final = result.final_state
    bonds = final.bonds["selectin"]
    young = bonds.age_s == 0.0
    assert young.any()
    anchor = final.centre_um + bonds.sphere_anchor_body_um[young] @ final.orientation.T
    wall = bonds.wall_anchor_um[young]
    np.testing.assert_allclose(anchor[:, :2], wall[:, :2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(wall[:, 2], constants.wall_roughness_um, rtol=0, atol=0)
    gap = final.tip_gap_um(constants)
    cutoff = constants.species[0].cutoff_um
    radial = np.hypot(wall[:, 0] - final.centre_um[0], wall[:, 1] - final.centre_um[1])
    height = cutoff - gap
    assert (radial**2 <= height * (2 * constants.tip_radius_um - height) * (1 + 1e-12)).all()
    length = anchor[:, 2] - wall[:, 2]
    assert (length <= cutoff + 1e-12).all() and (length >= gap - 1e-12).all()


def test_gap_guard_keeps_the_gap_open_and_counts():
    """Gravity without repulsion and a coarse step would close the gap in one step: the guard
    limits each step to 90% of the gap, and counts the engagements."""
    scene = parse_scene(SHORT_SCENE.replace(
        'integrator = "explicit"', 'integrator = "explicit"\neffects = ["gravity"]'
    ).replace("kf0_per_s = 3000.0", "kf0_per_s = 0.0"))
    constants = reference.ReferenceConstants.from_scene(scene)
    state = reference.initial_reference_state(constants, tip_gap_um=1e-6)
    result = reference.run_reference(scene, seed=0, duration_s=5e-4, dt_s=1e-4,
                                     initial_state=state)
    assert result.gap_guard_engagements == result.steps == 5
    np.testing.assert_allclose(result.final_state.tip_gap_um(constants), 1e-6 * 0.1**5,
                               rtol=1e-6)


def test_gap_guard_fraction_is_the_fast_paths():
    from jaxad import integrators

    assert reference.GAP_GUARD_FRACTION == integrators.GAP_GUARD_FRACTION


def test_rotation_from_vector_is_exact():
    """Rodrigues' formula gives orthogonal matrices that compose like the rotation group."""
    for theta in (np.array([1e-7, -2e-7, 3e-8]), np.array([0.3, -0.2, 0.9])):
        rotation = reference.rotation_from_vector(theta)
        np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-15)
        np.testing.assert_allclose(rotation @ theta, theta, atol=1e-16)
        half = reference.rotation_from_vector(theta / 2)
        np.testing.assert_allclose(half @ half, rotation, atol=1e-15)
