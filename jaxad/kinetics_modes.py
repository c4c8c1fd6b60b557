"""Kinetics modes (`[scene] kinetics`): the exact stochastic thresholds and their smoothed
relaxation for pathwise gradients. `jaxad.step` asks the mode how bonds break and form, how
much force each slot carries and how much of the step's move and hazard it accrues.

`AbstractKinetics` is the interface; its hooks default to the exact mode's behaviour (every
active bond counts fully, no per-slot formation progress), so `ExactKinetics` only says where
the thresholds lie and `SmoothedKinetics` overrides the hooks it smooths.
"""

import abc
import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp

from .physics import forces


class AbstractKinetics(eqx.Module):
    """How one step's bonds break and form: the thresholds (`breaks`, `fires`, abstract) and
    the hooks through which a mode weights the slots. The hooks' defaults are neutral: each
    active bond pulls with its full stiffness, accrues all of the step's move and hazard, and
    no slot carries formation progress. Every argument `bonds` is one species' `BondArrays`."""

    @abc.abstractmethod
    def breaks(self, hazard, threshold):
        """(C,) bool: whether a bond with integrated `hazard` breaks at its Exp(1)
        `threshold` (both (C,), dimensionless)."""

    @abc.abstractmethod
    def fires(self, hazard, gap_to_event):
        """Bool: whether the formation clock's integrated `hazard` has passed the next event's
        Exp(1) gap `gap_to_event` (dimensionless)."""

    def bond_forces(self, bonds, geometry, spring_constant, rest_length):
        """(load (6,), stiffness (6, 6), tension (C,)) of the active `bonds` with `geometry`
        (`jaxad.physics.forces.BondGeometry`), force-law stiffness `spring_constant` (pN/µm)
        and rest length (µm): each bond with its full stiffness; the tension (pN) is the one
        the bond breaks under (`jaxad.physics.forces.bond_load_and_stiffness`)."""
        return forces.bond_load_and_stiffness(geometry, bonds.active, spring_constant,
                                              rest_length)

    def accrued(self, bonds, values):
        """The shares of `values` (a tuple of this step's per-slot or per-cell increments:
        the sphere's move in µm, the hazard k_r dt) that each slot's bond accrues: all of
        them, unchanged (a bond is fully formed from its first step)."""
        del bonds
        return values

    def advance_progress(self, bonds, increment):
        """`bonds` after the formation clock advanced by `increment` (the formation rate × dt):
        unchanged, since no slot carries formation progress."""
        del increment
        return bonds

    def place_progress(self, bonds, assigned, overshoot):
        """`bonds` with the formation progress of the slots `assigned` (C,) a new bond set to
        `overshoot` (C,), the clock's excess past the event's gap: unchanged, since no slot
        carries formation progress."""
        del assigned, overshoot
        return bonds


class ExactKinetics(AbstractKinetics):
    """Exact stochastic kinetics: hard thresholds on integrated hazards (docs/design/algorithms.md,
    items 1–2).

    Every bond has weight 1 while its slot is active; the strategy carries no per-slot state
    (`formation_progress` is None) and keeps every neutral hook of `AbstractKinetics`, so the
    exact step traces no smoothing at all."""

    def breaks(self, hazard, threshold):
        return hazard >= threshold

    def fires(self, hazard, gap_to_event):
        # strict: an Exp(1) gap of exactly 0 (u = 0) must not fire on a zero rate
        return hazard > gap_to_event


SMOOTHING_CUTOFF = 8.0
"""Smoothed kinetics frees a slot `SMOOTHING_CUTOFF` temperatures past its breakage threshold
and allocates one that many temperatures before its formation event, where the sigmoid weight
is σ(−8) = 3.4e-4: the hard decisions happen where the weight is already ≈ 0."""


class SmoothedKinetics(AbstractKinetics):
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

    def bond_forces(self, bonds, geometry, spring_constant, rest_length):
        """Load and stiffness with each slot's stiffness times its `slot_weight`; the tension
        is the bond's own, unweighted σ(L − λ) (pN), under which it breaks."""
        load, stiffness, _ = forces.bond_load_and_stiffness(
            geometry, bonds.active, spring_constant * self.slot_weight(bonds), rest_length)
        tension = jnp.where(bonds.active, forces.bond_tension(
            geometry.length, spring_constant, rest_length), 0.0)
        return load, stiffness, tension

    def accrued(self, bonds, values):
        """Each of `values` times the slots' `formation_weight` (C,): a forming bond is
        stretched and accrues hazard at the pace it forms."""
        formed = self.formation_weight(bonds)
        return tuple(formed * value for value in values)

    def advance_progress(self, bonds, increment):
        """Integrate the formation rate × dt into the progress of active slots, capped where the
        sigmoid is flat (2c·T) so that it stays bounded over long runs."""
        progress = bonds.formation_progress
        grown = jnp.minimum(progress + increment, 2.0 * SMOOTHING_CUTOFF * self.temperature)
        return dataclasses.replace(bonds,
                                   formation_progress=jnp.where(bonds.active, grown, progress))

    def place_progress(self, bonds, assigned, overshoot):
        """A new slot's progress: the formation clock minus the event's gap (≥ −c·T)."""
        return dataclasses.replace(bonds, formation_progress=jnp.where(
            assigned, overshoot, bonds.formation_progress))


def kinetics_for(static, parameters):
    """The kinetics mode of a step: `static.kinetics` ("exact" or "smoothed", `[scene]
    kinetics`; a `jaxad.scene.StaticConfig` field, since it changes the compiled program)
    picks the class, and the smoothed mode's temperature is `parameters.smoothing_temperature`
    (`[scene] smoothing_temperature`; a runtime leaf of `jaxad.state.Parameters`, so a new T
    compiles nothing). Returns an `AbstractKinetics`."""
    if static.kinetics == "smoothed":
        return SmoothedKinetics(parameters.smoothing_temperature)
    return ExactKinetics()
