"""Time integrators of the sphere's motion over one step (`[scene] integrator`).

Each computes the generalized displacement Δq = (Δx, Δy, Δz, Δθ) from the sphere–wall
resistance R (6 × 6), the bond and repulsion stiffness K = ∂F/∂q (6 × 6, negative
semi-definite) and the load F (6,), and steps the tip gap (`moved_gap`); `jaxad.step`
composes them into the time step. `AbstractIntegrator` is the interface: `displacement` is
each scheme's own, `moved_gap` defaults to the step in ln ε that both implicit schemes share.
"""

import abc

import equinox as eqx
import jax.numpy as jnp

from .numerics import solve_symmetric_positive_definite, whitened_columns
from .physics import forces

GAP_GUARD_FRACTION = 0.9
"""Largest fraction of the tip gap one explicit step may close. The repulsion diverges as F0/ε,
so the true motion never reaches ε = 0; the guard stops a too-large step from jumping past it."""

MAX_LOG_GAP_CHANGE = 5.0
"""Largest |Δ ln ε| of one implicit step (the gap may change by e⁵ ≈ 150× at most)."""


class AbstractIntegrator(eqx.Module):
    """A time integrator of the sphere's motion over one step."""

    @abc.abstractmethod
    def displacement(self, resistance, stiffness, load, dt):
        """Δq (6,): (Δx, Δy, Δz) in µm and Δθ in rad over `dt` (s), from the resistance R
        (6, 6), the stiffness K = ∂F/∂q (6, 6) and the load F (6,), pN and pN·µm."""

    def moved_gap(self, gap, normal_displacement, floor):
        """(ε', whether the change was limited): ε' = max(ε exp(Δz/ε), `floor`), the normal
        coordinate stepped in ln ε, never below `floor` (µm), and its change limited to
        `MAX_LOG_GAP_CHANGE`.

        The same linear solve gives Δ ln ε = Δz/ε (the z row and column scale by ε), so to
        first order this is the z step. But the repulsion F0/ε is convex: its linearization
        in z jumps past ε = 0 whenever the load exceeds twice the current repulsion (bonds
        pulling with ~1e3 pN at a gap of 0.1 nm; docs/design/stability.md). In ln ε the step stays
        positive, and `floor`, the gap where the repulsion balances the step's downward load
        (`balance_gap`), stops it where the true motion would stop."""
        change = normal_displacement / gap
        clipped = jnp.clip(change, -MAX_LOG_GAP_CHANGE, MAX_LOG_GAP_CHANGE)
        stepped = gap + gap * jnp.expm1(clipped)
        limited = (jnp.abs(change) > MAX_LOG_GAP_CHANGE) & (stepped > floor)
        return jnp.maximum(stepped, floor), limited


class Explicit(AbstractIntegrator):
    """Explicit Euler: Δq = dt · M (F + F_shear), M = R⁻¹. Stable for dt ≲ 2e-6 s / bonds.

    The classic adhesive-dynamics integrator (Hammer & Apte 1992), kept as the accuracy
    reference."""

    def displacement(self, resistance, stiffness, load, dt):
        del stiffness
        return solve_symmetric_positive_definite(resistance, dt * load)

    def moved_gap(self, gap, normal_displacement, floor):
        """(ε + Δz, limited so that it closes at most `GAP_GUARD_FRACTION` of ε; whether it was).
        `floor` is not used: the classic scheme, as `jaxad.reference` runs it."""
        del floor
        proposed = gap + normal_displacement
        guarded = proposed < (1.0 - GAP_GUARD_FRACTION) * gap
        return jnp.where(guarded, (1.0 - GAP_GUARD_FRACTION) * gap, proposed), guarded


class Implicit(AbstractIntegrator):
    """Linearly implicit Euler: (R − dt K) Δq = dt (F + F_shear), K = ∂F/∂q.

    Equivalent to (I − dt M K) Δq = dt (M F + u_shear) (cytosim's Meca::solve, Nedelec & Foethke
    2007); R − dt K is symmetric positive definite (K is negative semi-definite by construction,
    `jaxad.physics.forces.bond_load_and_stiffness`), so an unrolled Cholesky solves it. Stable
    at any dt; dt is limited by accuracy only."""

    def displacement(self, resistance, stiffness, load, dt):
        return solve_symmetric_positive_definite(resistance - dt * stiffness, dt * load)


class Pade(AbstractIntegrator):
    """Linearly implicit with the L-stable [1/2] Padé approximant: second order in dt.

    The implicit Euler step Δq = (R − dt K)⁻¹ dt F approximates φ₁(z) = (eᶻ − 1)/z, z = dt R⁻¹K,
    by 1/(1 − z), which is first order: it damps the bonds' relaxation by O(dt), and the V/V_H
    bias grows with the per-step motion (docs/results/accuracy.md). Here φ₁ is approximated by
    (1 − z/6)/(1 − 2z/3 + z²/6), exact to O(z²), whose stability function (1 + z/3)/(1 − 2z/3
    + z²/6) is the [1/2] Padé approximant of eᶻ (that of the 2-stage Radau IIA method; Hairer &
    Wanner 1996, IV.3–IV.4): stiff modes land on their equilibrium in one step, as with
    implicit Euler, rather than ringing as with the trapezoidal rule. Multiplied through by R,
    the system is symmetric positive definite (K is negative semi-definite):

        (R − ⅔ dt K + ⅙ dt² K R⁻¹ K) Δq = dt (F − ⅙ dt K R⁻¹ F),

    with K R⁻¹ K = Wᵀ W and K R⁻¹ F = Wᵀ w from R's Cholesky factor (W = L⁻¹ D K, w = L⁻¹ D F;
    `jaxad.numerics.whitened_columns`), then one more unrolled Cholesky solve. The extra work
    is per cell, not per slot: at 64 selectin slots the step costs 1.1–1.2× `Implicit`'s
    (docs/results/accuracy.md, "A second-order step at high shear"). The gap is stepped in
    ln ε, as by `Implicit` (`AbstractIntegrator.moved_gap`)."""

    def displacement(self, resistance, stiffness, load, dt):
        size = resistance.shape[-1]
        # R = D⁻¹ L Lᵀ D⁻¹: K R⁻¹ K = Wᵀ W and K R⁻¹ F = Wᵀ w, W = L⁻¹ D K, w = L⁻¹ D F
        *whitened, whitened_load = whitened_columns(
            resistance, [stiffness[:, j] for j in range(size)] + [load])
        coupling = jnp.stack([jnp.stack([
            sum(whitened[i][k] * whitened[j][k] for k in range(size)) for j in range(size)])
            for i in range(size)])
        coupled_load = jnp.stack([sum(whitened[i][k] * whitened_load[k] for k in range(size))
                                  for i in range(size)])
        system = resistance - (2.0 / 3.0) * dt * stiffness + (dt * dt / 6.0) * coupling
        return solve_symmetric_positive_definite(system, dt * (load - (dt / 6.0) * coupled_load))


INTEGRATORS = {"explicit": Explicit(), "implicit": Implicit(), "pade": Pade()}


def balance_gap(gap, downward_load_pn, parameters):
    """Gap (µm) where the repulsion balances `downward_load_pn` (bonds and gravity, pN), when
    that lies below the current `gap`; else 0. The true normal motion of a step slows to a
    stop there (the bonds' pull only weakens as the gap closes), so no step may pass it."""
    pulled = downward_load_pn > 0
    # double where: an unpulled step evaluates the closed form at 1 pN, not at the tiny load
    # whose F0 τ / W overflows, so that its (discarded) branch has a finite gradient
    load = jnp.where(pulled, jnp.maximum(downward_load_pn, jnp.finfo(gap.dtype).tiny), 1.0)
    balance = forces.repulsion_equilibrium_gap(load, parameters.repulsion_force_scale_pn_um,
                                               parameters.repulsion_decay_per_um)
    return jnp.where(pulled & (balance < gap), balance, 0.0).astype(gap.dtype)
