"""Pathwise gradients of smoothed kinetics against finite differences of the exact model.

    python experiments/gradient_validation.py [--quick] [--seeds 32] [--duration 0.5]
        [--step 0.1] [--out DIR] [--figure PATH]

Quantity: d(V/V_H)/d ln k_f0 of selectin-only rolling (10 sLeˣ/µm², G = 100 1/s). Reference:
central finite differences of the *exact* stochastic model with common random numbers (each
seed's events are keyed by seed and event number, so θe^{±h} see the same uniforms), per seed,
averaged over seeds. Estimate: the pathwise derivative of the smoothed model (forward mode,
`jax.jacfwd`, per seed) at several temperatures T. Reported per T: bias (mean pathwise − mean
finite difference, with its standard error) and the per-seed standard deviation of each
estimator. Prints JSON; writes the figure (by default
docs/figures/gradient_validation/seeds_64_duration_2s.png).
"""

import argparse
import json
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from jaxad import differentiable  # noqa: E402
from jaxad.scene import parse_scene  # noqa: E402

TEMPERATURES = (0.003, 0.01, 0.03, 0.1, 0.3)
STEP = 0.1
"""Default finite-difference step in ln k_f0 (±10 %)."""


def _scene(duration_s):
    return parse_scene(f"[scene]\nduration_s = {duration_s}\n[flow]\nshear_rate_per_s = 100.0\n"
                       "[species.selectin]\nwall_density_per_um2 = 10.0\n")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="0.05 s runs, 8 seeds")
    parser.add_argument("--seeds", type=int, default=32, help="seeds (full mode)")
    parser.add_argument("--duration", type=float, default=0.5,
                        help="simulated s per run (full mode)")
    parser.add_argument("--step", type=float, default=STEP,
                        help="finite-difference step in ln k_f0 (default ±0.1)")
    parser.add_argument("--out", default="jaxad-output/gradient_validation")
    parser.add_argument("--figure",
                        default="docs/figures/gradient_validation/seeds_64_duration_2s.png")
    arguments = parser.parse_args(argv)
    duration, count = (0.05, 8) if arguments.quick else (arguments.duration, arguments.seeds)
    step = arguments.step
    scene = _scene(duration)
    seeds = list(range(count))
    base = scene.parameters()
    log_kf0 = float(np.log(base.species["selectin"].unstressed_on_rate_per_s))
    exact_plan = differentiable.plan(scene, kinetics="exact", headroom=3.0)
    smooth_plan = differentiable.plan(scene, kinetics="smoothed", headroom=3.0)

    def ratios(run_plan, log_value, temperature):
        parameters = eqx.tree_at(lambda p: p.species["selectin"].unstressed_on_rate_per_s,
                                 base, jnp.exp(log_value))
        run = differentiable.run_cells(run_plan, parameters, seeds, temperature)
        return run.velocity_ratio

    exact = jax.jit(lambda v: ratios(exact_plan, v, 0.0))
    plus, minus = np.asarray(exact(log_kf0 + step)), np.asarray(exact(log_kf0 - step))
    finite = (plus - minus) / (2 * step)
    pathwise = jax.jit(jax.jacfwd(lambda v, t: ratios(smooth_plan, v, t)))
    rows = []
    for temperature in TEMPERATURES:
        per_seed = np.asarray(pathwise(jnp.float32(log_kf0), jnp.float32(temperature)))
        difference = per_seed - finite
        rows.append({
            "temperature": temperature,
            "pathwise_mean": float(per_seed.mean()),
            "pathwise_std": float(per_seed.std(ddof=1)),
            "bias": float(difference.mean()),
            "bias_standard_error": float(difference.std(ddof=1) / np.sqrt(count)),
        })
        print(json.dumps(rows[-1]), flush=True)
    report = {
        "quantity": "d(V/V_H)/d ln kf0, selectin 10/um^2, G = 100 1/s",
        "duration_s": duration, "seeds": count, "finite_difference_step_ln": step,
        "dt_s": scene.static.dt_s,
        "finite_difference_mean": float(finite.mean()),
        "finite_difference_std": float(finite.std(ddof=1)),
        "finite_difference_standard_error": float(finite.std(ddof=1) / np.sqrt(count)),
        "temperatures": rows,
    }
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "gradient_validation.json").write_text(json.dumps(report, indent=1))
    _figure(report, arguments.figure)
    print(json.dumps(report, indent=1))
    return report


def _figure(report, path):
    temperatures = [row["temperature"] for row in report["temperatures"]]
    figure, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    left.errorbar(temperatures, [row["pathwise_mean"] for row in report["temperatures"]],
                  yerr=[row["bias_standard_error"] for row in report["temperatures"]],
                  fmt="o-", label="pathwise (smoothed kinetics)")
    reference = report["finite_difference_mean"]
    error = report["finite_difference_standard_error"]
    left.axhspan(reference - error, reference + error, alpha=0.3, color="gray",
                 label="finite differences of the exact model (±1 s.e.)")
    left.set_xscale("log")
    left.set_xlabel("smoothing temperature T (integrated hazard, dimensionless)")
    left.set_ylabel("d(V/V_H) / d ln k_f0 (dimensionless)")
    left.set_title("Mean gradient over seeds")
    left.legend(fontsize=8)
    right.plot(temperatures, [row["pathwise_std"] for row in report["temperatures"]], "o-",
               label="pathwise")
    right.axhline(report["finite_difference_std"], color="gray",
                  label="finite differences (exact, CRN)")
    right.set_xscale("log")
    right.set_yscale("log")
    right.set_xlabel("smoothing temperature T (integrated hazard, dimensionless)")
    right.set_ylabel("standard deviation over seeds (dimensionless)")
    right.set_title("Per-seed spread of the gradient")
    right.legend(fontsize=8)
    figure.suptitle(f"Gradient of rolling velocity vs smoothing temperature "
                    f"({report['seeds']} seeds, {report['duration_s']} s runs)")
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)


if __name__ == "__main__":
    main()
