"""What a dense two-receptor cell costs, and what per-species capacity and the capped event
supply save; measured in one run, prints one JSON object.

The scene is from E7's densest family (docs/results/studies.md): integrin γ 4 Å and k_f0 1000 1/s,
G = 100 1/s, the default dt; by default selectin 10 /µm², ICAM-1 30 /µm², whose sizing allows
16 formations per step (the Poisson tail of its fastest, fresh-contact rate), where a settled
cell forms about one bond in a hundred steps. A first automatic run (`jaxad.simulate`, sizing
each species and growing it in place) finds the sizes the cells need
(`SimulationResult.final_static`); then each variant runs at those sizes from t = 0 (the
fresh-contact transient included, as in a sweep), as chained compiled chunks of
`jaxad.simulate` on one device:

- `shipped`: each species at its own capacity, the event supply started at most at
  `jaxad.simulate.EVENTS_PER_CHUNK_START_CAP`;
- `one_capacity`: every species at the largest capacity;
- `uncapped_events`: the sizing rule's event supply (the fastest rate's, without the cap);
- `before`: both (the engine before 2026-12-20).

Each variant is compiled first, then runs `--repeats` times, alternated; the fastest counts.
The bonds and events are the same in all (slots are filled first-free; the n-th event of a
cell depends on its seed and n only), so every cell's distance, formations and bond-steps
must be identical to `shipped`'s: `identical_to_shipped`.

`--selectin 100 --icam 100` gives the densest point of E7's grid (33 formations per step).

    python benchmarks/dense_cell.py [--cells 128] [--duration 0.3] [--repeats 3]
                                    [--selectin 10] [--icam 30]
"""

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxad import simulate as simulate_module
from jaxad.scene import parse_scene
from jaxad.simulate import simulate

SCENE = """
[scene]
duration_s = {duration}
[species.selectin]
wall_density_per_um2 = {selectin}
[species.integrin]
wall_density_per_um2 = {icam}
gamma_angstrom = 4.0
kf0_per_s = 1000.0
"""


def compiled_run(scene, static, steps, seeds):
    """A function running `steps` steps of the batch from t = 0 as chained compiled chunks of
    `jaxad.simulate` (one device, sizes fixed)."""
    cells = len(seeds)
    parameters = simulate_module._as_batch(scene, scene.parameters(), cells)
    state = simulate_module._initial_batched(static, parameters)
    seeds = jnp.asarray(seeds, jnp.uint32)
    velocity = simulate_module._hydrodynamic_velocity(parameters)
    chunk = simulate_module._chunk_batched.lower(
        static, static.chunk_steps, state, parameters, seeds, velocity).compile()

    def run():
        current = state
        for _ in range(steps // static.chunk_steps):
            current = chunk(current, parameters, seeds, velocity)[0]
        return jax.block_until_ready(current)

    return run


def statistics(state):
    """Per cell: distance travelled (µm), and per species formations and bond-steps."""
    reducers = state.reducers.species
    return {"distance_um": np.asarray(state.distance_um - state.distance_compensation),
            **{f"formations_{name}": np.asarray(r.formations) for name, r in reducers.items()},
            **{f"bond_steps_{name}": np.asarray(r.bond_steps) for name, r in reducers.items()}}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, default=128)
    parser.add_argument("--duration", type=float, default=0.3, help="simulated seconds")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--selectin", type=float, default=10.0, help="wall density (1/µm²)")
    parser.add_argument("--icam", type=float, default=30.0, help="wall density (1/µm²)")
    arguments = parser.parse_args(argv)
    scene = parse_scene(SCENE.format(duration=arguments.duration, selectin=arguments.selectin,
                                     icam=arguments.icam))
    seeds = np.arange(arguments.cells)
    automatic = simulate(scene, seeds=seeds)
    final = automatic.final_static
    steps = scene.total_steps - scene.total_steps % final.chunk_steps
    rule = simulate_module.sized_for_steps(
        scene.static, simulate_module._as_batch(scene, scene.parameters(), len(seeds)),
        scene.total_steps, growable=False).events_per_chunk
    uncapped = dataclasses.replace(final, events_per_chunk=max(rule, final.events_per_chunk))
    variants = {"shipped": final, "one_capacity": final.with_capacities(final.capacity),
                "uncapped_events": uncapped,
                "before": uncapped.with_capacities(final.capacity)}
    runs = {name: compiled_run(scene, static, steps, seeds) for name, static in variants.items()}
    walls = {name: [] for name in variants}
    outcomes = {}
    for _ in range(arguments.repeats):
        for name, run in runs.items():
            started = time.perf_counter()
            outcomes[name] = statistics(run())
            walls[name].append(time.perf_counter() - started)
    report = {"scene": f"selectin {arguments.selectin:g} /µm², ICAM-1 {arguments.icam:g} /µm², "
                       "γ_int 4 Å, k_f0,int 1000 1/s, G 100 1/s",
              "cells": arguments.cells, "steps": steps, "dt_s": scene.static.dt_s,
              "chunk_steps": final.chunk_steps, "device": str(jax.devices()[0]),
              "max_bonds": {name: int(bonds.max())
                            for name, bonds in automatic.max_bonds.items()},
              "mean_formations_per_step": {
                  name: float(formed.mean() / scene.total_steps)
                  for name, formed in automatic.formations.items()}}
    for name, static in variants.items():
        wall = min(walls[name])
        report[name] = {
            "capacities": static.capacities,
            "max_formations_per_step": static.max_formations_per_step,
            "events_per_chunk": static.events_per_chunk,
            "wall_s": wall, "all_wall_s": walls[name],
            "ns_per_cell_step": 1e9 * wall / (arguments.cells * steps),
            "time_over_shipped": wall / min(walls["shipped"]),
            "identical_to_shipped": all(
                np.array_equal(values, outcomes["shipped"][key])
                for key, values in outcomes[name].items())}
    print(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    main()
