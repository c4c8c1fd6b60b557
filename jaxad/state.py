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

from . import units
from .parameters import NONNEGATIVE, POSITIVE, build, parameter
from .physics import forces, hydrodynamics
from .units import ANGSTROM, DYN_PER_CM, NANOMETRE, POISE

SPECIES = ("selectin", "integrin")
"""The receptor–ligand pairs jaxad knows: selectin–sLeˣ (rolling) and β2 integrin–ICAM-1."""

EVENT_FIELDS = 5
"""Uniforms drawn per formation event: hazard gap before it, piece, position, angle, lifetime."""

RUNTIME_SETTINGS = ("pause_threshold_um_per_s", "smoothing_temperature")
"""The `Parameters` leaves that are settings rather than physical parameters (runtime values so
that changing them compiles nothing; they were `jaxad.scene.StaticConfig` fields before)."""


class SpeciesParameters(eqx.Module):
    """Kinetic, mechanical and density parameters of one receptor–ligand pair
    (docs/design/model.md), in code units; each field declares its scene key in
    `[species.NAME]` (`jaxad.parameters`).

    - densities in molecules/µm² (the limiting side, chosen per species in the scene, sets the
      free-molecule density of the formation rate; the other side is in excess);
    - `unstressed_off_rate_per_s` k_r0 (1/s), `reactive_compliance_um` γ (µm),
      `unstressed_on_rate_per_s` k_f0 (1/s);
    - `bond_spring_constant` (pN/µm): the stiffness of the bond's force law σ(L − λ), the
      complex with its linkers. Dembo et al. (1988) distinguish it from the transition-state
      stiffness σ_ts of the on rate (`Parameters.spring_constant`); docs/design/model.md. Its
      default comes from the preset (`jaxad.presets.PRESETS`);
    - `reach_area_um2` (µm²): the area within which one limiting molecule finds partners of
      the excess side, used only by the "per_pair" on-rate convention (docs/design/model.md);
      its default π λ² = 1257 nm² is a disk of one rest length's radius;
    - `max_enhancement` E (dimensionless): the slip factor's bound ("saturating") or the ratio
      of the intrinsic reaction rate to k_f0 ("in_series"; `jaxad.physics.kinetics`).

    The non-limiting side is in excess (1000/µm²) unless a scene says otherwise.
    """

    wall_density_per_um2: jax.Array = parameter(
        "species.NAME.wall_density_per_um2", None, high=1e6, unit="1/µm²", **NONNEGATIVE,
        code_unit="1/µm²", doc="ligand density on the wall",
        species_defaults={"selectin": 10.0, "integrin": 4.0})
    cell_density_per_um2: jax.Array = parameter(
        "species.NAME.cell_density_per_um2", None, high=1e6, unit="1/µm²", **NONNEGATIVE,
        code_unit="1/µm²", doc="receptor density on the cell",
        species_defaults={"selectin": 1000.0, "integrin": 1000.0})
    unstressed_off_rate_per_s: jax.Array = parameter(
        "species.NAME.kr0_per_s", None, high=1e6, unit="1/s", **POSITIVE, code_unit="1/s",
        doc="unstressed off rate k_r0", species_defaults={"selectin": 2.4, "integrin": 0.1})
    reactive_compliance_um: jax.Array = parameter(
        "species.NAME.gamma_angstrom", None, high=100.0, unit="Å", **NONNEGATIVE,
        scale=ANGSTROM, code_unit="µm", doc="reactive compliance γ",
        species_defaults={"selectin": 0.39, "integrin": 0.39})
    unstressed_on_rate_per_s: jax.Array = parameter(
        "species.NAME.kf0_per_s", None, high=1e8, unit="1/s", **NONNEGATIVE, code_unit="1/s",
        doc="unstressed on rate k_f0", species_defaults={"selectin": 84.0, "integrin": 1000.0})
    bond_spring_constant: jax.Array = parameter(
        "species.NAME.bond_stiffness_dyn_per_cm", None, high=1e5, unit="dyn/cm", **POSITIVE,
        scale=DYN_PER_CM, code_unit="pN/µm", doc="force-law stiffness of the bond")
    reach_area_um2: jax.Array = parameter(
        "species.NAME.reach_area_nm2", None, high=1e6, unit="nm²", **POSITIVE,
        scale=NANOMETRE**2, code_unit="µm²",
        doc="area holding a molecule's partners (per_pair on rate)",
        species_defaults={"selectin": 1256.6, "integrin": 1256.6})
    max_enhancement: jax.Array = parameter(
        "species.NAME.max_enhancement", None, low=1.0, high=1e6, low_open=True, unit="",
        doc="E: the bound of the saturating slip factor, or the intrinsic reaction rate over "
            "k_f0 (in_series); absent: slip_on_rate.max_enhancement",
        shared=("slip_on_rate.max_enhancement", 20.0,
                "E of every species that sets none (species.NAME.max_enhancement)"))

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
    """Physical parameters of one simulated cell, all dynamic arrays (scalars per cell), in
    code units; each field declares its scene key, default, range and conversion
    (`jaxad.parameters`; `jaxad scene-keys` prints them).

    - `shear_rate_per_s` G (1/s); `viscosity` μ (pN·s/µm²); `thermal_energy` kT (pN·µm);
    - `radius_um` a; `sphere_roughness_um` ε_s and `wall_roughness_um` ε_w (bump heights, µm);
    - `weight_pn`, the buoyant weight (pN) of the sphere's density difference, used when the
      scene enables gravity;
    - `spring_constant` σ_ts (pN/µm), the transition-state stiffness in Dembo's on rate (the
      width sqrt(kT/σ_ts) of the formation annulus), and `rest_length_um` λ of every bond; the
      force law's stiffness is per species (`SpeciesParameters.bond_spring_constant`);
    - `repulsion_force_scale_pn_um` F0 (pN·µm) and `repulsion_decay_per_um` τ (1/µm);
    - `slip_encounter_length_um` ℓ, `slip_diffusivity_um2_per_s` D and `slip_rest_fraction` ε
      of the slip-dependent on rate (used when enabled; its E is per species);
    - `tether_crossover_force_pn` f_c (pN) and `tether_viscosity_pn_s_per_um` η (pN·s/µm)
      of membrane-tether extraction (`jaxad.physics.forces.tether_extension`; used when the
      scene enables "tether_extraction");
    - two runtime settings that are no physical parameter but must not recompile the step when
      they change, so they are leaves here rather than in `jaxad.scene.StaticConfig` (neither
      fittable): `pause_threshold_um_per_s` (µm/s), the window velocity below which a cell is
      paused (`[analysis]`), and `smoothing_temperature` T (units of integrated hazard), the
      temperature of smoothed kinetics (`[scene]`, `jaxad.kinetics_modes.kinetics_for`);
    - `species`: name → `SpeciesParameters`, only for the species the scene simulates.

    The declarations' order is that of a scene's values (`jaxad.scene.Scene.values`), which a
    sweep's hash covers: add a field at the end of its group.
    """

    shear_rate_per_s: jax.Array = parameter(
        "flow.shear_rate_per_s", 100.0, high=1e5, unit="1/s", **POSITIVE, code_unit="1/s",
        doc="wall shear rate G (V_H ∝ G: at 0 no state is defined)")
    viscosity: jax.Array = parameter(
        "flow.viscosity_poise", 0.01, high=10.0, unit="P", **POSITIVE, scale=POISE,
        code_unit="pN·s/µm²", doc="viscosity μ")
    thermal_energy: jax.Array = parameter(
        "flow.temperature_kelvin", 298.0, high=400.0, unit="K", **POSITIVE,
        value="temperature_kelvin", derive=units.thermal_energy, inputs=("temperature_kelvin",),
        code_unit="pN·µm", doc="temperature T")
    radius_um: jax.Array = parameter(
        "cell.radius_um", 5.0, high=100.0, unit="µm", **POSITIVE, code_unit="µm",
        doc="sphere radius a")
    sphere_roughness_um: jax.Array = parameter(
        "cell.roughness_nm", 175.0, high=1000.0, unit="nm", **NONNEGATIVE, scale=NANOMETRE,
        code_unit="µm", doc="sphere bump height ε_s")
    wall_roughness_um: jax.Array = parameter(
        "wall.roughness_nm", 50.0, high=1000.0, unit="nm", **NONNEGATIVE, scale=NANOMETRE,
        code_unit="µm", doc="wall bump height ε_w")
    weight_pn: jax.Array = parameter(
        "cell.density_difference_g_per_cm3", 0.05, high=10.0, unit="g/cm³", **POSITIVE,
        value="density_difference_g_per_cm3", derive=forces.buoyant_weight,
        inputs=("radius_um", "density_difference_g_per_cm3"), field_low=0.0,
        field_low_open=False, code_unit="pN",
        doc="Δρ (gravity; the start gap and V_H need a weight, so never 0)")
    spring_constant: jax.Array = parameter(
        "bonds.spring_constant_dyn_per_cm", 100.0, high=1e5, unit="dyn/cm", **POSITIVE,
        scale=DYN_PER_CM, code_unit="pN/µm",
        doc="σ_ts of Dembo's on rate (and the force law's stiffness in the literal preset)")
    rest_length_um: jax.Array = parameter(
        "bonds.rest_length_nm", 20.0, high=1000.0, unit="nm", **POSITIVE, scale=NANOMETRE,
        code_unit="µm", doc="λ")
    repulsion_force_scale_pn_um: jax.Array = parameter(
        "repulsion.force_scale_pn_um", 0.05, high=1e13, unit="pN·µm", **POSITIVE,
        code_unit="pN·µm", doc="F0 (docs/design/model.md)")
    repulsion_decay_per_um: jax.Array = parameter(
        "repulsion.decay_length_angstrom", 5.0, low=0.1, high=1e3, unit="Å", scale=ANGSTROM,
        inverse=True, code_unit="1/µm", doc="1/τ")
    slip_encounter_length_um: jax.Array = parameter(
        "slip_on_rate.encounter_length_nm", 10.0, high=1e4, unit="nm", **POSITIVE,
        scale=NANOMETRE, code_unit="µm", doc="ℓ in Pe = |v| ℓ / D")
    slip_diffusivity_um2_per_s: jax.Array = parameter(
        "slip_on_rate.diffusivity_um2_per_s", 0.003, high=1e4, unit="µm²/s", **POSITIVE,
        code_unit="µm²/s", doc="D in Pe = |v| ℓ / D")
    slip_rest_fraction: jax.Array = parameter(
        "slip_on_rate.rest_fraction", 1.0, low=0.0, high=1.0, unit="",
        doc="ε: the slip factor at rest (share of k_f0 a cell at rest keeps)")
    tether_crossover_force_pn: jax.Array = parameter(
        "tether_extraction.crossover_force_pn", 45.0, high=1e4, unit="pN", **POSITIVE,
        code_unit="pN", doc="f_c: force above which a bond extrudes a tether")
    tether_viscosity_pn_s_per_um: jax.Array = parameter(
        "tether_extraction.effective_viscosity_pn_s_per_um", 11.0, high=1e6, unit="pN·s/µm",
        **POSITIVE, code_unit="pN·s/µm", doc="η in F = f_c + η × tether growth speed")
    pause_threshold_um_per_s: jax.Array = parameter(
        "analysis.pause_threshold_um_per_s", 1.0, high=1e5, unit="µm/s", **NONNEGATIVE,
        code_unit="µm/s", fittable=False, doc="window velocity below which a cell is paused")
    smoothing_temperature: jax.Array = parameter(
        "scene.smoothing_temperature", 0.1, high=10.0, unit="", **POSITIVE, fittable=False,
        doc="T of smoothed kinetics (units of integrated hazard)")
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
    """Parameters from a flat dict of code-unit floats (as built by `jaxad.scene`: the
    declared values, and under "species" each species' values), every leaf of `dtype`."""
    species = {name: build(SpeciesParameters, fields, dtype)
               for name, fields in values["species"].items()}
    return build(Parameters, values, dtype, species=species)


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
      has accumulated past its event's gap (`jaxad.kinetics_modes.SmoothedKinetics`); None
      (no array) in the exact mode;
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
