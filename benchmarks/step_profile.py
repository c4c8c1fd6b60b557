"""Where a step's time goes: XLA kernels per step, attributed to the step's phases (JSON).

Compiles one chunk of the step (`jaxad.simulate`'s vmapped, scanned program) for a scene,
runs it once under `jax.profiler` (a Perfetto trace, which on CPU records every XLA kernel,
"thunk", with its duration), and maps each kernel to the step phase of its root operation
through the compiled program's metadata. Prints one JSON object:

- `kernels_per_step`, `traced_microseconds_per_step`: kernel launches and their summed
  durations per step (the trace adds a little time per kernel, so the sum exceeds an
  untraced step; compare shares, not absolute times);
- `by_phase`: per phase of the step (`jaxad.step`'s `_mechanics`, `_move`, `_break_bonds`,
  the reducers, and `jaxad.formation_phase`'s `_formation_rate`, `_formation_events`,
  `form_bonds`; each runs under a `jax.named_scope`, `jaxad.numerics.named_phase`), its
  kernels per step and share of the traced time, largest first;
- `top_kernels`: the `--top` largest kernels, with their output shape and phase.

One device (one core), so that kernels do not overlap in the trace.

    JAXAD_CPU_DEVICES=1 python benchmarks/step_profile.py [--batch 128] [--steps 200]
        [--density 100] [--capacity 64] [--top 15] [--icam 0] [--integrin-on-rate 100]

Findings that shaped the step are in docs/results/performance.md.
"""

import argparse
import collections
import glob
import gzip
import json
import re
import tempfile

import jax
import numpy as np

from jaxad import simulate as simulate_module
from jaxad.scene import parse_scene

SCENE = """
[scene]
duration_s = {duration}
dt_s = {dt}
capacity = {capacity}
chunk_steps = {steps}
[species.selectin]
wall_density_per_um2 = {density}
"""

INTEGRIN = """
[species.integrin]
wall_density_per_um2 = {density}
kr0_per_s = 0.1
kf0_per_s = {on_rate}
"""
"""Appended with `--icam DENSITY`: a dense two-receptor cell like E2's firm ones (k_r0 and
k_f0,int as in E2's middle family)."""


DT_S = 1e-5
"""The profile's time step (s); with the on rate it sets the formations per step."""


PHASES = ("mechanics", "move", "break_bonds", "formation_rate", "formation_events",
          "form_bonds", "species_reducers", "motion_reducers", "state_is_finite")
"""The step's phases (`jaxad.step`'s and `jaxad.formation_phase`'s functions under
`jax.named_scope`), innermost first."""


def _phase_of_kernels(hlo_text):
    """Kernel name → (the step phase of its root operation, output shape) from compiled HLO."""
    phases = {}
    for line in hlo_text.splitlines():
        match = re.match(r"\s*(?:ROOT )?%([\w.\-]+) = (\S+?)(?:\{[^}]*\})? "
                         r"(fusion|copy|custom-call)", line)
        if not match:
            continue
        name = re.search(r'op_name="([^"]*)"', line)
        scopes = name.group(1).split("/") if name else []
        phase = next((part for part in reversed(scopes) if part in PHASES),
                     "step (other)" if "while" in scopes else "outside the step")
        phases[match.group(1)] = (phase, match.group(2))
    return phases


def kernel_profile(compiled, arguments, steps, top=15):
    """Run `compiled(*arguments)` once untraced, then once under `jax.profiler`, and attribute
    its kernels to the step's phases (module docstring). Kernels that ran fewer than `steps`
    times (set-up, once per chunk) are left out. Returns `kernels_per_step`,
    `traced_microseconds_per_step`, `by_phase` and the `top` largest `top_kernels`."""
    sources = _phase_of_kernels(compiled.as_text())
    jax.block_until_ready(compiled(*arguments))
    with tempfile.TemporaryDirectory() as trace_dir:
        jax.profiler.start_trace(trace_dir, create_perfetto_trace=True)
        jax.block_until_ready(compiled(*arguments))
        jax.profiler.stop_trace()
        trace_file = sorted(glob.glob(f"{trace_dir}/**/*.json.gz", recursive=True))[-1]
        with gzip.open(trace_file) as handle:
            events = json.load(handle)["traceEvents"]
    durations, counts = collections.Counter(), collections.Counter()
    for event in events:
        name = event.get("name", "")
        if event.get("ph") == "X" and name in sources:
            durations[name] += event.get("dur", 0.0)
            counts[name] += 1
    in_step = {name for name, count in counts.items() if count >= steps}
    total = sum(durations[name] for name in in_step)
    by_phase = collections.defaultdict(lambda: [0.0, 0.0])
    for name in in_step:
        by_phase[sources[name][0]][0] += counts[name] / steps
        by_phase[sources[name][0]][1] += durations[name]
    return {
        "kernels_per_step": sum(counts[name] for name in in_step) / steps,
        "traced_microseconds_per_step": total / steps,
        "by_phase": [
            {"phase": phase, "kernels_per_step": round(kernels, 2),
             "share": round(time / total, 4)}
            for phase, (kernels, time) in sorted(by_phase.items(), key=lambda x: -x[1][1])],
        "top_kernels": [
            {"kernel": name, "shape": sources[name][1], "phase": sources[name][0],
             "microseconds_per_step": round(durations[name] / steps, 2)}
            for name in sorted(in_step, key=lambda n: -durations[n])[:top]],
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--density", type=float, default=100.0,
                        help="selectin wall density (1/µm²)")
    parser.add_argument("--capacity", type=int, default=64)
    parser.add_argument("--top", type=int, default=15, help="largest kernels to list")
    parser.add_argument("--icam", type=float, default=0.0,
                        help="ICAM-1 wall density (1/µm²); above 0 adds the integrin species")
    parser.add_argument("--integrin-on-rate", type=float, default=100.0,
                        help="k_f0 of the integrin (1/s), with --icam")
    arguments = parser.parse_args(argv)
    text = SCENE.format(duration=arguments.steps * DT_S, dt=DT_S, steps=arguments.steps,
                        capacity=arguments.capacity, density=arguments.density)
    if arguments.icam > 0:
        text += INTEGRIN.format(density=arguments.icam, on_rate=arguments.integrin_on_rate)
    scene = parse_scene(text)
    batch = arguments.batch
    parameters = simulate_module.as_batch(scene, scene.parameters(), batch)
    static = simulate_module.sized_static(scene, parameters)
    seeds = np.arange(batch, dtype=np.uint32)
    state = simulate_module.initial_state_batched(static, parameters)
    velocity = simulate_module.hydrodynamic_velocity_batched(parameters)
    compiled = simulate_module.advance_chunk_batched.lower(
        static, arguments.steps, state, parameters, seeds, velocity).compile()
    profile = kernel_profile(compiled, (state, parameters, seeds, velocity), arguments.steps,
                             arguments.top)
    print(json.dumps({
        "batch": batch, "capacity": static.capacity, "steps": arguments.steps,
        "max_formations_per_step": static.max_formations_per_step, **profile,
        "jax": jax.__version__, "devices": len(jax.devices()),
    }, indent=1))


if __name__ == "__main__":
    main()
