"""Bias and variance of the gradient estimators against CRN central differences (issue 35, item 2).

Problem: the parameter recovery's (experiments/parameter_recovery.py): two conditions at
G = 100 1/s (ICAM-1 0 and 2 /µm²), exact-model targets at the truth (selectin density 10 /µm²,
integrin k_f0 30 1/s) over `--target-seeds` seeds from 1000. The quantity is the gradient of the
loss in (ln density, ln k_f0), at two points: the truth (where the exact loss's gradient is
about 0, so whatever an estimator finds there is its bias at the fit's end) and the recovery's
start (25 /µm², 300 1/s). The loss here weighs each row by its sem alone (no simulated-sem
term), so that it is one fixed function of the mean velocities whatever the seeds.

- Reference: CRN central differences of the exact model over all `--replicates` × `--seeds`
  seeds pooled.
- Each estimator: `--replicates` replicates on disjoint blocks of `--seeds` seeds; bias = mean
  over replicates − reference (± its standard error), s.d. = the replicates' spread, and the
  wall time of one gradient (the median over replicates, compiled beforehand).
- Per seed: each condition's dV/d ln θ from the exact model (CRN differences) and from the
  smoothed one (pathwise), with their correlation over the pooled seeds.
- Equal wall time: the s.d. scaled to the time of a central-differences gradient,
  s.d. × √(t / t_differences) (the variance of a seed mean falls as 1/seeds, and the time grows
  with them), and the RMSE at that time, √(bias² + s.d.²). Bias does not shrink with seeds.

Writes `estimator_comparison.json` under `--out` and prints the table (Markdown).

    python experiments/estimator_comparison.py [--duration 0.2 --seeds 4 --replicates 4
        --target-seeds 8] [--estimators differences spsa pathwise annealed straight-through
        control-variate] [--out jaxad-output/estimator_comparison]
    python experiments/estimator_comparison.py --full     # 2 s, 16 seeds, 8 replicates, 32
"""

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxad import estimators, fit
from jaxad.fitproblem import Statistics

sys.path.insert(0, str(Path(__file__).parent))
import parameter_recovery as recovery  # noqa: E402

POINTS = {"truth": recovery.TRUTH, "start": recovery.CASES["two"]}
FULL = dict(duration=2.0, seeds=16, replicates=8, target_seeds=32)
REPLICATE_SEED_OFFSET = 0


class FixedWeights(fit.Problem):
    """The fit's problem with each row weighed by its sem alone (module docstring)."""

    def residuals(self, simulated, noise=None):
        zero = Statistics(*(jnp.zeros(len(self.cases)) for _ in range(4)))
        return super().residuals(simulated, zero)


def problem_for(estimator, settings, measured):
    """The comparison's problem for `estimator` (parameters at `POINTS`' names)."""
    names = list(recovery.TRUTH)
    parameters = tuple(fit.FitParameter(name, recovery.TRUTH[name], *recovery.BOX[name])
                       for name in names)
    data = fit.FitData(recovery.document(recovery.TRUTH), measured, "<exact-model targets>")
    return FixedWeights(data, parameters, dataclasses.replace(settings, estimator=estimator))


def gradients(problem, points, seed_blocks, temperature):
    """{point: (replicates, P) gradients} and the median wall time (s) of one gradient."""
    function = estimators.gradient_function(problem)
    key = jax.random.key(0)
    log = {name: jnp.log(jnp.array([values[n] for n in recovery.TRUTH], jnp.float32))
           for name, values in points.items()}
    first = next(iter(log.values()))
    jax.block_until_ready(function(first, key, temperature, seed_blocks[0]))  # compile
    out, times = {}, []
    for name, values in log.items():
        rows = []
        for number, seeds in enumerate(seed_blocks):
            started = time.perf_counter()
            _, gradient, overflowed = function(values, jax.random.fold_in(key, number),
                                               temperature, seeds)
            gradient = np.asarray(jax.block_until_ready(gradient))
            times.append(time.perf_counter() - started)
            if bool(overflowed):
                raise fit.FitError(f"an estimator's run overflowed at {name}; plan more room")
            rows.append(gradient)
        out[name] = np.array(rows)
    return out, statistics.median(times)


def per_seed_sensitivities(problem, points, seeds, temperature):
    """Per point, condition and parameter: the per-seed dV/d ln θ (µm/s) of the exact model (CRN
    central differences) and of the smoothed model (pathwise), their means, s.d. and
    correlation over `seeds`: how well the smoothed model's sensitivities track the exact
    ones, seed by seed (what the straight-through estimator and the control variate need)."""
    step = problem.settings.perturbation
    smooth = jax.jit(jax.jacfwd(lambda v: problem.cells(v, "smoothed", temperature, seeds)[0]))
    out = {}
    for point, values in points.items():
        log = jnp.log(jnp.array([values[n] for n in recovery.TRUTH], jnp.float32))
        offsets = step * jnp.eye(len(log), dtype=jnp.float32)
        velocity = problem.compiled_cells("exact", 2 * len(log), seeds)(
            jnp.concatenate([log + offsets, log - offsets]), temperature)[0]
        exact = np.asarray((velocity[:len(log)] - velocity[len(log):]) / (2 * step))  # P, C, S
        smoothed = np.moveaxis(np.asarray(smooth(log)), -1, 0)
        out[point] = {
            label: {name: {"exact_mean": float(e.mean()), "exact_sd": float(e.std(ddof=1)),
                           "smoothed_mean": float(m.mean()), "smoothed_sd": float(m.std(ddof=1)),
                           "correlation": float(np.corrcoef(e, m)[0, 1])
                           if e.std() > 0 and m.std() > 0 else None}
                    for name, e, m in zip(recovery.TRUTH, exact[:, c], smoothed[:, c],
                                          strict=True)}
            for c, (label, _) in enumerate(recovery.CONDITIONS)}
    return out


def table(result):
    """The Markdown table of `result` (one row per estimator and point)."""
    names = [name.split(".")[-2] + " " + name.split(".")[-1].split("_")[0]
             for name in recovery.TRUTH]
    lines = [f"| estimator | point | bias ∂L/∂ln {names[0]} | bias ∂L/∂ln {names[1]} | s.d. | "
             "time (s) | s.d. at equal time | RMSE at equal time |",
             "|---|---|---|---|---|---|---|---|"]
    for row in result["rows"]:
        bias, error = row["bias"], row["bias_se"]
        lines.append(
            f"| {row['estimator']} | {row['point']} | {bias[0]:+.3g} ± {error[0]:.2g} | "
            f"{bias[1]:+.3g} ± {error[1]:.2g} | {', '.join(f'{s:.2g}' for s in row['sd'])} | "
            f"{row['time_s']:.2f} | {', '.join(f'{s:.2g}' for s in row['sd_equal_time'])} | "
            f"{', '.join(f'{s:.2g}' for s in row['rmse_equal_time'])} |")
    reference = ", ".join(f"{point}: ({g[0]:+.3g}, {g[1]:+.3g})"
                          for point, g in result["reference"].items())
    lines += ["", f"Reference (CRN differences, pooled seeds): {reference}", "",
              "| point | condition | parameter | dV/d ln θ exact (mean ± s.d.) | smoothed | "
              "correlation per seed |", "|---|---|---|---|---|---|"]
    for point, conditions in result["per_seed_sensitivities"].items():
        for condition, entries in conditions.items():
            for name, e in entries.items():
                correlation = "—" if e["correlation"] is None else f"{e['correlation']:.2f}"
                lines.append(f"| {point} | {condition} | {name.removeprefix('species.')} | "
                             f"{e['exact_mean']:+.3g} ± {e['exact_sd']:.2g} | "
                             f"{e['smoothed_mean']:+.3g} ± {e['smoothed_sd']:.2g} | "
                             f"{correlation} |")
    return "\n".join(lines)


def run(arguments):
    settings = fit.Settings(duration_s=arguments.duration, seeds=tuple(range(arguments.seeds)),
                            bootstrap=0)
    measured = recovery.targets(settings, range(recovery.TARGET_SEED_OFFSET,
                                                recovery.TARGET_SEED_OFFSET
                                                + arguments.target_seeds))
    blocks = [np.arange(REPLICATE_SEED_OFFSET + r * arguments.seeds,
                        REPLICATE_SEED_OFFSET + (r + 1) * arguments.seeds, dtype=np.uint32)
              for r in range(arguments.replicates)]
    pooled = [np.concatenate(blocks)]
    temperature = jnp.float32(settings.temperature)
    started = time.perf_counter()
    reference, _ = gradients(problem_for("differences", settings, measured), POINTS, pooled,
                             temperature)
    reference = {point: values[0] for point, values in reference.items()}
    sensitivities = per_seed_sensitivities(problem_for("differences", settings, measured),
                                           POINTS, pooled[0], temperature)
    measured_times, rows = {}, []
    for estimator in arguments.estimators:
        problem = problem_for(estimator, settings, measured)
        # "annealed" is "pathwise" at the temperature it ends at
        at = jnp.float32(settings.final_temperature if estimator == "annealed"
                         else settings.temperature)
        values, measured_times[estimator] = gradients(problem, POINTS, blocks, at)
        for point, replicates in values.items():
            bias = replicates.mean(0) - reference[point]
            sd = replicates.std(0, ddof=1) if len(replicates) > 1 else np.zeros(2)
            rows.append({"estimator": estimator, "point": point, "gradients": replicates.tolist(),
                         "bias": bias.tolist(), "bias_se": (sd / np.sqrt(len(replicates))).tolist(),
                         "sd": sd.tolist(), "time_s": measured_times[estimator]})
        print(f"[estimator comparison] {estimator}: {measured_times[estimator]:.2f} s per "
              f"gradient ({time.perf_counter() - started:.0f} s)", file=sys.stderr, flush=True)
    baseline = measured_times.get("differences", min(measured_times.values()))
    for row in rows:
        scale = np.sqrt(row["time_s"] / baseline)
        row["sd_equal_time"] = (np.asarray(row["sd"]) * scale).tolist()
        row["rmse_equal_time"] = np.hypot(row["bias"], row["sd_equal_time"]).tolist()
    return {"duration_s": arguments.duration, "seeds": arguments.seeds,
            "replicates": arguments.replicates, "target_seeds": arguments.target_seeds,
            "temperature": settings.temperature, "final_temperature": settings.final_temperature,
            "perturbation": settings.perturbation,
            "control_seeds": estimators.control_seed_count(settings),
            "parameters": list(recovery.TRUTH), "points": POINTS,
            "targets": [{"label": m.label, "mean_um_per_s": m.velocity_um_per_s,
                         "sem_um_per_s": m.velocity_sem_um_per_s} for m in measured],
            "reference": {point: g.tolist() for point, g in reference.items()},
            "time_per_gradient_s": measured_times, "rows": rows,
            "per_seed_sensitivities": sensitivities,
            "wall_s": time.perf_counter() - started}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=0.2, help="simulated s per run")
    parser.add_argument("--seeds", type=int, default=4, help="seeds per replicate")
    parser.add_argument("--replicates", type=int, default=4)
    parser.add_argument("--target-seeds", type=int, default=8)
    parser.add_argument("--estimators", nargs="+", default=list(estimators.ESTIMATORS),
                        choices=estimators.ESTIMATORS)
    parser.add_argument("--full", action="store_true",
                        help="the full-length settings: " + ", ".join(
                            f"{key} {value}" for key, value in FULL.items()))
    parser.add_argument("--out", default="jaxad-output/estimator_comparison")
    arguments = parser.parse_args(argv)
    if arguments.full:
        for key, value in FULL.items():
            setattr(arguments, key, value)
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    result = run(arguments)
    result["table"] = table(result)
    (out / "estimator_comparison.json").write_text(json.dumps(result, indent=1))
    print(result["table"])
    return result


if __name__ == "__main__":
    main()
