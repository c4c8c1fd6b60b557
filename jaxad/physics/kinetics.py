"""Bond kinetics: Bell's off rate and Dembo's on rate (pure functions).

Units: lengths µm, forces pN, spring constants pN/µm, energies pN·µm, rates 1/s.
"""

from jax.typing import ArrayLike

from ..numerics import namespace


def bell_off_rate(unstressed_off_rate_per_s: ArrayLike, reactive_compliance_um: ArrayLike,
                  force_pn: ArrayLike, thermal_energy: ArrayLike,
                  max_exponent: float | None = None) -> ArrayLike:
    """Off rate k_r = k_r0 · exp(γ |F| / kT) (Bell 1978, Science 200:618).

    A 100 pN bond with γ = 0.39 Å at 298 K breaks e^0.95 times faster than at rest.

    Arguments: `unstressed_off_rate_per_s` k_r0 (1/s); `reactive_compliance_um` γ (µm;
    0.39 Å = 3.9e-5 µm); `force_pn` the bond tension F (pN; its magnitude is used: compressed
    bonds are also pushed apart); `thermal_energy` kT (pN·µm); `max_exponent`, if given, a cap
    on γ|F|/kT (dimensionless; the step caps it below float32's exp overflow).
    Returns: k_r in 1/s, in the broadcast shape of the arguments.
    """
    xp = namespace(force_pn, reactive_compliance_um)
    exponent = (reactive_compliance_um / thermal_energy) * xp.abs(force_pn)
    if max_exponent is not None:
        exponent = xp.minimum(exponent, max_exponent)
    return unstressed_off_rate_per_s * xp.exp(exponent)


def dembo_on_rate(
    unstressed_on_rate_per_s: ArrayLike, reactive_compliance_um: ArrayLike,
    spring_constant: ArrayLike, rest_length_um: ArrayLike, bond_length_um: ArrayLike,
    thermal_energy: ArrayLike,
) -> ArrayLike:
    """On rate of a candidate bond of length L (Dembo et al. 1988, Proc R Soc B 234:55).

    k_f = k_f0 · exp[σ |L − λ| (γ − |L − λ| / 2) / kT], as in Hammer & Apte (1992, Biophys J
    63:35) and Chang, Tees & Hammer (2000, PNAS 97:11262). The exponent is quadratic in L − λ,
    so k_f is a Gaussian in L of width sqrt(kT/σ) ≈ 0.2 nm, split at λ and shifted by ±γ;
    `jaxad.physics.formation` integrates it in closed form.

    Arguments: `unstressed_on_rate_per_s` k_f0 (1/s); `reactive_compliance_um` γ (µm);
    `spring_constant` σ (pN/µm); `rest_length_um` λ (µm); `bond_length_um` L (µm);
    `thermal_energy` kT (pN·µm).
    Returns: k_f in 1/s, in the broadcast shape of the arguments.
    """
    xp = namespace(bond_length_um, rest_length_um)
    stretch = xp.abs(bond_length_um - rest_length_um)
    return unstressed_on_rate_per_s * xp.exp(
        spring_constant * stretch * (reactive_compliance_um - 0.5 * stretch) / thermal_energy
    )


SLIP_FORMS = ("one_plus_peclet", "peclet", "saturating", "in_series")
"""Forms of the slip-dependent on-rate factor (`slip_on_rate_factor`)."""


def slip_on_rate_factor(slip_speed_um_per_s: ArrayLike, encounter_length_um: ArrayLike,
                        diffusivity_um2_per_s: ArrayLike, form: str = "one_plus_peclet",
                        max_enhancement: ArrayLike | None = None,
                        rest_fraction: ArrayLike = 1.0,
                        on_rate_per_s: ArrayLike | None = None) -> ArrayLike:
    """Enhancement of the on rate by relative motion of the surfaces, dimensionless: the
    factor that multiplies k_f0.

    Chang & Hammer (1999, Biophys J 76:1280) showed that sliding of one reactive surface past
    the other raises the forward rate of surface-tethered reactants, linearly in the Péclet
    number Pe = |v| ℓ / D at small Pe, with |v| = `slip_speed_um_per_s` the speed of the
    sphere's contact point relative to the wall, ℓ = `encounter_length_um` the encounter
    (reaction) length and D = `diffusivity_um2_per_s` the relative lateral diffusivity of the
    tethered reactants. `form` (static) chooses the reading (docs/design/model.md); ε is
    `rest_fraction`, E `max_enhancement`:

    - "one_plus_peclet": ε + Pe, the first-order form (a diffusive floor plus convection);
    - "peclet": Pe, the source's "proportional to the relative velocity" (no rate at rest);
    - "saturating": E (ε + Pe) / (E + Pe), transport and reaction in series with a reaction
      rate that does not depend on the species: linear at small Pe and bounded by E at large
      Pe, where binding becomes reaction-limited (the two-step encounter-complex picture of
      Bell 1978, Science 200:618; Chang & Hammer 1999 found the enhancement sub-linear beyond
      Pe ≈ 1);
    - "in_series": the same two steps with the species' own reaction rate. Encounters happen
      at the transport rate k_t = (D/ℓ²)(ε + Pe) = ε D/ℓ² + |v|/ℓ (diffusion across the
      encounter length plus convection over it), the encounter complex reacts at the intrinsic
      rate k_in = E · k_f0 (`on_rate_per_s` is k_f0), and the forward rate is
      k_in k_t / (k_in + k_t): the factor is E k_t / (E k_f0 + k_t). A fast reaction is
      transport-limited (its rate at rest, ≈ ε D/ℓ², hardly depends on k_f0) and convection
      raises it up to E k_f0; a slow one is reaction-limited and gains little from motion.

    `rest_fraction` ε (0–1) weighs the diffusive encounter rate beside convection's: 1 is the
    first-order form's own floor; below 1 a cell at rest forms bonds more slowly
    (docs/design/model.md, "Formation at rest").

    Arguments: `slip_speed_um_per_s` |v| (µm/s); `encounter_length_um` ℓ (µm);
    `diffusivity_um2_per_s` D (µm²/s); `form` one of `SLIP_FORMS` (static); `max_enhancement` E
    (dimensionless; "saturating" and "in_series" only); `rest_fraction` ε (dimensionless);
    `on_rate_per_s` k_f0 (1/s; "in_series" only).
    Returns: the dimensionless factor, in the broadcast shape of the arguments.
    Raises: ValueError for a `form` not in `SLIP_FORMS`.
    """
    peclet = slip_speed_um_per_s * encounter_length_um / diffusivity_um2_per_s
    if form == "one_plus_peclet":
        return rest_fraction + peclet
    if form == "peclet":
        return peclet
    if form == "saturating":
        return max_enhancement * (rest_fraction + peclet) / (max_enhancement + peclet)
    if form == "in_series":
        transport = diffusivity_um2_per_s / encounter_length_um**2 * (rest_fraction + peclet)
        return max_enhancement * transport / (max_enhancement * on_rate_per_s + transport)
    raise ValueError(f"slip form {form!r} is not one of {SLIP_FORMS}")
