"""Where a differentiable run's time goes: XLA kernels per step, forward against gradient (JSON).

The case of `benchmarks/gradient_memory.py` (the shipped two-receptor scene with smoothed
kinetics, checkpointed segments, batch 16, d(V/V_H)/dk_f0 of the selectin), compiled for the
forward run and for the gradient in reverse mode (`jax.grad`) and forward mode (`jax.jacfwd`),
each run once under `jax.profiler` and attributed to the step's phases as
`benchmarks/step_profile.py` does (`kernel_profile`). Prints per mode the kernels per step,
the traced microseconds per step, the phases and the largest kernels, and the ratios of the
gradients' kernels and traced time to the forward's. Keep `--steps` small: the profiler drops
events beyond about a million kernels, so long runs are undercounted.

One device (one core), so that kernels do not overlap in the trace.

    JAXAD_CPU_DEVICES=1 python benchmarks/gradient_profile.py [--steps 200] [--batch 16]
        [--top 15]

Findings are in docs/results/gradients.md.
"""

import argparse
import json
import os
import sys

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(__file__))

from gradient_memory import differentiable_case  # noqa: E402
from step_profile import kernel_profile  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--top", type=int, default=15, help="largest kernels to list per mode")
    arguments = parser.parse_args(argv)
    velocity, run_plan = differentiable_case(arguments.steps, arguments.batch)
    kf0 = jnp.float32(84.0)
    modes = {"forward": velocity, "gradient": jax.grad(velocity),
             "forward_mode_gradient": jax.jacfwd(velocity)}
    profiles = {
        mode: kernel_profile(jax.jit(function).lower(kf0).compile(), (kf0,), arguments.steps,
                             arguments.top)
        for mode, function in modes.items()}
    forward = profiles["forward"]
    print(json.dumps({
        "steps": arguments.steps, "batch": arguments.batch,
        "capacity": run_plan.static.capacity, "segment_steps": run_plan.segment_steps,
        "ratios_to_forward": {
            mode: {"kernels": round(profile["kernels_per_step"] / forward["kernels_per_step"], 2),
                   "traced_time": round(profile["traced_microseconds_per_step"]
                                        / forward["traced_microseconds_per_step"], 2)}
            for mode, profile in profiles.items() if mode != "forward"},
        "modes": profiles, "jax": jax.__version__, "devices": len(jax.devices()),
    }, indent=1))


if __name__ == "__main__":
    main()
