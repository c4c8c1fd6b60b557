"""The step against this machine's roofline: its flops and bytes per cell-step from XLA's cost
analysis of the compiled step, its measured rate, and this machine's peak flop rate and memory
bandwidth from small probes, all measured in one run (JSON).

- **Counts.** `jax.jit(vmap(step)).lower(...).compile().cost_analysis()` of one step of a batch
  (XLA counts a loop's body once, so the step itself is compiled, not the scanned chunk):
  `flops`, `transcendentals` and `bytes accessed` (every kernel's operands and results: the
  traffic between kernels), divided by the batch.
- **Rate.** The scanned chunk program of `jaxad.simulate` (`--steps` steps, the batch cut into
  one slice per device, all dispatched before waiting, as `simulate` does), best of
  `--repeats`, without the host loop and reducers' transfer.
- **Peaks.** Flops: a float32 matmul (`--matmul` square) on every device at once; memory
  bandwidth: an axpy y ← a·x + y over float32 arrays of `--array` elements on every device at
  once (12 bytes per element). A second bandwidth, in cache: 200 axpys in one compiled loop
  over arrays sized so that a pass moves one step's bytes of a device's cells. All best of
  `--repeats`,
  interleaved with the step, so that all see the same machine load; compare the fractions,
  measured in one run, not absolute rates.
- **Kernels.** The compiled step's kernel call sites (fusions, copies, custom calls, sorts,
  dots, reductions), and the step's time per kernel: where that is a microsecond or two, the
  step pays for launches, not for its arithmetic or its bytes.
- **Elementwise probe.** `step_roofline.roofline`, the fused bond-slot-like update, at the same
  batch and slots: a second reference.

Per capacity (bond slots, one selectin species at 100 /µm², sized as `jaxad.simulate` sizes it,
then set to the capacity), it prints the step's achieved flop rate and bandwidth as fractions of
the peaks, its arithmetic intensity (flops per byte) against the machine's ridge point (peak
flops / peak bandwidth), and the limiting roof (bandwidth below the ridge, flops above).

    python benchmarks/roofline.py [--capacities 16,64,256] [--batch 256] [--steps 1000]
        [--repeats 3] [--matmul 2048] [--array 33554432] [--tiny]

`--tiny`: batch 16, 20 steps, capacity 16, probes of 256² and 2^18 (seconds; the test's check
of the fields, not a measurement).
"""

import argparse
import dataclasses
import json
import os
import platform
import re
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from step_roofline import roofline as elementwise_probe  # noqa: E402

from jaxad import simulate as simulate_module  # noqa: E402
from jaxad import step as step_module  # noqa: E402
from jaxad.scene import parse_scene  # noqa: E402

SCENE = """
[scene]
duration_s = {duration}
dt_s = 1e-7
capacity = {capacity}
chunk_steps = {steps}
[species.selectin]
wall_density_per_um2 = 100.0
"""


def _best(timed, repeats):
    return min(timed() for _ in range(repeats))


def matmul_probe(size):
    """A timer of one float32 `size`² matmul per device, all at once: returns flops per s."""
    devices = jax.devices()
    product = jax.jit(lambda a, b: a @ b)
    operands = [jax.device_put((jnp.ones((size, size), jnp.float32),
                                jnp.full((size, size), 0.5, jnp.float32)), d) for d in devices]
    jax.block_until_ready([product(*o) for o in operands])

    def timed():
        started = time.perf_counter()
        jax.block_until_ready([product(*o) for o in operands])
        return 2.0 * size**3 * len(devices) / (time.perf_counter() - started)
    return timed


def bandwidth_probe(elements):
    """A timer of y ← a·x + y over float32 arrays of `elements` per device, all at once:
    returns bytes per s (12 per element: read x and y, write y)."""
    devices = jax.devices()
    axpy = jax.jit(lambda x, y: 1.0001 * x + y, donate_argnums=1)
    arrays = [jax.device_put((jnp.ones(elements, jnp.float32), jnp.zeros(elements, jnp.float32)),
                             d) for d in devices]
    arrays = [(x, axpy(x, y)) for x, y in arrays]
    jax.block_until_ready(arrays)

    def timed():
        nonlocal arrays
        started = time.perf_counter()
        arrays = [(x, axpy(x, y)) for x, y in arrays]
        jax.block_until_ready(arrays)
        return 12.0 * elements * len(devices) / (time.perf_counter() - started)
    return timed


def cached_bandwidth_probe(elements, repeats=200):
    """A timer of `repeats` axpys y ← a·x + y inside one compiled loop, over float32 arrays of
    `elements` per device (sized so that one pass moves the bytes of one step of a device's
    cells, which stay in cache), on every device at once: returns bytes per s."""
    devices = jax.devices()

    def loop(x, y):
        return jax.lax.fori_loop(0, repeats, lambda _, y: 1.0001 * x + y, y)

    run = jax.jit(loop)
    arrays = [jax.device_put((jnp.ones(elements, jnp.float32), jnp.zeros(elements, jnp.float32)),
                             d) for d in devices]
    jax.block_until_ready([run(*a) for a in arrays])

    def timed():
        started = time.perf_counter()
        jax.block_until_ready([run(*a) for a in arrays])
        return 12.0 * elements * repeats * len(devices) / (time.perf_counter() - started)
    return timed


KERNEL = re.compile(r"^\s*(?:ROOT )?%[\w.\-]+ = \S+?(?:\{[^}]*\})? (fusion|copy|custom-call)\(",
                    re.MULTILINE)
"""A kernel call site in compiled HLO: a fusion, a copy or a custom call (as
`step_profile.py` attributes the traced kernels)."""


def step_program(capacity, batch, steps):
    """(static, batched arguments) of the selectin scene at `capacity` slots."""
    scene = parse_scene(SCENE.format(duration=steps * 1e-7, steps=steps, capacity=capacity))
    parameters = simulate_module.as_batch(scene, scene.parameters(), batch)
    static = dataclasses.replace(simulate_module.sized_static(scene, parameters),
                                 capacity=capacity, species_capacities=())
    state = simulate_module.initial_state_batched(static, parameters)
    velocity = simulate_module.hydrodynamic_velocity_batched(parameters)
    return static, state, parameters, np.arange(batch, dtype=np.uint32), velocity


def step_counts(static, state, parameters, seeds, velocity):
    """Flops, transcendentals and bytes accessed per cell-step (XLA's cost analysis of one
    vmapped step, events drawn first as a chunk draws them)."""
    step = step_module.make_step(static)
    drawn = jax.vmap(simulate_module.draw_events, in_axes=(None, 0, 0))(static, state, seeds)
    program = jax.jit(jax.vmap(step)).lower(drawn, parameters, velocity).compile()
    cost = program.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    batch = len(seeds)
    return {"flops": cost["flops"] / batch,
            "transcendentals": cost.get("transcendentals", 0.0) / batch,
            "bytes": cost["bytes accessed"] / batch,
            "kernels": len(KERNEL.findall(program.as_text()))}


def step_timer(static, steps, state, parameters, seeds, velocity):
    """A timer of the scanned chunk over the batch, one slice per device, all dispatched before
    waiting: returns cell-steps per s."""
    devices = jax.devices()
    parts = len(devices) if len(seeds) % len(devices) == 0 else 1
    slices = [jax.device_put(jax.tree_util.tree_map(
        lambda leaf, k=k: np.asarray(leaf)[k::parts], (state, parameters, seeds, velocity)),
        devices[k]) for k in range(parts)]
    run = lambda: [simulate_module.advance_chunk_batched(static, steps, *s)  # noqa: E731
                   for s in slices]
    jax.block_until_ready(run())

    def timed():
        started = time.perf_counter()
        jax.block_until_ready(run())
        return len(seeds) * steps / (time.perf_counter() - started)
    return timed


def measure(capacity, arguments, peaks):
    """One capacity's row: counts, rate, and fractions of the peaks (`peaks`: the probes'
    timers, run interleaved with the step)."""
    static, *batch = step_program(capacity, arguments.batch, arguments.steps)
    counts = step_counts(static, *batch)
    per_device = max(1, arguments.batch // len(jax.devices()))
    timers = {"step": step_timer(static, arguments.steps, *batch),
              "elementwise": elementwise_probe(arguments.batch, capacity, arguments.steps),
              "cached_bandwidth": cached_bandwidth_probe(
                  max(1024, int(counts["bytes"] * per_device / 12))),
              **peaks}
    best = {name: 0.0 for name in timers}
    for _ in range(arguments.repeats):
        for name, timed in timers.items():
            best[name] = max(best[name], timed())
    rate = best["step"]
    flop_rate, byte_rate = counts["flops"] * rate, counts["bytes"] * rate
    intensity = counts["flops"] / counts["bytes"]
    ridge = best["flops"] / best["bandwidth"]
    return {
        "capacity": capacity, "batch": arguments.batch, "steps": arguments.steps,
        "max_formations_per_step": static.max_formations_per_step,
        "flops_per_cell_step": counts["flops"],
        "transcendentals_per_cell_step": counts["transcendentals"],
        "bytes_per_cell_step": counts["bytes"],
        "arithmetic_intensity_flops_per_byte": intensity,
        "cell_steps_per_s": rate,
        "achieved_flops_per_s": flop_rate, "achieved_bytes_per_s": byte_rate,
        "peak_flops_per_s": best["flops"], "peak_bytes_per_s": best["bandwidth"],
        "ridge_flops_per_byte": ridge,
        "fraction_of_peak_flops": flop_rate / best["flops"],
        "fraction_of_peak_bandwidth": byte_rate / best["bandwidth"],
        "roof": "bandwidth" if intensity < ridge else "flops",
        "fraction_of_roof": rate / (min(best["flops"], intensity * best["bandwidth"])
                                    / counts["flops"]),
        "cached_bytes_per_s": best["cached_bandwidth"],
        "fraction_of_cached_bandwidth": byte_rate / best["cached_bandwidth"],
        "kernels_per_step": counts["kernels"],
        "microseconds_per_kernel": 1e6 * arguments.batch / rate / counts["kernels"],
        "elementwise_probe_cell_steps_per_s": best["elementwise"],
        "fraction_of_elementwise_probe": rate / best["elementwise"],
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--capacities", default="16,64,256")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--matmul", type=int, default=2048)
    parser.add_argument("--array", type=int, default=1 << 25)
    parser.add_argument("--tiny", action="store_true", help="seconds: a check of the fields")
    arguments = parser.parse_args(argv)
    if arguments.tiny:
        arguments.capacities, arguments.batch, arguments.steps = "16", 16, 20
        arguments.matmul, arguments.array, arguments.repeats = 256, 1 << 18, 2
    peaks = {"flops": matmul_probe(arguments.matmul),
             "bandwidth": bandwidth_probe(arguments.array)}
    rows = [measure(int(c), arguments, peaks) for c in arguments.capacities.split(",")]
    print(json.dumps({
        "rows": rows,
        "probes": {"matmul_size": arguments.matmul, "axpy_elements": arguments.array},
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                    "devices": [str(d) for d in jax.devices()], "jax": jax.__version__},
    }, indent=1))


if __name__ == "__main__":
    main()
