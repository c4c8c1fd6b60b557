"""Kinetics modes (`[scene] kinetics`): the exact stochastic thresholds and their smoothed
relaxation for pathwise gradients. `jaxad.step` asks the mode how bonds break and form and
how much each slot weighs.
"""

import equinox as eqx
import jax
import jax.numpy as jnp


class ExactKinetics(eqx.Module):
    """Exact stochastic kinetics: hard thresholds on integrated hazards (docs/design/algorithms.md,
    items 1–2).

    Every bond has weight 1 while its slot is active; the strategy carries no per-slot state
    (`formation_progress` is None), so the exact step traces no smoothing at all."""

    def breaks(self, hazard, threshold):
        return hazard >= threshold

    def fires(self, hazard, gap_to_event):
        # strict: an Exp(1) gap of exactly 0 (u = 0) must not fire on a zero rate
        return hazard > gap_to_event

    def slot_weight(self, bonds):
        """None: the active mask alone weights the bonds."""
        del bonds

    def formation_weight(self, bonds):
        """None: a bond is fully formed from its first step."""
        del bonds


SMOOTHING_CUTOFF = 8.0
"""Smoothed kinetics frees a slot `SMOOTHING_CUTOFF` temperatures past its breakage threshold
and allocates one that many temperatures before its formation event, where the sigmoid weight
is σ(−8) = 3.4e-4: the hard decisions happen where the weight is already ≈ 0."""


class SmoothedKinetics(eqx.Module):
    """Smoothed kinetics: each slot carries a continuous weight w ∈ [0, 1]
    (docs/results/gradients.md).

    w = σ(progress / T) · σ((threshold − hazard) / T), T = `temperature` in units of integrated
    hazard (dimensionless), multiplies the bond's force-law stiffness (so its force and
    stiffness). The breakage hazard and the formation clock are integrated exactly as in
    `ExactKinetics`; only the step function at each threshold becomes a sigmoid, so gradients
    flow pathwise through event timing (Jang et al. 2017 and Maddison et al. 2017 relax discrete
    events the same way):

    - breakage: the slot is freed once the hazard passes threshold + c·T (c =
      `SMOOTHING_CUTOFF`); the weight falls smoothly through 1/2 at the threshold. The off
      rate uses the bond's own tension σ(L − λ), not the weighted one, so a fading bond's
      hazard keeps its exact pace;
    - formation: a slot is allocated once the formation clock passes the event's gap − c·T;
      its `formation_progress` starts at clock − gap and then integrates the species'
      formation rate × dt, so the formation weight w_f = σ(progress / T) rises through 1/2
      where the exact mode would form the bond. The bond's stretch (the sphere's move added to
      its extension) and its breakage hazard accrue at the rate w_f, so a bond formed earlier
      is stretched more: ∂(force)/∂(k_f0, density, γ) follows the formation hazard.

    As T → 0 every weight becomes the exact step function and the slot decisions coincide with
    the exact mode's (tests/test_smoothed_kinetics.py). The slot decisions themselves stay
    discrete (they carry no gradient). `temperature` may be a Python float or a traced array.
    """

    temperature: jax.Array

    def breaks(self, hazard, threshold):
        return hazard >= threshold + SMOOTHING_CUTOFF * self.temperature

    def fires(self, hazard, gap_to_event):
        return hazard > gap_to_event - SMOOTHING_CUTOFF * self.temperature

    def formation_weight(self, bonds):
        """σ(progress / T) (C,): how far each slot's bond has formed."""
        return jax.nn.sigmoid(bonds.formation_progress / self.temperature)

    def slot_weight(self, bonds):
        """Weight (C,) of each slot: formation sigmoid × survival sigmoid, 0 where inactive."""
        surviving = jax.nn.sigmoid((bonds.threshold - bonds.hazard) / self.temperature)
        return jnp.where(bonds.active, self.formation_weight(bonds) * surviving, 0.0)

    def advance_progress(self, progress, active, increment):
        """Integrate the formation rate × dt into the progress of active slots, capped where the
        sigmoid is flat (2c·T) so that it stays bounded over long runs."""
        grown = jnp.minimum(progress + increment, 2.0 * SMOOTHING_CUTOFF * self.temperature)
        return jnp.where(active, grown, progress)

    def place_progress(self, progress, slot, overshoot):
        """A new slot's progress: the formation clock minus the event's gap (≥ −c·T)."""
        return jnp.where(slot, overshoot, progress)


def kinetics_for(static):
    """The kinetics strategy a scene selects (`[scene] kinetics`, `smoothing_temperature`)."""
    if static.kinetics == "smoothed":
        return SmoothedKinetics(static.smoothing_temperature)
    return ExactKinetics()
