"""Hard cases of the stability envelope (issue 9, item 3; docs/design/stability.md lists each with
its measured outcome). `pytest -m hard` runs them all (with the matrix of tests/test_stability.py
and the long hazard test of tests/test_kinetics.py); the default run takes the fast ones.

Tethered cases hand-place bonds (tests/conftest.py `tethered`) so that one configuration is
tested exactly; run cases go through `jaxad.simulate`.
"""

import dataclasses
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import previous_model, run_steps, tethered

from jaxad import simulate as simulate_module
from jaxad.physics import forces, hydrodynamics, kinetics
from jaxad.scene import parse_scene
from jaxad.simulate import simulate
from jaxad.step import (
    FLAG_FORMATION_DELAYED,
    FLAG_GAP_GUARD,
    FLAG_NONFINITE,
    MAX_BELL_EXPONENT,
    error_flags,
    make_step,
)

pytestmark = pytest.mark.hard

ALARMS = FLAG_NONFINITE | FLAG_GAP_GUARD


def tether_scene(precision="float64", dt=1e-5, shear=100.0, gamma=0.39, off_rate=1e-30,
                 integrator="implicit"):
    """Hand-placed integrin bonds with the source's stiff force law (100 dyn/cm, the hardest
    case; the calibrated preset's law is softer), none forming."""
    return f"""
[scene]
dt_s = {dt}
integrator = "{integrator}"
precision = "{precision}"
[flow]
shear_rate_per_s = {shear}
[species.integrin]
kr0_per_s = {off_rate}
gamma_angstrom = {gamma}
kf0_per_s = 0.0
bond_stiffness_dyn_per_cm = 100.0
"""


def ring(count, radius_um, half_angle=0.6):
    """Wall anchors on an arc behind the contact point, `radius_um` from the centre's foot."""
    angles = np.linspace(-half_angle, half_angle, count)
    return [(-radius_um * np.cos(a), radius_um * np.sin(a)) for a in angles]


def load_on_sphere(state, parameters, species="integrin"):
    """(total generalized force, shear force, bonds' force) on the sphere, from the physics
    layer alone (pN, pN·µm)."""
    bonds = state.bonds[species]
    geometry = forces.bond_geometry(bonds.wall_anchor_x, bonds.wall_anchor_y, bonds.extension_x,
                                    bonds.extension_y, state.tip_gap_um, parameters.tip_radius_um)
    bond_load, _ = forces.bond_load(geometry, bonds.active, parameters.spring_constant,
                                    parameters.rest_length_um)
    _, shear_load = hydrodynamics.sphere_wall_resistance(
        parameters.smooth_gap_um(state.tip_gap_um), parameters.radius_um,
        parameters.viscosity, parameters.shear_rate_per_s)
    normal = forces.repulsion_force(state.tip_gap_um, parameters.repulsion_force_scale_pn_um,
                                    parameters.repulsion_decay_per_um) - parameters.weight_pn
    return bond_load + shear_load + jnp.zeros(6).at[2].set(normal), shear_load, bond_load


def run_tethered(text, bonds, steps, dt=None, record=lambda s: s.tip_gap_um):
    static, parameters, state = tethered(text, bonds)
    if dt is not None:
        static = dataclasses.replace(static, dt_s=dt)
    final, records = run_steps(jax.jit(make_step(static)), state, parameters, steps, record)
    return final, np.asarray(records), parameters


# --- eight bonds pulling at once: the implicit step's normal coordinate ------------------------


def test_eight_bonds_pulling_at_once_never_need_the_gap_guard(float64):
    """Eight bonds 0.5 µm from the contact point pull the sphere from its 3 nm equilibrium gap
    to ~0.02 nm within 10 µs (~3e3 pN against a repulsion of 0.26 pN at the start). The
    linearized step in z jumps past the wall (the repulsion F0/ε is convex: its tangent
    reaches 0 once the load exceeds twice the current repulsion), and the old 90% guard then
    left the gap 5× too small; stepped in ln ε and stopped at the repulsion's balance with the
    current load, the step is never limited and follows a 100× finer step."""
    text = tether_scene()
    bonds = ring(8, 0.5)
    coarse_final, coarse, parameters = run_tethered(text, bonds, 100)  # 1 ms at 10 µs
    fine_final, fine, _ = run_tethered(text, bonds, 10000, dt=1e-7)
    fine = fine[99::100]  # at the coarse sample times
    assert int(coarse_final.flags) & ALARMS == 0 and int(fine_final.flags) & ALARMS == 0
    assert np.all(coarse > 0) and np.all(fine > 0)
    assert fine[0] < 0.03e-3  # within 10 µs the pull closed the 3 nm gap to below 0.03 nm
    # after the first step (first order: 10 µs for a 1 µs closure) within 35% of the finer
    # curve, and at 1 ms to 1e-4
    np.testing.assert_allclose(coarse[1:], fine[1:], rtol=0.35)
    assert coarse[-1] == pytest.approx(fine[-1], rel=1e-4)
    # the normal force is balanced (the normal relaxation takes microseconds)
    load, _, bond_load = load_on_sphere(coarse_final, parameters)
    assert -float(bond_load[2]) > 1e3
    assert abs(float(load[2])) < 1e-3 * -float(bond_load[2])


# --- G = 2000 1/s with a firm-adhesion start ------------------------------------------------------


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_firm_adhesion_start_at_2000_per_s(precision, float64):
    """Ten unbreakable bonds hold the sphere against 20× the default shear: it stops, at force
    and torque balance (float64 to 1e-8 of the shear scales, float32 to 2e-3, as at G = 100)."""
    final, gaps, parameters = run_tethered(tether_scene(precision, shear=2000.0),
                                           ring(10, 0.45), 3000)
    assert int(final.flags) & ALARMS == 0 and np.all(gaps > 0)
    load, shear, _ = load_on_sphere(final, parameters)
    force_scale, torque_scale = abs(float(shear[0])), abs(float(shear[4]))
    assert force_scale > 1000  # ~20 × 84 pN
    tolerance = 1e-8 if precision == "float64" else 2e-3
    assert np.all(np.abs(np.asarray(load[:3])) < tolerance * force_scale)
    assert np.all(np.abs(np.asarray(load[3:])) < tolerance * torque_scale)


def test_firm_adhesion_start_at_2000_per_s_breaks_free():
    """The same start with real thresholds (Exp(1) mean) and the integrin's off rate: the bonds
    load up to ~2e3 pN each as the shear pulls (k_r dt ≫ 1), all break within 0.5 ms, and
    the freed sphere runs at finite, positive speed without a flag."""
    static, parameters, state = tethered(tether_scene("float32", shear=2000.0, off_rate=0.1),
                                         ring(10, 0.45))
    bonds = state.bonds["integrin"]
    state = dataclasses.replace(state, bonds={"integrin": dataclasses.replace(
        bonds, threshold=jnp.ones_like(bonds.threshold))})
    step = jax.jit(make_step(static))
    final, counts = run_steps(step, state, parameters, 500,
                              lambda s: jnp.sum(s.bonds["integrin"].active))
    counts = np.asarray(counts)
    assert counts[0] == 10 and np.all(counts[50:] == 0)
    assert int(final.flags) & ALARMS == 0
    assert np.isfinite(float(final.distance_um)) and float(final.distance_um) > 0


# --- sphere released at 1 nm tip separation -------------------------------------------------------


@pytest.mark.parametrize("integrator, dt", [("implicit", 1e-5), ("explicit", 1e-6)])
def test_released_at_one_nanometre(integrator, dt, float64):
    """A free sphere released at ε = 1 nm (repulsion 50 pN ≫ weight 0.26 pN) rises to the
    gravity–repulsion equilibrium (3 nm) without overshoot, and agrees with a 10× finer step."""
    scene = parse_scene(f'[scene]\ndt_s = {dt}\nintegrator = "{integrator}"\n'
                        'precision = "float64"\n')
    static, parameters = scene.static, scene.parameters()
    equilibrium = float(parameters.equilibrium_tip_gap_um())
    state = dataclasses.replace(simulate_module.initial_state(static, parameters),
                                tip_gap_um=jnp.float64(1e-3))

    def gaps(dt_s, steps):
        step = jax.jit(make_step(dataclasses.replace(static, dt_s=dt_s)))
        velocity = parameters.hydrodynamic_velocity_um_per_s()
        final, gap = jax.lax.scan(lambda s, _: (lambda n: (n, n.tip_gap_um))(
            step(s, parameters, velocity)), state, None, length=steps)
        assert int(final.flags) & ALARMS == 0
        return np.asarray(gap)

    coarse = gaps(dt, round(0.03 / dt))  # 30 ms: the approach time is ~4 ms (k ≈ W τ)
    fine = gaps(dt / 10, round(0.03 / dt) * 10)[9::10]
    assert np.all(np.diff(coarse) >= 0)  # monotone rise
    assert coarse.max() <= equilibrium * (1 + 1e-9)
    assert coarse[-1] == pytest.approx(equilibrium, rel=1e-3)
    # first order: the coarse curve lies within a few % of the finer one throughout
    np.testing.assert_allclose(coarse, fine, rtol=0.05)


# --- γ = 4 Å, bonds pulled to 10× their rest length ----------------------------------------------


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_large_compliance_and_ten_times_rest_length(precision, float64):
    """γ = 4 Å and bonds stretched to 200 nm (tension 1.8e4 pN): γF/kT ≈ 1750 would overflow
    exp; the capped exponent keeps k_r finite, every bond breaks in the first step, and the
    sphere goes on finite."""
    assert np.isfinite(float(kinetics.bell_off_rate(jnp.float32(0.1), jnp.float32(4e-4),
                                                    jnp.float32(1.8e4), jnp.float32(4.1e-3),
                                                    max_exponent=MAX_BELL_EXPONENT)))
    static, parameters, state = tethered(tether_scene(precision, gamma=4.0, off_rate=0.1),
                                         ring(8, 0.3))
    bonds = state.bonds["integrin"]
    stretched = dataclasses.replace(
        bonds, extension_x=jnp.where(bonds.active, 0.2, 0.0).astype(static.dtype),
        threshold=jnp.full_like(bonds.threshold, 16.6))  # the largest float32 Exp(1) draw
    state = dataclasses.replace(state, bonds={"integrin": stretched})
    geometry = forces.bond_geometry(stretched.wall_anchor_x, stretched.wall_anchor_y,
                                    stretched.extension_x, stretched.extension_y,
                                    state.tip_gap_um, parameters.tip_radius_um)
    lengths = np.asarray(geometry.length)[:8]
    assert np.all(lengths > 10 * float(parameters.rest_length_um))
    final, counts = run_steps(jax.jit(make_step(static)), state, parameters, 50,
                              lambda s: jnp.sum(s.bonds["integrin"].active))
    assert np.asarray(counts)[0] == 0
    assert int(final.flags) & ALARMS == 0
    for leaf in jax.tree_util.tree_leaves(final):
        assert np.all(np.isfinite(np.asarray(leaf, np.float64)))


# --- k_f0 = 1e4 1/s, and the bookkeeping of many formations per step ---------------------------


def fast_scene(*species):
    """4 ms with the trajectory, each of `species` at 30 /µm² with k_f0 = 1e4 1/s."""
    return parse_scene(
        '[scene]\nduration_s = 0.004\neffects = ["gravity", "repulsion", "trajectory"]\n'
        "trajectory_interval_s = 0.001\n" + "".join(
            f"[species.{name}]\nwall_density_per_um2 = 30.0\nkf0_per_s = 10000.0\n"
            for name in species))


def test_fast_on_rate_keeps_every_bond_accounted_for():
    """k_f0 = 1e4 1/s for both species at 30 /µm²: several formations per step; every bond
    formed is either still bound at the end or counted as broken, none is lost, nothing is
    flagged but (at most) a one-step formation delay."""
    scene = fast_scene("selectin", "integrin")
    result = simulate(scene, seeds=[0, 1])
    assert np.all(result.valid) and not np.any(result.overflow)
    assert np.all((result.flags & ~FLAG_FORMATION_DELAYED) == 0)
    for name in ("selectin", "integrin"):
        bound_at_end = result.trajectory[f"bonds_{name}"][:, -1]
        assert np.all(result.formations[name] - result.breakages[name] == bound_at_end)
        assert np.all(result.formations[name] > 8)


def test_a_delayed_formation_is_informational_and_loses_no_bond():
    """Fast selectin allowed one formation per step, where the sizing allows 5: the surplus
    waits a step (`FLAG_FORMATION_DELAYED`), the only flag set; `error_flags` clears it, the
    cells stay valid and every bond formed is accounted for. Each delay shifts a bond by one
    dt (5e-5 s), so the formations match the sized run's but for one a delay may push past
    the run's end, and V/V_H within 0.01 (measured: equal counts, V/V_H within 0.002)."""
    scene = fast_scene("selectin")
    sized = simulate_module.sized_static(scene, scene.parameters())
    assert sized.max_formations_per_step > 1, "the premise: several formations due per step"
    one = scene.with_static(max_formations_per_step=1, capacity=sized.capacity,
                            events_per_chunk=sized.events_per_chunk,
                            species_capacities=sized.species_capacities)
    delayed = simulate(one, seeds=[0, 1, 2, 3], fixed_sizes=True)
    reference = simulate(scene, seeds=[0, 1, 2, 3])
    assert np.any(delayed.flags & FLAG_FORMATION_DELAYED != 0)
    assert np.all(error_flags(delayed.flags) == 0) and np.all(delayed.valid)
    bound_at_end = delayed.trajectory["bonds_selectin"][:, -1]
    assert np.all(delayed.formations["selectin"] - delayed.breakages["selectin"]
                  == bound_at_end)
    assert np.all(np.abs(delayed.formations["selectin"] - reference.formations["selectin"])
                  <= 1)
    np.testing.assert_allclose(delayed.velocity_ratio, reference.velocity_ratio, atol=0.01)


def test_dense_overflow_storm_equals_a_large_capacity_run():
    """1000 /µm² and k_f0 = 1e4 1/s with 2 slots: the cell overflows, is flagged and its chunk
    repeated with more slots until nothing is lost; its events depend on the seed only, so its
    statistics equal a run that started with ample capacity (float rounding of sums over slots
    aside)."""
    text = """
[scene]
duration_s = 0.001
capacity = {capacity}
[species.selectin]
wall_density_per_um2 = 1000.0
kf0_per_s = 10000.0
"""
    small = simulate(parse_scene(text.format(capacity=2)), seeds=[5])
    large = simulate(parse_scene(text.format(capacity=4096)), seeds=[5])
    assert small.capacity_growths[0] > 0 and large.capacity_growths[0] == 0
    assert not small.overflow[0] and small.valid[0]
    assert small.capacity[0] >= small.max_bonds["selectin"][0] > 2
    for field in ("formations", "breakages", "max_bonds"):
        assert getattr(small, field)["selectin"][0] == getattr(large, field)["selectin"][0]
    np.testing.assert_allclose(small.mean_bonds["selectin"], large.mean_bonds["selectin"],
                               rtol=1e-12)
    np.testing.assert_allclose(small.mean_velocity_um_per_s, large.mean_velocity_um_per_s,
                               rtol=1e-5)


def test_each_species_is_sized_and_grown_on_its_own():
    """E7's densest cell (selectin 10, ICAM-1 30 /µm², γ_int 4 Å, k_f0,int 1000 1/s), at E7's
    dt 3e-5 s, starts with 30 selectin and 58 integrin slots (twice its contact disk's
    molecules plus the formations per step); the integrin grows, the selectin keeps its 30.
    Its events depend on the seed only, so with both species at the integrin's slots it forms
    and breaks the same bonds (counts equal exactly; velocities to float rounding of sums over
    slots of other lengths, 1e-5 relative)."""
    scene = parse_scene(previous_model("""
[scene]
duration_s = 0.03
dt_s = 3e-5
[species.selectin]
wall_density_per_um2 = 10.0
[species.integrin]
wall_density_per_um2 = 30.0
gamma_angstrom = 4.0
kf0_per_s = 1000.0
"""))
    seeds = [0, 1, 2]
    sized = simulate_module.sized_static(scene, scene.parameters())
    assert sized.capacities == {"selectin": 30, "integrin": 58}
    own = simulate(scene, seeds=seeds)
    grown = own.final_static.capacities
    assert grown["selectin"] == 30 < own.final_static.capacity == grown["integrin"]
    assert np.any(own.capacity_growths >= 1) and not np.any(own.overflow)
    larger = grown["integrin"]
    uniform = simulate(scene.replace(static=own.final_static.with_capacities(larger)),
                       seeds=seeds, fixed_sizes=True)
    assert uniform.final_static.capacities == {"selectin": larger, "integrin": larger}
    for name in ("selectin", "integrin"):
        for field in ("formations", "breakages", "max_bonds"):
            np.testing.assert_array_equal(getattr(own, field)[name], getattr(uniform, field)[name])
    np.testing.assert_allclose(own.mean_velocity_um_per_s, uniform.mean_velocity_um_per_s,
                               rtol=1e-5)


def test_an_event_supply_started_below_the_need_grows_and_changes_nothing(monkeypatch):
    """A run starts with at most `EVENTS_PER_CHUNK_START_CAP` pre-drawn events per chunk and
    doubles them in place when a cell runs out (its chunk repeated). The n-th event of a cell
    depends on its seed and n only, so a run started at 8 events per chunk, which the fresh
    contact of selectin 100 /µm² outruns (15–16 formations in 0.03 s, more than 8 in a 200-step
    chunk, or it would not grow), ends with the same events, bonds and velocities as one that
    started with the sizing rule's supply."""
    scene = parse_scene("""
[scene]
duration_s = 0.03
chunk_steps = 200
[species.selectin]
wall_density_per_um2 = 100.0
""")
    seeds = [0, 1]
    ample = simulate(scene, seeds=seeds)
    monkeypatch.setattr("jaxad.simulate.sizing.EVENTS_PER_CHUNK_START_CAP", 8)
    short = simulate(scene, seeds=seeds)
    assert np.all(ample.capacity_growths == 0) and np.any(short.capacity_growths >= 1)
    assert short.final_static.events_per_chunk > 8
    assert ample.final_static.events_per_chunk > short.final_static.events_per_chunk
    for field in ("formations", "breakages", "max_bonds", "mean_bonds"):
        np.testing.assert_array_equal(getattr(short, field)["selectin"],
                                      getattr(ample, field)["selectin"])
    np.testing.assert_array_equal(short.mean_velocity_um_per_s, ample.mean_velocity_um_per_s)
    assert not np.any(short.overflow) and np.all(short.formations["selectin"] > 8)


# --- long float32 runs ---------------------------------------------------------------------------


@pytest.mark.slow
def test_100_s_float32_distance_agrees_with_float64():
    """A free sphere for 100 s at dt 1e-4 s (1e6 steps, 3.4e4 µm travelled): the float32 run's
    Kahan-compensated distance equals the float64 run's to 1e-5 relative."""
    text = "[scene]\nduration_s = 100.0\ndt_s = 1e-4\nchunk_steps = 100000\n"
    single = simulate(parse_scene(text))
    double = simulate(parse_scene(text + 'precision = "float64"\n'))
    assert double.mean_velocity_um_per_s[0] * 100.0 > 3e4
    np.testing.assert_allclose(single.mean_velocity_um_per_s, double.mean_velocity_um_per_s,
                               rtol=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("factor", [300.0, 1000.0])
def test_fast_on_rates_with_slip_never_limit_the_gap(factor):
    """The audit that found FLAG_GAP_GUARD: selectin at 10 /µm² with k_f0 raised 300–1000×
    and the slip-enhanced on rate, implicit, 8 cells for 0.1 s, at the default dt (the audit
    ran 1e-5 s; passes at 5e-5 s, 2026-12-20). Before the normal coordinate was stepped in ln ε
    the guard fired in 3–4 of 8 cells at 1e-5 s; now in none. The audit's
    model conventions are the "literal" preset's, with the first-order slip factor."""
    scene = parse_scene(f"""
[model]
preset = "literal"
[scene]
duration_s = 0.1
effects = ["gravity", "repulsion", "slip_on_rate"]
[species.selectin]
wall_density_per_um2 = 10.0
kf0_per_s = {84.0 * factor}
""")
    result = simulate(scene, seeds=np.arange(8))
    assert np.all((result.flags & ALARMS) == 0) and np.all(result.valid)
    assert np.all(result.max_bonds["selectin"] >= 5)  # many bonds at once (7–10 measured)


@pytest.mark.slow
def test_explicit_euler_beyond_its_stability_is_invalid_not_silent(capsys, tmp_path):
    """Explicit Euler at its scene limit dt = 1e-6 s is stable for at most two bonds; with ~50
    (integrin 100 /µm², k_f0 1e4 1/s) it overshoots, the gap guard limits the steps, and the
    run is reported invalid (CLI exit code 1), never as a state."""
    from jaxad import cli

    path = tmp_path / "unstable.toml"
    path.write_text(UNSTABLE_EXPLICIT, encoding="utf-8")
    assert cli.main(["simulate", str(path), "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "invalid" in out and "gap guard" in out and "mean velocity" not in out


UNSTABLE_EXPLICIT = """
[scene]
duration_s = 0.002
dt_s = 1e-6
integrator = "explicit"
chunk_steps = 2000
[species.integrin]
wall_density_per_um2 = 100.0
kf0_per_s = 10000.0
"""


def test_missing_slots_counts_bonds_not_lost_formations():
    """Little's law over a chunk: 1e4 formations lost in 1 s by bonds living 10 ms are about
    100 missing bonds, not 1e4: the estimate is twice that mean plus one. With no breakage the
    lifetime is the chunk's, and the estimate never exceeds the formations actually lost; nor
    twice the molecules of the cell's contact disk (where Little's law overshoots)."""
    sums = {"integrin": SimpleNamespace(overflowed_formations=np.array([10_000, 30, 0]),
                                        breakages=np.array([5_000, 0, 0]),
                                        lifetime_sum_s=np.array([50.0, 0.0, 0.0]))}
    ample = {"integrin": np.full(3, 1e6)}
    missing = lambda cells, disks=ample: simulate_module.missing_slots(  # noqa: E731
        sums, np.array(cells), 1.0, disks)["integrin"]
    assert missing([0]) == 201
    assert missing([1]) == 30
    assert missing([0, 1, 2]) == 201
    assert missing([0], {"integrin": np.full(3, 40.0)}) == 80


def test_capacity_ladder_grows_by_a_third_to_a_half():
    """Growth sizes are 2^k or 3 · 2^(k−1): each holds what was asked, neighbours differ by
    1.33–1.5×, so a grown capacity is below 1.5× what was asked (the ladder's widest gap)."""
    sizes = [simulate_module.capacity_ladder(wanted) for wanted in range(1, 5000)]
    assert all(size >= wanted for wanted, size in enumerate(sizes, start=1))
    assert all(size <= 1.5 * wanted for wanted, size in enumerate(sizes, start=1))
    ladder = sorted(set(sizes))
    assert all(4 / 3 - 1e-9 <= b / a <= 1.5 for a, b in zip(ladder[2:-1], ladder[3:], strict=True))
    assert simulate_module.capacity_ladder(10**9) == simulate_module.MAX_CAPACITY


def test_creeping_firm_cell_grows_near_its_bonds():
    """A firm cell (selectin 1, ICAM-1 4 /µm²) barely renews its contact disk, and its integrin
    bonds outlive the run, so at 4 slots it loses formations at the rate of the disk's free
    molecules: sized from the whole run's losses by Little's law it was once rerun at 32 slots
    for 7 bonds (in E2's 10-s runs, 1024 slots for 18–23 bonds). Grown in place by one chunk's
    missing slots, capped at twice its disk's molecules, it ends within 2× its peak bonds, with
    nothing lost."""
    scene = parse_scene(previous_model("""
[scene]
duration_s = 0.3
capacity = 4
[species.selectin]
wall_density_per_um2 = 1.0
[species.integrin]
wall_density_per_um2 = 4.0
"""))
    result = simulate(scene, seeds=[0, 1])
    assert np.any(result.capacity_growths >= 1) and not np.any(result.overflow)
    assert np.all(result.capacity >= result.max_bonds["integrin"])
    assert np.all(result.capacity <= 2 * result.max_bonds["integrin"].max())


@pytest.mark.filterwarnings("ignore::jaxad.scene.TimeStepWarning")  # E9's quick dt, on purpose
def test_fast_turnover_overflow_grows_to_a_capacity_near_its_bonds():
    """A cell-limited integrin at 100 /µm² on the cell, k_f0 1000 1/s, γ 4 Å and G = 1000 1/s
    (E9's costliest corner) holds about 180 bonds but loses thousands of formations at the
    sized 64 slots. Sized by the lost formations it once took 1024 slots after 2 ms (4096 after
    20 ms), 6–16× the bonds it held, at as many times the cost per step of every cell of its
    batch. Grown in place by one chunk's missing bonds (Little's law over the chunk), it ends
    within 2× its peak bonds, with nothing lost."""
    scene = parse_scene(previous_model("""
[scene]
duration_s = 0.002
dt_s = 1e-5
[flow]
shear_rate_per_s = 1000.0
[species.selectin]
wall_density_per_um2 = 40.0
[species.integrin]
wall_density_per_um2 = 1000.0
limiting = "cell"
cell_density_per_um2 = 100.0
kf0_per_s = 1000.0
gamma_angstrom = 4.0
"""))
    result = simulate(scene, seeds=[0, 1])
    assert np.any(result.capacity_growths >= 1) and not np.any(result.overflow)
    assert np.all(result.capacity >= result.max_bonds["integrin"])
    assert np.all(result.capacity <= 2 * result.max_bonds["integrin"].max())
