"""How one cell's pathwise tangent grows along a differentiable run (prints JSON).

Forward mode (one tangent, d/dk_f0 of the selectin's unstressed on rate) through one cell of
the two-receptor scene under smoothed kinetics (T = 0.1), the same step and sizes as
`jaxad.differentiable.run_cells`, recording every `--record-every` steps the cell's travelled
distance (µm), its tangent (µm per 1/s) and its bonds per species. docs/results/gradients.md
("Found at 1e6 steps") reads the growth of the tangent from it.

    python benchmarks/gradient_tangent_growth.py --seed 7 --steps 1000000
"""

import argparse
import json
import time


def tangent_growth(seed, steps, record_every, kf0=84.0):
    """dict of per-record lists (distance_um, tangent_um_per_unit_kf0, bonds per species) and
    the run's V/V_H and its tangent (per 1/s)."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from gradient_memory import differentiable_parameters

    from jaxad import differentiable
    from jaxad.scene import example_scene_path, load_scene

    scene = load_scene(example_scene_path("two_receptor"))
    scene = scene.replace(duration_s=steps * scene.static.dt_s)
    run_plan = differentiable.plan(scene)
    static = run_plan.static
    base = scene.parameters()

    def records(on_rate):
        parameters = differentiable_parameters(base, on_rate)
        state, one_step = differentiable.cell_start(
            run_plan, differentiable.kinetics_rule(run_plan, differentiable.DEFAULT_TEMPERATURE),
            parameters, jnp.uint32(seed))

        def record(carry, _):
            carry = jax.lax.scan(lambda c, _: (one_step(c), None), carry, None,
                                 length=record_every)[0]
            bonds = tuple(jnp.sum(carry.bonds[name].active) for name in static.species_names)
            return carry, (carry.distance_um - carry.distance_compensation, bonds)

        _, (distance, bonds) = jax.lax.scan(record, state, None, length=steps // record_every)
        return distance / parameters.hydrodynamic_velocity_um_per_s(), (distance, bonds)

    on_rate = jnp.float32(kf0)
    run = jax.jit(lambda x: jax.jvp(records, (x,), (jnp.ones_like(x),), has_aux=True))
    (ratio, tangent_ratio, (distance, bonds)) = run(on_rate)
    jax.block_until_ready(distance)
    # the tangent of the distance is that of the ratio times V_H (V_H does not depend on k_f0)
    hydrodynamic_velocity = float(differentiable_parameters(base, on_rate)
                                  .hydrodynamic_velocity_um_per_s())
    duration = steps // record_every * record_every * static.dt_s
    tangent = np.asarray(tangent_ratio) * hydrodynamic_velocity
    return {
        "seed": seed, "steps": steps, "record_every_steps": record_every, "kf0_per_s": kf0,
        "distance_um": np.asarray(distance).tolist(),
        "tangent_um_per_unit_kf0": tangent.tolist(),
        "bonds": {name: np.asarray(count).tolist()
                  for name, count in zip(static.species_names, bonds, strict=True)},
        "velocity_ratio": float(np.asarray(ratio)[-1]) / duration,
        "velocity_ratio_tangent_per_unit_kf0": float(np.asarray(tangent_ratio)[-1]) / duration,
        "largest_abs_tangent_per_tenth": [
            float(np.max(np.abs(part))) for part in np.array_split(tangent, 10) if part.size],
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--record-every", type=int, default=1000, help="steps between records")
    arguments = parser.parse_args()
    if arguments.steps < arguments.record_every or arguments.record_every < 1:
        parser.error("--steps must be at least --record-every, and --record-every at least 1")
    start = time.perf_counter()
    result = tangent_growth(arguments.seed, arguments.steps, arguments.record_every)
    result["wall_s"] = time.perf_counter() - start
    print(json.dumps(result))


if __name__ == "__main__":
    main()
