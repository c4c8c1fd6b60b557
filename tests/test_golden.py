"""Golden results: a fixed set of short scenes whose per-seed results are checked into
tests/golden/expected.json, so that a refactor that should change no result can show it.

The cases (`CASES`) cover both species, every optional effect on and off, exact and smoothed
kinetics on the differentiable path (with a gradient), a sweep with two time-step groups and a
run whose bond capacity grows. Each compiled program costs ~10 s of CPU here, so the cases
share what they can: six programs, 90–100 s of CPU from a cold start, ~30 s with the
compilation cache that tests/conftest.py sets (measured on 2 shared cores, 2026-12):

- `two_species_all_effects_grown` (float64, `jaxad.simulate`): selectin and integrin with
  gravity, repulsion, slip, tether extraction and a trajectory, started from
  `GROWN_START_CAPACITY` bond slots so that the run grows its capacity (checked: it reports
  the growth, and ends valid without overflow);
- `smoothed_gradient` (float64, `jaxad.differentiable`): smoothed kinetics, selectin; per seed
  V/V_H, the smoothed paused fraction and the Jacobian of V/V_H in (log k_f0, log wall
  density);
- `exact_differentiable` (float32): the same path with exact kinetics, both species;
- `sweep_effects_off` (float32, `jaxad.sweep`): integrin alone with gravity, slip, tether
  extraction and the trajectory off, over shear rates 100 and 1000 1/s with no dt_s, so each
  rate runs its own dt (two time-step groups), assembled from its store. Repulsion stays on:
  with neither weight nor repulsion the cell meets the wall and the gap guard makes the run
  invalid (NaN statistics).

Tolerances. A float64 case must match bit for bit (`numpy.testing.assert_array_equal`, NaN
equal to NaN). A float32 case must match its integers (bond counts, flags, growths) exactly
and its floats to rtol `FLOAT32_RTOL` = 1e-5 (atol `FLOAT32_ATOL` for values near 0): a
refactor may let XLA fuse or order float32 sums differently (ulp 1.2e-7), and such rounding
accumulated over the 10³–10⁴ steps of a case stays near 1e-6; a changed event or physics term
moves the results by far more. Bit-exact float64 holds on the environment that wrote the file
(`environment()`: backend, jax/jaxlib/numpy versions, CPU); on another one XLA may compile
other instructions, so there float64 cases are held to the float32 tolerance too.

Regenerating. A deliberate change of the physics (never a refactor) rewrites the file, in a
commit of its own that says why the numbers moved:

    PYTHONPATH=$PWD python tests/test_golden.py --regenerate

If a refactor renames a field of a result, change the reading of it in `_simulation_values`,
`_differentiable_values` or `_sweep_values` (the names in the file stay), not the numbers.
"""

import argparse
import json
import platform
import sys
import tempfile
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxad import differentiable, sweep
from jaxad.scene import parse_scene
from jaxad.simulate import simulate

EXPECTED_PATH = Path(__file__).parent / "golden" / "expected.json"
FLOAT32_RTOL = 1e-5
FLOAT32_ATOL = 1e-9
GROWN_START_CAPACITY = 4

GROWN_SCENE = f"""
[scene]
duration_s = 0.05
dt_s = 5e-5
precision = "float64"
capacity = {GROWN_START_CAPACITY}
effects = ["gravity", "repulsion", "slip_on_rate", "tether_extraction", "trajectory"]
trajectory_interval_s = 0.005
[analysis]
pause_window_s = 0.01
[species.selectin]
wall_density_per_um2 = 30.0
[species.integrin]
wall_density_per_um2 = 20.0
"""

SMOOTHED_SCENE = """
[scene]
duration_s = 0.02
dt_s = 5e-5
precision = "float64"
[analysis]
pause_window_s = 0.005
[species.selectin]
wall_density_per_um2 = 10.0
"""

EXACT_SCENE = """
[scene]
duration_s = 0.02
dt_s = 5e-5
[analysis]
pause_window_s = 0.005
[species.selectin]
wall_density_per_um2 = 10.0
[species.integrin]
wall_density_per_um2 = 4.0
"""

SWEEP_SCENE = """
[scene]
duration_s = 0.02
effects = ["repulsion"]
[analysis]
pause_window_s = 0.005
[species.integrin]
wall_density_per_um2 = 20.0
[sweep]
seeds = 2
flow.shear_rate_per_s = [100, 1000]
"""


def _array(values):
    return np.asarray(values).tolist()


def _counts(values):
    """Counts (held in floats by some results) as integers, which every case matches exactly."""
    return np.asarray(values).astype(np.int64)


def _simulation_values(result):
    """The per-seed results of a `jaxad.simulate.SimulationResult`, by golden name."""
    values = {
        "mean_velocity_um_per_s": result.mean_velocity_um_per_s,
        "velocity_ratio": result.velocity_ratio,
        "paused_fraction": result.paused_fraction,
        "windows": _counts(result.windows),
        "pauses": _counts(result.pauses),
        "velocity_histogram": _counts(result.velocity_histogram),
        "flags": result.flags,
        "valid": result.valid,
        "overflow": result.overflow,
        "first_nonfinite_step": result.first_nonfinite_step,
        "capacity_growths": result.capacity_growths,
        "capacity": result.capacity,
    }
    for name in sorted(result.mean_bonds):
        values[f"mean_bonds_{name}"] = result.mean_bonds[name]
        values[f"max_bonds_{name}"] = _counts(result.max_bonds[name])
        values[f"formations_{name}"] = _counts(result.formations[name])
        values[f"breakages_{name}"] = _counts(result.breakages[name])
        values[f"mean_lifetime_s_{name}"] = result.mean_lifetime_s[name]
        values[f"final_capacity_{name}"] = result.final_static.capacities[name]
    for name, samples in sorted((result.trajectory or {}).items()):
        values[f"trajectory_{name}"] = samples
    return {name: _array(value) for name, value in values.items()}


def _scaled(parameters, log_factors):
    """`parameters` with selectin's k_f0 and wall density times exp(`log_factors`)."""
    selectin = parameters.species["selectin"]
    return eqx.tree_at(
        lambda p: [p.species["selectin"].unstressed_on_rate_per_s,
                   p.species["selectin"].wall_density_per_um2],
        parameters, [selectin.unstressed_on_rate_per_s * jnp.exp(log_factors[0]),
                     selectin.wall_density_per_um2 * jnp.exp(log_factors[1])])


def _differentiable_values(run):
    """The per-seed results of a `jaxad.differentiable.DifferentiableRun`, by golden name."""
    return {"velocity_ratio": _array(run.velocity_ratio),
            "paused_fraction": _array(run.paused_fraction),
            "flags": _array(run.flags)}


def grown_case():
    result = simulate(parse_scene(GROWN_SCENE), seeds=[0, 1])
    return _simulation_values(result)


def smoothed_gradient_case():
    with jax.enable_x64(True):
        scene = parse_scene(SMOOTHED_SCENE)
        run_plan = differentiable.plan(scene, kinetics="smoothed")
        base = scene.parameters()
        seeds = [0, 1, 2]

        def per_seed(log_factors):
            run = differentiable.run_cells(run_plan, _scaled(base, log_factors), seeds)
            return run.velocity_ratio, run

        zero = jnp.zeros(2, jnp.float64)
        jacobian, run = differentiable.jacobian(per_seed, zero)
        values = _differentiable_values(run)
        values["velocity_ratio_jacobian_log_kf0_log_density"] = _array(jacobian)
        values["overflowed"] = _array(run.overflowed(run_plan))
    return values


def exact_differentiable_case():
    scene = parse_scene(EXACT_SCENE)
    run_plan = differentiable.plan(scene, kinetics="exact")
    run = differentiable.run_cells(run_plan, scene.parameters(), [0, 1])
    values = _differentiable_values(run)
    values["overflowed"] = _array(run.overflowed(run_plan))
    return values


SWEEP_VARIABLES = ("mean_velocity_um_per_s", "velocity_ratio", "paused_fraction",
                   "pause_windows", "pauses", "velocity_histogram", "flags", "overflow",
                   "capacity", "mean_bonds_integrin", "max_bonds_integrin",
                   "formations_integrin", "mean_bond_lifetime_s_integrin", "time_step_s")


def _sweep_values(dataset):
    """The per-cell variables of an assembled sweep dataset, by golden name."""
    values = {name: _array(dataset[name].values) for name in SWEEP_VARIABLES}
    values["capacity_growths"] = _array(dataset["capacity_growths"].values)
    values["shear_rate_per_s"] = _array(dataset["flow_shear_rate_per_s"].values)
    return values


def sweep_case():
    parsed = sweep.parse_sweep(SWEEP_SCENE)
    with tempfile.TemporaryDirectory() as out:
        return _sweep_values(sweep.run(parsed, Path(out) / "store", progress=False))


CASES = {
    "two_species_all_effects_grown": ("float64", grown_case),
    "smoothed_gradient": ("float64", smoothed_gradient_case),
    "exact_differentiable": ("float32", exact_differentiable_case),
    "sweep_effects_off": ("float32", sweep_case),
}
"""name → (precision, function returning {quantity: per-seed values as nested lists})."""


def environment():
    """What bit-exact float64 results depend on besides the code."""
    import jaxlib

    cpu = ""
    try:
        cpu = next((line.split(":", 1)[1].strip() for line in
                    Path("/proc/cpuinfo").read_text().splitlines()
                    if line.startswith("model name")), "")
    except OSError:
        pass
    return {"backend": jax.default_backend(), "jax": jax.__version__,
            "jaxlib": jaxlib.__version__, "numpy": np.__version__,
            "machine": platform.machine(), "cpu": cpu}


def regenerate(path=EXPECTED_PATH):
    """Run every case and write the expected values (floats in full repr) to `path`."""
    cases = {name: {"precision": precision, "values": function()}
             for name, (precision, function) in CASES.items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"environment": environment(), "cases": cases}, indent=1,
                               sort_keys=True) + "\n")


@pytest.fixture(scope="module")
def expected():
    return json.loads(EXPECTED_PATH.read_text())


def _compare(name, got, want, precision, exact):
    assert sorted(got) == sorted(want), f"{name}: the quantities differ from the golden file"
    for quantity, values in want.items():
        actual, wanted = np.asarray(got[quantity]), np.asarray(values)
        message = f"{name}.{quantity}"
        assert actual.shape == wanted.shape, message
        if exact or not np.issubdtype(wanted.dtype, np.floating):
            np.testing.assert_array_equal(actual, wanted, err_msg=message)
        else:
            np.testing.assert_allclose(actual, wanted, rtol=FLOAT32_RTOL, atol=FLOAT32_ATOL,
                                       err_msg=message)


@pytest.mark.parametrize("name", list(CASES))
def test_golden_results_unchanged(name, expected):
    precision, function = CASES[name]
    case = expected["cases"][name]
    assert case["precision"] == precision
    same_environment = expected["environment"] == environment()
    _compare(name, function(), case["values"], precision,
             exact=precision == "float64" and same_environment)


def test_golden_cases_exercise_what_they_name(expected):
    """The golden file holds what its cases claim to cover: the grown run grew and reports it,
    the sweep ran two time steps, the differentiable runs fit their sizes and the gradient is
    finite and nonzero, and every run has bonds to tell a change by."""
    cases = {name: case["values"] for name, case in expected["cases"].items()}
    grown = cases["two_species_all_effects_grown"]
    assert max(grown["capacity_growths"]) >= 1
    assert grown["final_capacity_selectin"] > GROWN_START_CAPACITY
    assert not any(grown["overflow"]) and all(grown["valid"])
    assert sum(grown["formations_selectin"]) > 0 and sum(grown["formations_integrin"]) > 0
    swept = cases["sweep_effects_off"]
    assert np.sum(swept["formations_integrin"]) > 0 and np.all(np.asarray(swept["flags"]) == 0)
    time_steps = np.asarray(swept["time_step_s"])
    assert len(np.unique(time_steps)) == 2
    np.testing.assert_allclose(sorted(np.unique(time_steps)), [5e-6, 5e-5], rtol=1e-12)
    for name in ("smoothed_gradient", "exact_differentiable"):
        assert not any(cases[name]["overflowed"])
    jacobian = np.asarray(cases["smoothed_gradient"]["velocity_ratio_jacobian_log_kf0_log_density"])
    assert jacobian.shape == (3, 2) and np.all(np.isfinite(jacobian)) and np.all(jacobian != 0)


if __name__ == "__main__":
    arguments = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    arguments.add_argument("--regenerate", action="store_true",
                           help=f"rewrite {EXPECTED_PATH}")
    if not arguments.parse_args().regenerate:
        sys.exit("nothing to do: pass --regenerate (a deliberate physics change only)")
    regenerate()
