"""Peak memory and wall time of a differentiable run, forward and gradient (prints JSON).

    python benchmarks/gradient_memory.py [--quick] [--batch 16] [--steps N ...] [--modes ...]

Cases: batch 16 cells over 1e5 and 1e6 steps (--quick: 1e4 and 1e5) of the two-receptor scene
with smoothed kinetics (`jaxad.differentiable`, checkpointed segments), d(V/V_H)/dk_f0 of the
selectin in reverse mode ("gradient": the checkpointed backward sweep, what `jax.grad` does) and
in forward mode ("forward_mode_gradient": `jax.jacfwd`, what `jaxad.fit` uses for up to
`FORWARD_MODE_MAX_PARAMETERS` parameters). Each (case, mode) runs
in its own subprocess, so that the peak resident memory (`resource.getrusage` maxrss, which
on CPU includes JAX's buffers) belongs to that run alone; JAX's own `memory_stats()` is used
where the device reports it (GPU). Times exclude compilation (compiled ahead of time, then one
call is timed; `compile_s` is the compilation). On a shared machine the load changes between
processes, so each gradient process also times the forward right after its gradient
(`forward_wall_s_same_process`, and the `*_same_process` ratios). Targets (issue 7): gradient
≤ 5× forward time, peak < 4 GiB.
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time

MODES = ("forward", "gradient", "forward_mode_gradient")


def differentiable_case(steps, batch):
    """The benchmark's function: selectin k_f0 (1/s) → mean V/V_H of `batch` cells (seeds
    0, 1, …) over `steps` steps of the two-receptor scene with smoothed kinetics; and its
    `jaxad.differentiable` run plan."""
    import jax.numpy as jnp

    from jaxad import differentiable
    from jaxad.scene import example_scene_path, load_scene

    scene = load_scene(example_scene_path("two_receptor"))
    scene = scene.replace(duration_s=steps * scene.static.dt_s)
    run_plan = differentiable.plan(scene)
    base = scene.parameters()
    seeds = list(range(batch))

    def velocity(kf0):
        parameters = differentiable_parameters(base, kf0)
        return jnp.mean(differentiable.run_cells(run_plan, parameters, seeds).velocity_ratio)

    return velocity, run_plan


def _case(steps, batch, mode):
    import jax
    import jax.numpy as jnp

    velocity, run_plan = differentiable_case(steps, batch)
    transforms = {"forward": lambda f: f, "gradient": jax.grad,
                  "forward_mode_gradient": jax.jacfwd}
    kf0 = jnp.float32(84.0)
    compile_s, wall, value = _timed(jax.jit(transforms[mode](velocity)), kf0)
    stats = jax.devices()[0].memory_stats() or {}
    result = {
        "steps": steps, "batch": batch, "mode": mode, "wall_s": wall,
        "compile_s": compile_s, "value": float(value),
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "device_peak_mib": stats.get("peak_bytes_in_use", 0) / 2**20 or None,
        "segment_steps": run_plan.segment_steps, "capacity": run_plan.static.capacity,
        "load_average_1min": os.getloadavg()[0],
    }
    if mode != "forward":  # the machine is shared: the forward again, minutes apart at most
        result["forward_wall_s_same_process"] = _timed(jax.jit(velocity), kf0)[1]
    return result


def _timed(function, kf0):
    """(compilation's seconds, ahead of time; one call's seconds; its value). Compiling ahead
    of time (`lower(...).compile()`) times the run once instead of twice, which halves the
    1e6-step cases."""
    import jax

    start = time.perf_counter()
    compiled = function.lower(kf0).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    value = jax.block_until_ready(compiled(kf0 * 1.01))
    return compile_s, time.perf_counter() - start, value


def differentiable_parameters(base, kf0):
    import equinox as eqx

    return eqx.tree_at(lambda p: p.species["selectin"].unstressed_on_rate_per_s, base, kf0)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1e4 and 1e5 steps")
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--steps", type=int, nargs="+", help="run these lengths instead")
    parser.add_argument("--modes", nargs="+", choices=MODES, default=MODES,
                        help="which to run ('forward' always runs: the ratios need it)")
    parser.add_argument("--case", nargs=2, help=argparse.SUPPRESS)
    arguments = parser.parse_args()
    if arguments.case:
        print(json.dumps(_case(int(arguments.case[0]), arguments.batch, arguments.case[1])))
        return
    cases = []
    lengths = (10_000, 100_000) if arguments.quick else (100_000, 1_000_000)
    for steps in arguments.steps or lengths:
        pair = {}
        modes = ["forward", *(m for m in arguments.modes if m != "forward")]
        for mode in modes:
            output = subprocess.run(
                [sys.executable, __file__, "--batch", str(arguments.batch),
                 "--case", str(steps), mode],
                capture_output=True, text=True, check=True).stdout
            pair[mode] = json.loads(output.strip().splitlines()[-1])
            print(json.dumps(pair[mode]), file=sys.stderr)
        cases.append({
            "steps": steps, "batch": arguments.batch, **pair,
            **{f"{mode}_over_forward_time": pair[mode]["wall_s"] / pair["forward"]["wall_s"]
               for mode in modes[1:]},
            **{f"{mode}_over_forward_time_same_process":
               pair[mode]["wall_s"] / pair[mode]["forward_wall_s_same_process"]
               for mode in modes[1:]},
            "peak_rss_gib": {mode: pair[mode]["peak_rss_mib"] / 1024 for mode in modes},
        })
    print(json.dumps({"cases": cases}, indent=1))


if __name__ == "__main__":
    main()
