"""Why the implicit step's ln-gap guard fires in the stability matrix's extreme corner at some dt
and not at others; prints one JSON object.

The corner (tests/test_stability.py): selectin and ICAM-1 at 1000 /µm², γ 4 Å, k_f0 1e4 1/s,
G = 2000 1/s, float32, 3 ms from a cell without bonds, at dt 8–40× the default rule's 2.5e-6 s
there. Each dt runs twice on the same seeds, with the gap recorded every step (the
"trajectory" effect at one step):

- `shipped`: `jaxad.step.MAX_LOG_GAP_CHANGE` = 5, where a step that asks for |Δ ln ε| > 5
  (and lands above the balance floor) is limited and flags its cell (`FLAG_GAP_GUARD`, invalid);
- `unlimited`: the same with the limit at 50, so that the trajectory shows what each step asked
  for (Δ ln ε of a step that the floor did not stop).

Per dt: the formations allowed per step; the cells the shipped limit flagged; the bonds after
the first step; the largest |Δ ln ε| any step asked for (`unlimited`), the steps (counted from
0) at which each cell's largest came, and its median over cells; and the largest relative
difference in distance travelled between the two runs over the flagged cells (how much the
limit changed their result).

    python benchmarks/gap_guard_corner.py [--seeds 32] [--time-steps 2e-5 3e-5 4e-5 5e-5 ...]
"""

import argparse
import json
import warnings

import jax
import numpy as np

from jaxad import step as step_module
from jaxad.scene import TimeStepWarning, parse_scene
from jaxad.simulate import simulate

CORNER = """
[scene]
duration_s = 0.003
dt_s = {dt}
capacity = 16384
effects = ["gravity", "repulsion", "slip_on_rate", "trajectory"]
trajectory_interval_s = {dt}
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

UNLIMITED_LOG_GAP_CHANGE = 50.0
"""The limit of the `unlimited` runs: e⁵⁰ is finite in float32, and no step here asks for more
than about 6."""


def run(dt, seeds, limit):
    """`simulate` of the corner at `dt` with the ln-gap limit `limit` (the constant is read when
    the step is traced, so the compile caches are cleared first)."""
    shipped = step_module.MAX_LOG_GAP_CHANGE
    step_module.MAX_LOG_GAP_CHANGE = limit
    jax.clear_caches()
    try:
        with warnings.catch_warnings():  # dt is far above the rule on purpose
            warnings.simplefilter("ignore", TimeStepWarning)
            return simulate(parse_scene(CORNER.format(dt=dt)), seeds=np.arange(seeds))
    finally:
        step_module.MAX_LOG_GAP_CHANGE = shipped
        jax.clear_caches()


def compare(dt, seeds):
    """One dt's line (module docstring)."""
    shipped = run(dt, seeds, step_module.MAX_LOG_GAP_CHANGE)
    unlimited = run(dt, seeds, UNLIMITED_LOG_GAP_CHANGE)
    flagged = (shipped.flags & step_module.FLAG_GAP_GUARD) != 0
    # the trajectory's first sample is after the first step; the start is the equilibrium gap
    gaps = unlimited.trajectory["tip_gap_um"]  # (cells, steps)
    log_change = np.abs(np.diff(np.log(gaps), axis=1))
    largest_step = np.argmax(log_change, axis=1) + 1  # counted from 0, as step_index
    bonds = sum(unlimited.trajectory[key][:, 0] for key in unlimited.trajectory
                if key.startswith("bonds_"))
    # a flagged cell's statistics are NaN; its trajectory is kept
    travelled = [result.trajectory["distance_um"][:, -1] for result in (shipped, unlimited)]
    distance_change = np.abs(travelled[0] - travelled[1]) / np.abs(travelled[1])
    return {
        "dt_s": dt,
        "formations_per_step_allowed": shipped.final_static.max_formations_per_step,
        "flagged_cells": int(flagged.sum()),
        "bonds_after_first_step_median": float(np.median(bonds)),
        "largest_log_gap_change_asked": round(float(log_change.max()), 3),
        "at_steps": sorted({int(s) for s in largest_step}),
        "largest_log_gap_change_median_over_cells": round(float(np.median(
            log_change.max(axis=1))), 3),
        "flagged_cells_distance_max_relative_change": (
            float(distance_change[flagged].max()) if flagged.any() else None),
        "unlimited_invalid_cells": int((~unlimited.valid).sum()),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=32)
    parser.add_argument("--time-steps", type=float, nargs="+",
                        default=[2e-5, 3e-5, 4e-5, 5e-5, 6e-5, 7e-5, 1e-4])
    arguments = parser.parse_args(argv)
    report = {"limit": step_module.MAX_LOG_GAP_CHANGE, "seeds": arguments.seeds,
              "by_dt": [compare(dt, arguments.seeds) for dt in arguments.time_steps]}
    print(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    main()
