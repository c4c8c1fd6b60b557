"""Whether packing a species' slot arrays into one array speeds the step; measured in one run,
prints one JSON object.

The step keeps each species' bonds as nine arrays of the slots (`jaxad.state.BondArrays`), and
XLA's CPU backend writes each in its own kernel at the end of a step: the profile at the
defaults put writing new bonds at a quarter of the step (docs/results/performance.md). This
benchmark runs the scan of `jaxad.simulate` two ways on the same batch, compiled first and then
alternated `--repeats` times, with process CPU time per cell-step:

- `nine_arrays`: the shipped chunk (`jaxad.simulate._chunk`);
- `packed`: the same step, its carry repacked after each step into one float array (the seven
  float fields, plus formation progress and tether length where the scene has them) and one
  int32 array (age and active) per species, and unpacked before the next. `--layout stack`
  stacks the fields on a new axis, (fields, slots) per cell; `--layout concatenate` joins
  them end to end, (fields · slots,).

Packing moves data only, so the final states must be bit-identical: `identical`.

    JAXAD_CPU_DEVICES=1 taskset -c 1 python benchmarks/packed_slots.py [--density 10]
        [--capacity 16] [--batch 128] [--steps 2000] [--repeats 6] [--layout concatenate]
"""

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxad import simulate as simulate_module
from jaxad import step as step_module
from jaxad.scene import parse_scene
from jaxad.state import BondArrays

sys.path.insert(0, str(Path(__file__).resolve().parent))

from step_profile import SCENE  # noqa: E402

DT_S = 3e-5
"""The time step (s) of the measurements in docs/results/performance.md (the default rule's before
2026-12-20)."""

FLOAT_FIELDS = ("wall_anchor_x", "wall_anchor_y", "extension_x", "extension_y", "hazard",
                "hazard_compensation", "threshold")
OPTIONAL_FIELDS = ("formation_progress", "tether_length_um")


def packer(layout):
    """(pack, unpack) of a cell state's bonds in `layout` ("stack" or "concatenate")."""
    join = jnp.stack if layout == "stack" else jnp.concatenate

    def split(packed, count):
        if layout == "stack":
            return list(packed)
        size = packed.shape[0] // count
        return [packed[k * size:(k + 1) * size] for k in range(count)]

    def pack(state):
        bonds = {}
        for name, slots in state.bonds.items():
            fields = FLOAT_FIELDS + tuple(f for f in OPTIONAL_FIELDS
                                          if getattr(slots, f) is not None)
            bonds[name] = (fields, join([getattr(slots, f) for f in fields]),
                           join([slots.age_steps, slots.active.astype(jnp.int32)]))
        fields = {name: packed[0] for name, packed in bonds.items()}
        return dataclasses.replace(
            state, bonds={name: packed[1:] for name, packed in bonds.items()}), fields

    def unpack(state, fields):
        bonds = {}
        for name, (floats, integers) in state.bonds.items():
            age, active = split(integers, 2)
            bonds[name] = BondArrays(
                active=active != 0, age_steps=age,
                **dict(zip(fields[name], split(floats, len(fields[name])), strict=True)))
        return dataclasses.replace(state, bonds=bonds)

    return pack, unpack


def packed_chunk(layout):
    """`jaxad.simulate._chunk` without trajectories, its scan carrying packed bonds."""
    pack, unpack = packer(layout)

    def chunk(static, steps, state, parameters, seed, hydrodynamic_velocity):
        step = step_module.make_step(static)
        state = simulate_module.draw_events(static, state, seed)
        state = dataclasses.replace(
            state, reducers=simulate_module._open_window_kept(static, state.reducers))
        packed, fields = pack(state)

        def advance(carry, _):
            return pack(step(unpack(carry, fields), parameters, hydrodynamic_velocity))[0], None

        packed, _ = jax.lax.scan(advance, packed, None, length=steps)
        return unpack(packed, fields), None

    return jax.jit(jax.vmap(chunk, in_axes=(None, None, 0, 0, 0, 0)), static_argnums=(0, 1))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--density", type=float, default=10.0,
                        help="selectin wall density (1/µm²)")
    parser.add_argument("--capacity", type=int, default=16)
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=6)
    parser.add_argument("--layout", choices=("stack", "concatenate"), default="concatenate")
    arguments = parser.parse_args(argv)
    scene = parse_scene(SCENE.format(duration=arguments.steps * DT_S, dt=DT_S,
                                     steps=arguments.steps, capacity=arguments.capacity,
                                     density=arguments.density))
    batch, steps = arguments.batch, arguments.steps
    parameters = simulate_module._as_batch(scene, scene.parameters(), batch)
    static = simulate_module.sized_static(scene, parameters)
    inputs = (simulate_module._initial_batched(static, parameters), parameters,
              np.arange(batch, dtype=np.uint32), simulate_module._hydrodynamic_velocity(parameters))
    variants = {
        "nine_arrays": simulate_module._chunk_batched.lower(static, steps, *inputs).compile(),
        "packed": packed_chunk(arguments.layout).lower(static, steps, *inputs).compile(),
    }
    finals = {name: jax.block_until_ready(run(*inputs)) for name, run in variants.items()}
    identical = all(jax.tree_util.tree_leaves(jax.tree_util.tree_map(
        lambda a, b: bool(np.array_equal(np.asarray(a), np.asarray(b))),
        finals["nine_arrays"], finals["packed"])))
    nanoseconds = {name: [] for name in variants}
    for _ in range(arguments.repeats):
        for name, run in variants.items():
            start = time.process_time()
            jax.block_until_ready(run(*inputs))
            nanoseconds[name].append((time.process_time() - start) / (batch * steps) * 1e9)
    best = {name: min(times) for name, times in nanoseconds.items()}
    report = {
        "batch": batch, "capacity": static.capacity, "steps": steps,
        "density_per_um2": arguments.density, "layout": arguments.layout,
        "identical": identical,
        "cpu_nanoseconds_per_cell_step": {name: [round(t) for t in times]
                                          for name, times in nanoseconds.items()},
        "best": {name: round(t) for name, t in best.items()},
        "packed_over_nine_arrays": round(best["packed"] / best["nine_arrays"], 3),
        "jax": jax.__version__, "devices": len(jax.devices()),
    }
    print(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    main()
