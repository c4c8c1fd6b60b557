"""Stability matrix (short runs): no NaN or Inf, and overflow flagged, never silent, over
densities 0–1000 /µm², shear 10–2000 1/s, γ 0.1–4 Å and k_f0 1–1e4 1/s, float32 and float64."""

import dataclasses
import itertools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxad import integrators
from jaxad import simulate as simulate_module
from jaxad.scene import TimeStepWarning, parse_scene
from jaxad.simulate import simulate
from jaxad.step import FLAG_GAP_GUARD, FLAG_NONFINITE, capacity_flag

pytestmark = pytest.mark.hard  # part of the hard-case matrix (docs/design/stability.md)

DENSITIES = (0.0, 30.0, 1000.0)
SHEAR_RATES = (10.0, 2000.0)
COMPLIANCES_UM = (0.1e-4, 4e-4)
ON_RATES = (1.0, 1e4)


MATRIX_DT_S = 3e-5
"""The matrix's one dt (s) for every corner, 10 and 2000 1/s alike: 12× the rule's dt·G at
2000 1/s (`jaxad.scene.default_dt_s`: 2.5e-6 s there). At 4e-5 and 5e-5 s the densest, fastest,
most compliant corner at 2000 1/s needs the implicit step's ln-gap guard in 7 and 9 of 32
cells (6e-5 s: 1), which are then flagged invalid, not silent; at 2.5e-6, 1e-5–3e-5, 7e-5 and
1e-4 s in none. The largest step of the cell's first collapse onto its bonds peaks at
|Δ ln ε| ≈ 5.2 near 5e-5 s, just above the limit of 5 (docs/design/stability.md, section 5;
`test_gap_guard_corner_limit_leaves_the_flagged_cells_results`)."""


def matrix_scene(precision):
    return parse_scene(f"""
[scene]
duration_s = 0.003
dt_s = {MATRIX_DT_S}
precision = "{precision}"
capacity = 16
chunk_steps = 150
[species.selectin]
[species.integrin]
""")


def matrix_parameters(scene, corners):
    base = scene.parameters()
    columns = np.array(corners, dtype=float).T  # (4, cells)
    density, shear, compliance, on_rate = (jnp.asarray(c, scene.static.dtype) for c in columns)
    species = {
        name: dataclasses.replace(
            parameters, wall_density_per_um2=density, reactive_compliance_um=compliance,
            unstressed_on_rate_per_s=on_rate,
            cell_density_per_um2=jnp.broadcast_to(parameters.cell_density_per_um2,
                                                  density.shape),
            unstressed_off_rate_per_s=jnp.broadcast_to(parameters.unstressed_off_rate_per_s,
                                                       density.shape))
        for name, parameters in base.species.items()
    }
    batched = simulate_module.batch_parameters(base, len(corners))
    return dataclasses.replace(batched, shear_rate_per_s=shear, species=species)


def check_matrix(precision, corners):
    scene = matrix_scene(precision)
    parameters = matrix_parameters(scene, corners)
    result = simulate(scene, parameters, seeds=np.arange(len(corners)), progress=False)
    arrays = [result.mean_velocity_um_per_s, result.paused_fraction,
              result.hydrodynamic_velocity_um_per_s,
              *result.mean_bonds.values(), *result.max_bonds.values()]
    for array in arrays:
        assert np.all(np.isfinite(array))
    assert not np.any(result.flags & FLAG_NONFINITE)
    # bonds can only slow the sphere (V ≤ V_H; −1% allows the backward recoil of a tether)
    assert np.all(result.velocity_ratio <= 1.0 + 1e-4)
    assert np.all(result.velocity_ratio >= -0.01)
    # Overflow is never silent: every cell that needed more slots than the starting 16 made its
    # batch grow, and ended with enough for the most bonds it held.
    for name in result.max_bonds:
        needed = result.max_bonds[name] > scene.static.capacity
        assert np.all(result.capacity_growths[needed] > 0)
        assert np.all(result.capacity >= result.max_bonds[name])
    assert not np.any(result.overflow)
    dense = np.array([c[0] for c in corners]) == 1000.0
    fast = np.array([c[3] for c in corners]) == 1e4
    # the dense, fast-binding corners overflow 16 slots within 3 ms (at least one: the
    # in-series slip form binds a fast reaction at its transport rate, so not every one)
    assert np.any(result.capacity_growths[dense & fast] > 0)
    empty = np.array([c[0] for c in corners]) == 0.0
    assert np.all(result.formations["selectin"][empty] == 0)
    return result


def corners_of(densities):
    return [list(c) for c in itertools.product(densities, SHEAR_RATES, COMPLIANCES_UM,
                                               ON_RATES)]


def test_stability_matrix_float32_corners():
    check_matrix("float32", corners_of((0.0, 1000.0)))


def test_stability_matrix_float64_extremes(float64):
    """The four corners where both rates and forces are extreme, in float64."""
    check_matrix("float64", [[1000.0, 2000.0, 4e-4, 1e4], [1000.0, 10.0, 0.1e-4, 1e4],
                             [1000.0, 2000.0, 0.1e-4, 1.0], [0.0, 2000.0, 4e-4, 1e4]])


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_stability_matrix_full(precision, float64):
    check_matrix(precision, corners_of(DENSITIES))


def test_overflow_without_growth_is_reported(monkeypatch):
    """With growth disabled, a cell that runs out of slots says so: it is not dropped."""
    monkeypatch.setattr("jaxad.simulate.growth.MAX_GROWTHS", 0)
    scene = matrix_scene("float32")
    parameters = matrix_parameters(scene, [[1000.0, 100.0, 0.39e-4, 1e4]])
    result = simulate(scene, parameters, seeds=[0], progress=False)
    assert result.overflow[0]
    assert result.flags[0] & (capacity_flag("selectin") | capacity_flag("integrin"))
    assert result.capacity_growths[0] == 0
    assert max(v[0] for v in result.max_bonds.values()) == scene.static.capacity


GAP_GUARD_CORNER = """
[scene]
duration_s = 0.003
dt_s = 5e-5
capacity = 16384
effects = ["gravity", "repulsion", "slip_on_rate", "trajectory"]
trajectory_interval_s = 5e-5
[flow]
shear_rate_per_s = 2000.0
[species.selectin]
wall_density_per_um2 = 1000.0
gamma_angstrom = 4.0
kf0_per_s = 1e4
[species.integrin]
wall_density_per_um2 = 1000.0
gamma_angstrom = 4.0
kf0_per_s = 1e4
"""
"""The matrix's most extreme corner (selectin and ICAM-1 1000 /µm², γ 4 Å, k_f0 1e4 1/s,
G = 2000 1/s, float32, 3 ms from a cell without bonds) at dt 5e-5 s, 20× the rule's there, with
the gap recorded every step."""


def _corner_with_log_gap_limit(limit, seeds):
    """The corner run with `jaxad.integrators.MAX_LOG_GAP_CHANGE` = `limit` (read when the step is
    traced: the compile caches are cleared before, and after the shipped limit is back)."""
    shipped = integrators.MAX_LOG_GAP_CHANGE
    integrators.MAX_LOG_GAP_CHANGE = limit
    jax.clear_caches()
    try:
        with warnings.catch_warnings():  # dt is far above the rule on purpose
            warnings.simplefilter("ignore", TimeStepWarning)
            return simulate(parse_scene(GAP_GUARD_CORNER), seeds=np.arange(seeds),
                            progress=False)
    finally:
        integrators.MAX_LOG_GAP_CHANGE = shipped
        jax.clear_caches()


@pytest.mark.slow
def test_gap_guard_corner_limit_leaves_the_flagged_cells_results():
    """In the corner at dt 5e-5 s, some cells ask for a step of |Δ ln ε| > 5 as they collapse
    onto thousands of new bonds, and are flagged. With the limit at 50 instead (e⁵⁰ is finite
    in float32; no step asks for more than about 6), no cell goes invalid, and the flagged
    cells travel the same distance: the balance floor and the next step finish the collapse.
    1e-5 relative is 100× float32 rounding of a distance of about 0.5 µm over 60 steps
    (measured: 4e-7; docs/design/stability.md, section 5)."""
    shipped = _corner_with_log_gap_limit(integrators.MAX_LOG_GAP_CHANGE, 32)
    unlimited = _corner_with_log_gap_limit(50.0, 32)
    flagged = (shipped.flags & FLAG_GAP_GUARD) != 0
    assert flagged.sum() >= 1
    gaps = unlimited.trajectory["tip_gap_um"]  # (cells, steps), the first after one step
    assert np.abs(np.diff(np.log(gaps), axis=1)).max() > 5.0
    assert np.all(unlimited.valid)
    travelled = [result.trajectory["distance_um"][flagged, -1] for result in (shipped, unlimited)]
    np.testing.assert_allclose(travelled[0], travelled[1], rtol=1e-5)
