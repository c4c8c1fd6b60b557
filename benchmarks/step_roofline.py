"""Step throughput at capacity 64 as a fraction of this machine's elementwise roofline, one run.

The roofline probe (`roofline` below) is an elementwise reference: a jitted `lax.scan` over a
(batch, capacity) float32 array doing a square root, an exp, a compare, a select and a few
multiply-adds per slot, like a bond-slot
update. It is run in the same process, interleaved with the engine, so that both see the same
machine load; the figure to compare across code versions is the *fraction*.

Prints one JSON object: per variant (each model preset of `--presets`, default the calibrated
model and the previous one, at the same 64 slots; with several `--integrators`, each preset
with each), the engine's cell-steps per second (`jaxad.simulate`, a second, compiled call) and
its fraction of the probe's cell-steps per second at the same batch and capacity, best of
`--repeats` rounds that alternate every variant with the probe; and the first variant's cost per
cell-step over each other's (`cost_ratio`, best against best, > 1: the first is dearer;
`cost_ratio_median_of_rounds`, the median of the rounds' own ratios, steadier under load).

    python benchmarks/step_roofline.py [--batch 256] [--steps 2000] [--repeats 3]
                                       [--presets calibrated,previous]
    python benchmarks/step_roofline.py --presets calibrated --integrators implicit,pade
"""

import argparse
import json
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxad.scene import parse_scene
from jaxad.simulate import simulate

SCENE = """
[model]
preset = "{preset}"
[scene]
duration_s = {duration}
dt_s = 1e-7
integrator = "{integrator}"
capacity = 64
chunk_steps = {steps}
[species.selectin]
wall_density_per_um2 = 100.0
"""
"""Selectin at 100 /µm², so that the engine keeps all 64 slots (its capacity estimate is
about twice the 69 molecules of a full contact disk)."""


def roofline(batch, capacity, steps):
    """Cell-steps per second of the elementwise probe at (batch, capacity), one timed call."""
    def body(carry, _):
        x, accumulated = carry
        length = jnp.sqrt(x * x + 1.0)
        force = 1e5 * (length - 0.02)
        rate = 2.4 * jnp.exp(jnp.clip(3.9e-5 * jnp.abs(force) / 4.11e-3, -80.0, 80.0))
        accumulated = accumulated + rate * 1e-5
        x = jnp.where(accumulated > 1.0, 0.0, x + 1e-7 * force)
        return (x, accumulated), None

    run = jax.jit(lambda c: jax.lax.scan(body, c, None, length=steps)[0])
    state = (jnp.full((batch, capacity), 0.02, jnp.float32),
             jnp.zeros((batch, capacity), jnp.float32))
    jax.block_until_ready(run(state))

    def timed():
        started = time.perf_counter()
        jax.block_until_ready(run(state))
        return batch * steps / (time.perf_counter() - started)
    return timed


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--presets", default="calibrated,previous",
                        help="comma-separated `[model] preset` names, compared at equal slots")
    parser.add_argument("--integrators", default="implicit",
                        help="comma-separated `[scene] integrator` names; with more than one, "
                        "each preset runs each (named preset/integrator)")
    arguments = parser.parse_args(argv)
    integrators = arguments.integrators.split(",")
    variants = {(f"{preset}/{integrator}" if len(integrators) > 1 else preset):
                (preset, integrator) for preset in arguments.presets.split(",")
                for integrator in integrators}
    presets = list(variants)
    scenes = {name: parse_scene(SCENE.format(preset=preset, integrator=integrator,
                                             duration=arguments.steps * 1e-7,
                                             steps=arguments.steps))
              for name, (preset, integrator) in variants.items()}
    seeds = np.arange(arguments.batch)
    capacities = {name: int(simulate(scene, seeds=seeds).capacity.max())  # compiles
                  for name, scene in scenes.items()}
    probe = roofline(arguments.batch, 64, arguments.steps)
    engine, limit = {name: [] for name in presets}, []
    for _ in range(arguments.repeats):
        for name, scene in scenes.items():
            started = time.perf_counter()
            simulate(scene, seeds=seeds)
            engine[name].append(arguments.batch * arguments.steps
                                / (time.perf_counter() - started))
        limit.append(probe())
    models = {name: {"capacity": capacities[name],
                     "engine_cell_steps_per_s": max(engine[name]),
                     "fraction_of_roofline": max(engine[name]) / max(limit),
                     "fractions_per_round": [e / r for e, r in zip(engine[name], limit,
                                                                   strict=True)]}
              for name in presets}
    first = presets[0]
    print(json.dumps({
        "batch": arguments.batch, "steps": arguments.steps, "models": models,
        "roofline_cell_steps_per_s": max(limit),
        "cost_ratio": {f"{first}/{name}": max(engine[name]) / max(engine[first])
                       for name in presets[1:]},
        "cost_ratio_median_of_rounds": {
            f"{first}/{name}": float(np.median(np.array(engine[name]) / np.array(engine[first])))
            for name in presets[1:]},
        "jax": jax.__version__, "machine": platform.machine(),
        "cpu_devices": len(jax.devices()),
    }))


if __name__ == "__main__":
    main()
