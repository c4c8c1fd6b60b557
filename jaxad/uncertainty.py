"""Uncertainty of a fitted point (layer 8): Gauss–Newton curvature, identified combinations, and a
bootstrap over seeds and measurements.

At the reported ln θ* the fit takes per-cell statistics and per-cell sensitivities of its model:
for the exact model, central differences over ± `perturbation` in each ln θ_k on the fit's seeds
(common random numbers; 2P + 1 exact runs); for the smoothed model, forward-mode derivatives.
J = ∂r/∂ ln θ of the standardised residuals r (`jaxad.fitproblem.Problem.residuals`, the
simulation's sems held fixed), and the information I = JᵀJ, so χ² ≈ χ²* + δᵀ I δ.

- Curvature intervals: cov(ln θ) = I⁻¹ in I's eigenbasis, eigenvalues floored at
  `EIGENVALUE_FLOOR` (a direction the data do not constrain gets a huge σ, not the zero a
  pseudo-inverse would give it); 68% = ±1σ, 95% = ±1.96σ in ln θ, clipped to the box.
- Combinations: each eigenvector v of I, scaled to its largest |v_k| = 1, names the combination
  Π θ_k^{v_k} with σ(ln) = 1/(max|v| √λ); it is identified when σ ≤ `IDENTIFIED_LOG_SIGMA` (the
  data hold it within a factor 2 at 68%). A parameter is identified when its own σ(ln θ_k) is.
- Bootstrap (linearised): B replicates, each resampling the seeds with replacement (the
  simulation's noise) and drawing each measured value from N(value, sem²) (the data's noise),
  then one Gauss–Newton step δ_b = −(J_bᵀJ_b)⁺ J_bᵀ r_b from θ*. The interval is the percentile
  interval of θ* + δ_b − δ_0 (δ_0 the step of the data and seeds as they are, reported as
  `gauss_newton_step`: far from 0 in σ units means the fit had not converged). No replicate
  reruns the optimiser.
"""

import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike
from jaxtyping import Float

from .fitproblem import Problem, Statistics, statistics

IDENTIFIED_LOG_SIGMA = math.log(2.0)
"""σ of ln(combination) at or below which a combination (or a parameter) counts as identified."""

EIGENVALUE_FLOOR = 1e-12
"""Smallest eigenvalue of JᵀJ used to invert it (per unit ln θ squared)."""

Z_95 = 1.959964
"""The 97.5% point of the standard normal."""


Sensitivities = tuple[Float[np.ndarray, "cases seeds"], Float[np.ndarray, "cases seeds"],
                      list[Float[np.ndarray, "cases seeds parameters"]], bool]
"""`cell_sensitivities`' result: (velocity (µm/s), paused fraction, [∂velocity/∂ ln θ,
∂paused/∂ ln θ], whether any run overflowed its sizes)."""


def cell_sensitivities(problem: Problem, log_values: Float[ArrayLike, " parameters"],
                       model: str, temperature: float) -> Sensitivities:
    """Per-cell statistics at a point and their derivatives in ln θ (module docstring).

    Arguments: `problem` the fit's; `log_values` ln θ; `model` "exact" (central differences
    over ± `perturbation`; `temperature` unused) or "smoothed" (forward mode at `temperature`,
    the smoothed model's T).
    Returns: `Sensitivities`, per case and seed."""
    values = jnp.asarray(log_values, jnp.float32)
    if model == "exact":
        # the same compiled batch as the differences estimator's (2P points), run twice: at
        # ln θ ± h e_k, and at ln θ itself (repeated to fill the batch)
        step = problem.settings.perturbation
        offsets = step * np.eye(len(values), dtype=np.float32)
        run = problem.compiled_cells("exact", 2 * len(values))
        temperature = jnp.float32(problem.settings.temperature)
        moved = run(jnp.concatenate([values + offsets, values - offsets]), temperature)
        centre = run(jnp.tile(values, (2 * len(values), 1)), temperature)
        velocity, paused = centre[0][0], centre[1][0]
        overflowed = moved[2] | centre[2]
        count = len(values)
        derivatives = [jnp.moveaxis((c[:count] - c[count:]) / (2 * step), 0, -1)
                       for c in moved[:2]]
    else:
        def run(v):
            velocity, paused, overflowed = problem.cells(v, "smoothed", temperature)
            return (velocity, paused), overflowed

        def both(v):
            return jax.jacfwd(lambda u: run(u)[0])(v), run(v)

        derivatives, ((velocity, paused), overflowed) = jax.jit(both)(values)
    return (np.asarray(velocity), np.asarray(paused), [np.asarray(d) for d in derivatives],
            bool(overflowed))


def _linear_map(problem, noise):
    """∂r/∂(mean velocity), ∂r/∂(mean paused): (residuals, cases) each."""
    zero = Statistics(*(jnp.zeros(len(problem.cases)) for _ in range(4)))
    coefficients = jax.jacobian(lambda s: problem.residuals(s, noise))(zero)
    return np.asarray(coefficients.velocity), np.asarray(coefficients.paused)


def combinations(information: Float[np.ndarray, "parameters parameters"],
                 names: Sequence[str]) -> list[dict]:
    """The combinations Π θ_k^{e_k} that the eigenvectors of the information name (module
    docstring, "Combinations").

    Arguments: `information` JᵀJ (per unit ln θ squared); `names` the parameters' scene keys.
    Returns: one JSON-ready dict per eigenvector, the best constrained first: the
    "combination" in words, its "exponents" e_k, the "eigenvalue", "log_sigma" σ of its ln,
    whether it is "identified", and a one-line "text"."""
    eigenvalues, vectors = np.linalg.eigh(information)
    out = []
    for value, vector in sorted(zip(eigenvalues, vectors.T, strict=True), key=lambda x: -x[0]):
        scale = vector[np.argmax(np.abs(vector))]
        exponents = vector / scale
        sigma = 1.0 / (abs(scale) * math.sqrt(max(value, EIGENVALUE_FLOOR)))
        terms = [f"{name.removeprefix('species.')}^{e:.2f}" for name, e in
                 zip(names, exponents, strict=True) if abs(e) >= 0.05]
        identified = sigma <= IDENTIFIED_LOG_SIGMA
        out.append({"combination": " · ".join(terms), "exponents": dict(zip(
            names, (round(float(e), 4) for e in exponents), strict=True)),
            "eigenvalue": float(value), "log_sigma": float(sigma),
            "identified": bool(identified),
            "text": (f"{' · '.join(terms)} is {'identified' if identified else 'NOT identified'}"
                     f" (68%: ×/÷ {math.exp(min(sigma, 700)):.3g})")})
    return out


def _percentiles(samples, low, high):
    clipped = np.clip(samples, low, high)
    return (np.exp(np.percentile(clipped, [16, 84], axis=0)).T,
            np.exp(np.percentile(clipped, [2.5, 97.5], axis=0)).T)


def linearised(problem: Problem, sensitivities: Sensitivities
               ) -> tuple[Float[np.ndarray, "residuals parameters"],
                          Float[np.ndarray, " residuals"], Statistics,
                          Float[np.ndarray, "residuals cases"],
                          Float[np.ndarray, "residuals cases"]]:
    """The χ²'s Gauss–Newton model at a point: χ² ≈ |r + J δ|² for a step δ in ln θ.

    Arguments: `problem` the fit's; `sensitivities` its `cell_sensitivities` at the point.
    Returns: (J = ∂r/∂ ln θ, the residuals r, the simulated `Statistics`, ∂r/∂(mean velocity),
    ∂r/∂(mean paused fraction)); r as `jaxad.fitproblem.Problem.residuals`, dimensionless."""
    velocity, paused, (d_velocity, d_paused), _ = sensitivities
    simulated = statistics(jnp.asarray(velocity), jnp.asarray(paused))
    to_velocity, to_paused = _linear_map(problem, simulated)
    jacobian = to_velocity @ d_velocity.mean(1) + to_paused @ d_paused.mean(1)
    return (jacobian, np.asarray(problem.residuals(simulated)), simulated, to_velocity,
            to_paused)


def gauss_newton_step(jacobian: Float[np.ndarray, "residuals parameters"],
                      residuals: Float[np.ndarray, " residuals"]
                      ) -> Float[np.ndarray, " parameters"]:
    """The step that minimises |r + J δ|².

    Arguments: `jacobian` J = ∂r/∂ ln θ; `residuals` r.
    Returns: δ = −(JᵀJ)⁺ Jᵀ r in ln θ (the least-norm one where JᵀJ is singular)."""
    return -np.linalg.pinv(jacobian.T @ jacobian, rcond=1e-10) @ jacobian.T @ residuals


def analyse(problem: Problem, log_values: Float[ArrayLike, " parameters"], model: str,
            temperature: float, replicates: int = 200, seed: int = 0,
            sensitivities: Sensitivities | None = None) -> dict:
    """The uncertainty of a fitted point (module docstring).

    Arguments: `problem` the fit's; `log_values` ln θ*; `model` and `temperature` as
    `cell_sensitivities`'; `replicates` the bootstrap's B (0: none); `seed` its random seed;
    `sensitivities` `cell_sensitivities` at θ* if already computed.
    Returns: a dict: per parameter ("fitted") its value (scene units), σ of its ln, curvature
    and bootstrap intervals (68%, 95%; the bootstrap's None without replicates), whether it is
    identified, its Gauss–Newton step and box; the "combinations"; the
    "curvature_eigenvalues"; whether every direction is "identified"; the number of
    "bootstrap_replicates"; and the simulated `Statistics` at θ* ("simulated", not
    JSON-ready)."""
    if sensitivities is None:
        sensitivities = cell_sensitivities(problem, log_values, model, temperature)
    velocity, paused, (d_velocity, d_paused), _ = sensitivities
    jacobian, residuals, simulated, to_velocity, to_paused = linearised(problem, sensitivities)
    information = jacobian.T @ jacobian
    eigenvalues, vectors = np.linalg.eigh(information)
    covariance = (vectors / np.maximum(eigenvalues, EIGENVALUE_FLOOR)) @ vectors.T
    log_sigma = np.sqrt(np.diag(covariance))
    low, high = problem.box
    step0 = gauss_newton_step(jacobian, residuals)
    # the measured side's noise in residual units: √w ε/σ with ε ~ N(0, sem²)
    rows = np.flatnonzero(problem.has_paused)
    sigma_velocity = np.sqrt(problem.velocity_sem**2 + np.asarray(
        simulated.velocity_sem)[problem.case_of] ** 2)
    sigma_paused = np.sqrt(problem.paused_sem[rows] ** 2 + np.asarray(
        simulated.paused_sem)[problem.case_of[rows]] ** 2)
    data_scale = np.concatenate([np.sqrt(problem.weight) * problem.velocity_sem / sigma_velocity,
                                 np.sqrt(problem.weight[rows]) * problem.paused_sem[rows]
                                 / sigma_paused])
    generator = np.random.default_rng(seed)
    seeds = velocity.shape[1]
    samples = []
    for _ in range(replicates):
        pick = generator.integers(0, seeds, seeds)
        resampled = statistics(jnp.asarray(velocity[:, pick]), jnp.asarray(paused[:, pick]))
        r = np.asarray(problem.residuals(resampled, simulated))
        r = r - data_scale * generator.standard_normal(r.shape)
        j = to_velocity @ d_velocity[:, pick].mean(1) + to_paused @ d_paused[:, pick].mean(1)
        samples.append(np.asarray(log_values) + gauss_newton_step(j, r) - step0)
    samples = np.array(samples).reshape(replicates, len(log_values))
    boot_68, boot_95 = _percentiles(samples, low, high) if replicates else (None, None)
    names = [p.name for p in problem.fit_parameters]
    fitted = {}
    for k, parameter in enumerate(problem.fit_parameters):
        value, s = float(log_values[k]), float(log_sigma[k])

        def interval(z, value=value, s=s, k=k):
            return [float(math.exp(max(value - z * s, low[k]))),
                    float(math.exp(min(value + z * s, high[k])))]
        fitted[parameter.name] = {
            "value": math.exp(value), "log_sigma": s, "interval_68": interval(1.0),
            "interval_95": interval(Z_95), "identified": bool(s <= IDENTIFIED_LOG_SIGMA),
            "bootstrap_68": None if boot_68 is None else [float(x) for x in boot_68[k]],
            "bootstrap_95": None if boot_95 is None else [float(x) for x in boot_95[k]],
            "gauss_newton_step": float(step0[k]), "box": [parameter.low, parameter.high]}
    directions = combinations(information, names)
    return {"fitted": fitted, "combinations": directions,
            "identified": all(d["identified"] for d in directions),
            "curvature_eigenvalues": [float(e) for e in eigenvalues],
            "bootstrap_replicates": replicates, "simulated": simulated}
