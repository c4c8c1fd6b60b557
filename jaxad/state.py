"""Equinox Modules for parameters, cell state, bond arrays and reducers (layer 3).

Everything here is a pytree of arrays. A batch of cells is the same pytree with a leading batch
axis on every leaf, so `jax.vmap` maps the step over parameter sets and seeds alike. Static
choices (which species exist, capacities, effects) live in `jaxad.scene.StaticConfig`; no array
of an absent species is ever created.

Units: µm, s, pN (see `jaxad.units`).
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from .physics import forces, hydrodynamics
from .units import thermal_energy

SPECIES = ("selectin", "integrin")
"""The receptor–ligand pairs jaxad knows: selectin–sLeˣ (rolling) and β2 integrin–ICAM-1."""

EVENT_FIELDS = 5
"""Uniforms drawn per formation event: hazard gap before it, piece, position, angle, lifetime."""


class SpeciesParameters(eqx.Module):
    """Kinetic, mechanical and density parameters of one receptor–ligand pair
    (docs/design/model.md).

    - densities in molecules/µm² (the limiting side, chosen per species in the scene, sets the
      free-molecule density of the formation rate; the other side is in excess);
    - `unstressed_off_rate_per_s` k_r0 (1/s), `reactive_compliance_um` γ (µm),
      `unstressed_on_rate_per_s` k_f0 (1/s);
    - `bond_spring_constant` (pN/µm): the stiffness of the bond's force law σ(L − λ), the
      complex with its linkers. Dembo et al. (1988) distinguish it from the transition-state
      stiffness σ_ts of the on rate (`Parameters.spring_constant`); docs/design/model.md;
    - `reach_area_um2` (µm²): the area within which one limiting molecule finds partners of
      the excess side, used only by the "per_pair" on-rate convention (docs/design/model.md);
    - `max_enhancement` E (dimensionless): the slip factor's bound ("saturating") or the ratio
      of the intrinsic reaction rate to k_f0 ("in_series"; `jaxad.physics.kinetics`).
    """

    wall_density_per_um2: jax.Array
    cell_density_per_um2: jax.Array
    unstressed_off_rate_per_s: jax.Array
    reactive_compliance_um: jax.Array
    unstressed_on_rate_per_s: jax.Array
    bond_spring_constant: jax.Array
    reach_area_um2: jax.Array
    max_enhancement: jax.Array

    def limiting_density_per_um2(self, limiting_side):
        """Density (1/µm²) of the side that limits formation: "wall" or "cell" (static)."""
        return self.wall_density_per_um2 if limiting_side == "wall" else self.cell_density_per_um2

    def excess_density_per_um2(self, limiting_side):
        """Density (1/µm²) of the side in excess (the one that does not limit; static side)."""
        return self.cell_density_per_um2 if limiting_side == "wall" else self.wall_density_per_um2

    def on_rate_per_limiting_molecule(self, limiting_side, convention):
        """The unstressed on rate (1/s) of one limiting molecule under the static on-rate
        `convention` (docs/design/model.md):

        - "per_molecule": k_f0 itself, the source read literally;
        - "per_pair": k_f0 per receptor–ligand pair times the partners within reach,
          ρ_excess · A_reach (Bell 1978's pairwise rate; the excess side's density times the
          reach area)."""
        if convention == "per_molecule":
            return self.unstressed_on_rate_per_s
        if convention == "per_pair":
            return (self.unstressed_on_rate_per_s * self.excess_density_per_um2(limiting_side)
                    * self.reach_area_um2)
        raise ValueError(f"on-rate convention {convention!r} is not per_molecule or per_pair")


class Parameters(eqx.Module):
    """Physical parameters of one simulated cell, all dynamic arrays (scalars per cell).

    - `shear_rate_per_s` G (1/s); `viscosity` μ (pN·s/µm²); `thermal_energy` kT (pN·µm);
    - `radius_um` a; `sphere_roughness_um` ε_s and `wall_roughness_um` ε_w (bump heights, µm);
    - `spring_constant` σ_ts (pN/µm), the transition-state stiffness in Dembo's on rate (the
      width sqrt(kT/σ_ts) of the formation annulus), and `rest_length_um` λ of every bond; the
      force law's stiffness is per species (`SpeciesParameters.bond_spring_constant`);
    - `weight_pn`, the buoyant weight (pN), used when the scene enables gravity;
    - `repulsion_force_scale_pn_um` F0 (pN·µm) and `repulsion_decay_per_um` τ (1/µm);
    - `slip_encounter_length_um` ℓ, `slip_diffusivity_um2_per_s` D and `slip_rest_fraction` ε
      of the slip-dependent on rate (used when enabled; its E is per species);
    - `tether_crossover_force_pn` f_c (pN) and `tether_viscosity_pn_s_per_um` η (pN·s/µm)
      of membrane-tether extraction (`jaxad.physics.forces.tether_extension`; used when the
      scene enables "tether_extraction");
    - `species`: name → `SpeciesParameters`, only for the species the scene simulates.
    """

    shear_rate_per_s: jax.Array
    viscosity: jax.Array
    thermal_energy: jax.Array
    radius_um: jax.Array
    sphere_roughness_um: jax.Array
    wall_roughness_um: jax.Array
    spring_constant: jax.Array
    rest_length_um: jax.Array
    weight_pn: jax.Array
    repulsion_force_scale_pn_um: jax.Array
    repulsion_decay_per_um: jax.Array
    slip_encounter_length_um: jax.Array
    slip_diffusivity_um2_per_s: jax.Array
    slip_rest_fraction: jax.Array
    tether_crossover_force_pn: jax.Array
    tether_viscosity_pn_s_per_um: jax.Array
    species: dict

    @property
    def tip_radius_um(self):
        """Radius a + ε_s (µm) of the sphere through the sphere's bump tips."""
        return self.radius_um + self.sphere_roughness_um

    def smooth_gap_um(self, tip_gap_um):
        """Smooth-surface gap δ = ε + ε_s + ε_w (µm), what the hydrodynamics see."""
        return tip_gap_um + self.sphere_roughness_um + self.wall_roughness_um

    def equilibrium_tip_gap_um(self):
        """Tip gap (µm) where wall repulsion holds the buoyant weight (closed form)."""
        return forces.repulsion_equilibrium_gap(
            self.weight_pn, self.repulsion_force_scale_pn_um, self.repulsion_decay_per_um
        )

    def hydrodynamic_velocity_um_per_s(self):
        """V_H: velocity (µm/s) of a free sphere at its equilibrium height (docs/design/model.md).

        The reference for every state classification; it is evaluated at the gravity–repulsion
        equilibrium whether or not the scene enables those effects.
        """
        velocity, _ = hydrodynamics.free_motion(
            self.smooth_gap_um(self.equilibrium_tip_gap_um()),
            self.radius_um, self.viscosity, self.shear_rate_per_s,
        )
        return velocity


def make_parameters(values, dtype):
    """Parameters from a flat dict of code-unit floats (as built by `jaxad.scene`)."""
    scalar = lambda name: jnp.asarray(values[name], dtype)  # noqa: E731
    species = {
        name: SpeciesParameters(
            **{field: jnp.asarray(value, dtype) for field, value in fields.items()}
        )
        for name, fields in values["species"].items()
    }
    return Parameters(
        shear_rate_per_s=scalar("shear_rate_per_s"),
        viscosity=scalar("viscosity"),
        thermal_energy=jnp.asarray(thermal_energy(values["temperature_kelvin"]), dtype),
        radius_um=scalar("radius_um"),
        sphere_roughness_um=scalar("sphere_roughness_um"),
        wall_roughness_um=scalar("wall_roughness_um"),
        spring_constant=scalar("spring_constant"),
        rest_length_um=scalar("rest_length_um"),
        weight_pn=jnp.asarray(
            forces.buoyant_weight(values["radius_um"], values["density_difference_g_per_cm3"]),
            dtype,
        ),
        repulsion_force_scale_pn_um=scalar("repulsion_force_scale_pn_um"),
        repulsion_decay_per_um=scalar("repulsion_decay_per_um"),
        slip_encounter_length_um=scalar("slip_encounter_length_um"),
        slip_diffusivity_um2_per_s=scalar("slip_diffusivity_um2_per_s"),
        slip_rest_fraction=scalar("slip_rest_fraction"),
        tether_crossover_force_pn=scalar("tether_crossover_force_pn"),
        tether_viscosity_pn_s_per_um=scalar("tether_viscosity_pn_s_per_um"),
        species=species,
    )


class BondArrays(eqx.Module):
    """Fixed-capacity bond slots of one species (docs/design/algorithms.md, item 4), capacity C.

    - `active` (C,) bool; `wall_anchor_x`, `wall_anchor_y` (C,), µm relative to the sphere
      centre, and `extension_x`, `extension_y` (C,), µm from wall anchor to sphere anchor
      (`jaxad.physics.forces` explains the representation);
    - `hazard`, `hazard_compensation` (C,): the integrated off rate ∫k_r dt since formation,
      Kahan-compensated; `threshold` (C,): the Exp(1) hazard at which the bond breaks;
    - `age_steps` (C,) int32: steps since formation (age = age_steps · dt), for lifetime
      statistics; an integer, so that ages stay exact over any number of steps;
    - `formation_progress` (C,) or None: under smoothed kinetics, the formation hazard a bond
      has accumulated past its event's gap (`jaxad.step.SmoothedKinetics`); None (no array)
      in the exact mode;
    - `tether_length_um` (C,) or None: the membrane tether each bond has extruded from the cell
      (µm; its rest length is λ + ℓ), under the effect "tether_extraction"; None otherwise.
    """

    active: jax.Array
    wall_anchor_x: jax.Array
    wall_anchor_y: jax.Array
    extension_x: jax.Array
    extension_y: jax.Array
    hazard: jax.Array
    hazard_compensation: jax.Array
    threshold: jax.Array
    age_steps: jax.Array
    formation_progress: jax.Array | None = None
    tether_length_um: jax.Array | None = None

    @classmethod
    def empty(cls, capacity, dtype, smoothed=False, tethered=False):
        """`capacity` inactive slots; with `smoothed`, also their formation progress; with
        `tethered`, their tether lengths."""
        zeros = jnp.zeros((capacity,), dtype)
        return cls(
            active=jnp.zeros((capacity,), bool),
            wall_anchor_x=zeros, wall_anchor_y=zeros, extension_x=zeros, extension_y=zeros,
            hazard=zeros, hazard_compensation=zeros, threshold=jnp.ones((capacity,), dtype),
            age_steps=jnp.zeros((capacity,), jnp.int32),
            formation_progress=zeros if smoothed else None,
            tether_length_um=zeros if tethered else None,
        )


class FormationClock(eqx.Module):
    """Formation of one species as an integrated hazard (docs/design/algorithms.md, items 1–2).

    The formation rate is integrated in `hazard` (Kahan-compensated); a bond forms each time it
    passes the next event's Exp(1) gap, which is then subtracted. `event_count` numbers the
    events since the start: event i's uniforms come from `fold_in(species key, i)`, so a run's
    randomness does not depend on batch size, capacity or chunk length. `events` (S, 5) holds the
    uniforms of events `events_start` … `events_start + S − 1`, drawn once per chunk.
    """

    hazard: jax.Array
    hazard_compensation: jax.Array
    event_count: jax.Array
    events_start: jax.Array
    events: jax.Array


class SpeciesReducers(eqx.Module):
    """Per-chunk sums for one species: bond-count sum and max, formations, breakages, lifetimes.

    `bond_steps` (int) is Σ bonds over steps; `lifetime_sum_s` Σ ages of the bonds that broke.
    """

    bond_steps: jax.Array
    max_bonds: jax.Array
    formations: jax.Array
    breakages: jax.Array
    lifetime_sum_s: jax.Array
    overflowed_formations: jax.Array


class Reducers(eqx.Module):
    """Per-chunk statistics accumulated on the fly (docs/design/algorithms.md, item 6); the host
    sums chunks.

    - `window_distance_um`, `window_steps`: the open pause window;
    - `windows`, `paused_windows`: closed windows and those slower than the pause threshold;
    - `pauses`: paused windows that follow a window that was not paused (or open the run):
      the number of pauses, each a run of consecutive paused windows; `last_window_paused`
      whether the last closed window was paused (kept across chunks with the open window);
    - `velocity_histogram` (B,): closed windows binned by window velocity / V_H on [0, 1.25);
      values outside land in the first or last bin;
    - `species`: name → `SpeciesReducers`.
    """

    window_distance_um: jax.Array
    window_steps: jax.Array
    windows: jax.Array
    paused_windows: jax.Array
    pauses: jax.Array
    last_window_paused: jax.Array
    velocity_histogram: jax.Array
    species: dict


class CellState(eqx.Module):
    """Everything that evolves for one cell. No hidden state: the step maps it to the next.

    - `step_index` (int32); `tip_gap_um` ε (µm), stored directly so float32 resolves it finely;
    - `distance_um`, `distance_compensation`: x travelled (µm), Kahan-compensated;
    - `bonds`, `formation`: name → `BondArrays`, `FormationClock`;
    - `flags` (int32): the error bitmask of `jaxad.step` (FLAG_* constants);
    - `first_nonfinite_step` (int32): the step at which the state or displacement first was
      NaN or infinite, −1 while it never was (`jaxad.step.first_nonfinite_step`);
    - `reducers`: this chunk's `Reducers`.
    """

    step_index: jax.Array
    tip_gap_um: jax.Array
    distance_um: jax.Array
    distance_compensation: jax.Array
    bonds: dict
    formation: dict
    flags: jax.Array
    first_nonfinite_step: jax.Array
    reducers: Reducers
