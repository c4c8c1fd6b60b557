"""Bond formation over the contact disk in closed form, and its exact sampler
(docs/design/algorithms.md, item 1).

Molecules get coordinates only when they bind (Hammer & Apte 1992). The free molecules of the
limiting side are spread at density ρ over the *contact disk*, the region where the local tip
separation s(r) is below the cutoff s_c = λ + |γ| + `CUTOFF_WIDTHS` · sqrt(kT/σ), beyond which
the Dembo on rate is below e^(−CUTOFF_WIDTHS²/2) = 4e-6 of its peak. With n_bound bonds of the
species whose wall anchors lie in the disk (`bonds_in_contact_disk`), the disk holds
n_free = ρ A_c − n_bound free molecules, each forming a bond at the Dembo rate k_f(s(r)) of a
vertical bond of length s(r). The total formation rate is

    rate = n_free · ⟨k_f⟩ = (ρ − n_bound / A_c) · ∫ k_f(s(r)) dA   (bonds/s, clipped at 0).

Geometry. In the Derjaguin (paraboloid) approximation s(r) = ε + r² / (2 a_tip), so
dA = 2π r dr = 2π a_tip ds and A_c = 2π a_tip (s_c − ε). Dembo's exponent
σ |s − λ| (γ − |s − λ|/2) / kT is a Gaussian of width w = sqrt(kT/σ) centred at λ + γ for s ≥ λ
and at λ − γ for s < λ, times exp(γ² / (2 w²)), so

    ∫ k_f dA = 2π a_tip · k_f0 · e^(γ²/2w²) · w sqrt(2π) · [ΔΦ_left + ΔΦ_right],

with ΔΦ the standard normal probability of each piece's interval. The paraboloid's relative
error in dA/ds is (s − ε)/a_tip ≤ 4e-3 for the default constants; the sampler places each new
bond at the exact spherical radius for its sampled s, so the bond's length is exactly s.

Sampling (exact in distribution): the count follows from the rate (the step integrates it as a
hazard, `jaxad.step`); then each new bond takes a piece with probability ∝ its mass, its
separation s by inverting that piece's normal CDF, and its polar angle uniformly. Every
inversion is done on the piece's lower tail (a piece above its centre is mirrored), so float32
keeps its accuracy far into the tails.

Units: µm, 1/s, pN/µm, pN·µm. These functions take uniforms; they hold no randomness policy.
"""

import functools
import math
from typing import NamedTuple

from jax.typing import ArrayLike
from jaxtyping import Bool, Float

from ..numerics import namespace, safe_sqrt

CUTOFF_WIDTHS = 5.0
"""Cutoff of the contact disk in Gaussian widths sqrt(kT/σ) beyond λ + |γ|."""


def _normal_cdf(x):
    if namespace(x).__name__ == "numpy":
        from scipy.special import ndtr
    else:
        from jax.scipy.special import ndtr
    return ndtr(x)


def _normal_quantile(p):
    if namespace(p).__name__ == "numpy":
        from scipy.special import ndtri

        return ndtri(p)
    return _jax_normal_quantile()(p)


QUANTILE_DERIVATIVE_MAX_EXPONENT = 40.0
"""Cap on x²/2 in the quantile's derivative dx/dp = sqrt(2π) exp(x²/2) (`_jax_normal_quantile`):
it binds only at |x| > 8.9, i.e. p < 2e-19, a piece of negligible mass or a quantile the
sampler's clip to [ε, s_c] discards; capped, the derivative stays finite (≤ 6e17), so a zero
cotangent there stays 0 instead of 0 × ∞ = NaN."""


@functools.cache
def _jax_normal_quantile():
    """JAX's `ndtri` with its derivative declared, dx/dp = 1/φ(x) = sqrt(2π) exp(x²/2).

    `jax.scipy.special.ndtri` is a piecewise rational approximation (Cephes' ndtri, via netlib) with
    no derivative rule, so JAX differentiated each of its three branches' polynomial ratios:
    dozens of divisions per formation event in every gradient step (docs/results/gradients.md). The
    declared derivative is the inverse function's, exact up to the approximation's own error
    (≈ 1e-7 relative). Values are `ndtri`'s, unchanged."""
    import jax
    import jax.numpy as jnp
    from jax.scipy.special import ndtri

    @jax.custom_jvp
    def quantile(p):
        return ndtri(p)

    @quantile.defjvp
    def quantile_jvp(primals, tangents):
        (p,), (tangent,) = primals, tangents
        x = ndtri(p)
        exponent = jnp.minimum(0.5 * x * x, QUANTILE_DERIVATIVE_MAX_EXPONENT)
        return x, math.sqrt(2.0 * math.pi) * jnp.exp(exponent) * tangent

    return quantile


def gaussian_width(spring_constant: ArrayLike, thermal_energy: ArrayLike) -> ArrayLike:
    """Width w = sqrt(kT/σ) of the on rate's Gaussian (0.2 nm for 100 dyn/cm at 298 K).

    Arguments: `spring_constant` σ (pN/µm); `thermal_energy` kT (pN·µm).
    Returns: w in µm."""
    return (thermal_energy / spring_constant) ** 0.5


def cutoff_separation(rest_length_um: ArrayLike, reactive_compliance_um: ArrayLike,
                      spring_constant: ArrayLike, thermal_energy: ArrayLike) -> ArrayLike:
    """Separation s_c at the rim of the contact disk: λ + |γ| + CUTOFF_WIDTHS · w.

    Arguments: `rest_length_um` λ (µm); `reactive_compliance_um` γ (µm); `spring_constant` σ
    (pN/µm); `thermal_energy` kT (pN·µm).
    Returns: s_c in µm."""
    xp = namespace(rest_length_um, reactive_compliance_um)
    return (
        rest_length_um
        + xp.abs(reactive_compliance_um)
        + CUTOFF_WIDTHS * gaussian_width(spring_constant, thermal_energy)
    )


def contact_disk_area(tip_gap_um: ArrayLike, tip_radius_um: ArrayLike, cutoff_um: ArrayLike
                      ) -> ArrayLike:
    """Area A_c = 2π a_tip (s_c − ε) of the contact disk.

    Arguments: `tip_gap_um` ε, `tip_radius_um` a_tip, `cutoff_um` s_c (µm).
    Returns: A_c in µm² (0 when ε ≥ s_c)."""
    xp = namespace(tip_gap_um, tip_radius_um, cutoff_um)
    return 2.0 * math.pi * tip_radius_um * xp.maximum(cutoff_um - tip_gap_um, 0.0)


def contact_disk_radius_squared(tip_gap_um: ArrayLike, tip_radius_um: ArrayLike,
                                cutoff_um: ArrayLike) -> ArrayLike:
    """Squared radius r_c² of the contact disk on the wall, where the tip sphere's local
    separation from the wall is below s_c: r_c² = h (2 a_tip − h), h = max(s_c − ε, 0).

    Arguments: `tip_gap_um` ε, `tip_radius_um` a_tip, `cutoff_um` s_c (µm).
    Returns: r_c² in µm²."""
    xp = namespace(tip_gap_um, tip_radius_um, cutoff_um)
    height = xp.maximum(cutoff_um - tip_gap_um, 0.0)
    return height * (2.0 * tip_radius_um - height)


def bonds_in_contact_disk(wall_anchor_x: Float[ArrayLike, "*batch slots"],
                          wall_anchor_y: Float[ArrayLike, "*batch slots"],
                          active: Bool[ArrayLike, "*batch slots"],
                          disk_radius_squared: ArrayLike) -> ArrayLike:
    """Number of active bonds whose wall anchors lie in the contact disk: the molecules they
    hold are not free to bind again (the classic algorithm tests the unbound molecules *in the
    contact area*, Hammer & Apte 1992). Bonds left behind a moving cell, or loaded bonds whose
    wall anchors trail the centre by more than r_c, do not deplete the disk.

    Arguments: `wall_anchor_x`, `wall_anchor_y` the wall anchors relative to the sphere centre
    (µm, (…, slots)); `active` the bound slots; `disk_radius_squared` r_c² (µm²).
    Returns: the count (an integer array of shape (…,))."""
    xp = namespace(wall_anchor_x, wall_anchor_y)
    inside = active & (wall_anchor_x**2 + wall_anchor_y**2 < disk_radius_squared)
    return xp.sum(inside, axis=-1)


class GaussianPieces(NamedTuple):
    """The on rate's two Gaussian pieces over [ε, s_c] at one gap; each field (…, 2), left
    piece (s < λ, centre λ − γ) first. `mirrored` pieces lie above their centre and are handled
    on their reflected lower tail; `cdf_lower` and `probability` are standard normal values on
    that tail; `width` is w = sqrt(kT/σ) (µm)."""

    lower: Float[ArrayLike, "*batch 2"]
    upper: Float[ArrayLike, "*batch 2"]
    centres: Float[ArrayLike, "*batch 2"]
    mirrored: Bool[ArrayLike, "*batch 2"]
    cdf_lower: Float[ArrayLike, "*batch 2"]
    probability: Float[ArrayLike, "*batch 2"]
    width: ArrayLike


def gaussian_pieces(tip_gap_um: ArrayLike, reactive_compliance_um: ArrayLike,
                    spring_constant: ArrayLike, rest_length_um: ArrayLike,
                    thermal_energy: ArrayLike) -> GaussianPieces:
    """`GaussianPieces` at tip gap ε: computed once per step and shared by the rate integral and
    the sampler (`formation_rate_integral`, `sample_separation` take it as `pieces`).

    Arguments: `tip_gap_um` ε (µm, shape (…)); `reactive_compliance_um` γ (µm);
    `spring_constant` σ (pN/µm); `rest_length_um` λ (µm); `thermal_energy` kT (pN·µm).
    Returns: the pieces, each field (…, 2)."""
    xp = namespace(tip_gap_um, rest_length_um)
    width_um = gaussian_width(spring_constant, thermal_energy)
    cutoff_um = cutoff_separation(rest_length_um, reactive_compliance_um, spring_constant,
                                  thermal_energy)
    lower_bounds = xp.stack(
        [tip_gap_um, xp.maximum(tip_gap_um, rest_length_um)], axis=-1
    )
    upper_bounds = xp.stack(
        [
            xp.minimum(rest_length_um, cutoff_um) * xp.ones_like(tip_gap_um),
            cutoff_um * xp.ones_like(tip_gap_um),
        ],
        axis=-1,
    )
    upper_bounds = xp.maximum(upper_bounds, lower_bounds)
    centres = xp.stack(
        [
            (rest_length_um - reactive_compliance_um) * xp.ones_like(tip_gap_um),
            (rest_length_um + reactive_compliance_um) * xp.ones_like(tip_gap_um),
        ],
        axis=-1,
    )
    standard_lower = (lower_bounds - centres) / width_um
    standard_upper = (upper_bounds - centres) / width_um
    mirrored = standard_lower + standard_upper > 0.0
    tail_lower = xp.where(mirrored, -standard_upper, standard_lower)
    tail_upper = xp.where(mirrored, -standard_lower, standard_upper)
    cdf_lower = _normal_cdf(tail_lower)
    probability = _normal_cdf(tail_upper) - cdf_lower
    return GaussianPieces(lower_bounds, upper_bounds, centres, mirrored, cdf_lower, probability,
                          width_um)


def formation_rate_integral(
    tip_gap_um: ArrayLike, tip_radius_um: ArrayLike, unstressed_on_rate_per_s: ArrayLike,
    reactive_compliance_um: ArrayLike, spring_constant: ArrayLike, rest_length_um: ArrayLike,
    thermal_energy: ArrayLike, pieces: GaussianPieces | None = None,
) -> ArrayLike:
    """∫ k_f dA over the contact disk in closed form (module docstring).

    Multiplied by a density of free molecules (1/µm²) it gives bonds formed per second.

    Arguments: `tip_gap_um` ε, `tip_radius_um` a_tip (µm); `unstressed_on_rate_per_s` k_f0
    (1/s); `reactive_compliance_um` γ (µm); `spring_constant` σ (pN/µm); `rest_length_um` λ
    (µm); `thermal_energy` kT (pN·µm); `pieces` the `gaussian_pieces` at this gap, if already
    computed.
    Returns: the integral in µm²/s.
    """
    xp = namespace(tip_gap_um, rest_length_um)
    if pieces is None:
        pieces = gaussian_pieces(tip_gap_um, reactive_compliance_um, spring_constant,
                                 rest_length_um, thermal_energy)
    width, probability = pieces.width, pieces.probability
    peak_factor = xp.exp(0.5 * (reactive_compliance_um / width) ** 2)
    return (
        2.0 * math.pi * tip_radius_um * unstressed_on_rate_per_s * peak_factor
        * width * math.sqrt(2.0 * math.pi) * probability.sum(axis=-1)
    )


def formation_rate(density_per_um2: ArrayLike, bound_count: ArrayLike,
                   rate_integral: ArrayLike, disk_area_um2: ArrayLike) -> ArrayLike:
    """Bonds formed per second, (ρ − n_bound / A_c) · ∫ k_f dA, clipped at 0 (module docstring).

    Arguments: `density_per_um2` ρ of the limiting side (1/µm²); `bound_count` the bonds that
    hold molecules of the disk (`bonds_in_contact_disk`; all of the species' bonds in the
    "all_bonds" reading); `rate_integral` from `formation_rate_integral` (µm²/s);
    `disk_area_um2` A_c (µm²).
    Returns: the rate in bonds/s (≥ 0).
    """
    xp = namespace(rate_integral, disk_area_um2)
    mean_rate_per_molecule = rate_integral / xp.maximum(disk_area_um2, 1e-30)
    return xp.maximum(density_per_um2 * rate_integral - bound_count * mean_rate_per_molecule, 0.0)


def swept_flux(density_per_um2: ArrayLike, disk_radius_squared: ArrayLike,
               slip_speed_um_per_s: ArrayLike) -> ArrayLike:
    """Wall molecules per second that enter the contact disk of a moving cell, ρ · 2 r_c · v:
    the disk's width across its motion times its speed over the wall, at the density of fresh
    molecules ahead of it.

    Arguments: `density_per_um2` ρ (1/µm²); `disk_radius_squared` r_c² (µm²);
    `slip_speed_um_per_s` v (µm/s).
    Returns: the flux in 1/s."""
    return density_per_um2 * 2.0 * safe_sqrt(disk_radius_squared) * slip_speed_um_per_s


def swept_capture_rate(rest_rate: ArrayLike, uncapped_rate: ArrayLike, flux: ArrayLike
                       ) -> ArrayLike:
    """Formation rate (1/s) of a moving cell when each molecule swept into its disk binds at
    most once: the rate at rest R₀ plus the slip-enhanced excess R − R₀ as captures of the
    swept flux F, R₀ + F · (1 − exp(−(R − R₀)/F)).

    A molecule that crosses the disk at speed v meets the on rate for a time ∝ 1/v, so its
    chance of binding is 1 − exp(−exposure), with exposure (R − R₀)/F averaged over the chords
    (the uniform-exposure approximation, an upper bound by Jensen's inequality). Slow
    reactions (R − R₀ ≪ F) are unchanged; fast ones bind every swept molecule and the rate is
    the flux, whatever k_f0 (docs/design/model.md, "Capture of swept molecules"). At rest
    (F = 0) the excess is 0 too, and the rate is R₀.

    Arguments: `rest_rate` R₀ and `uncapped_rate` R, the formation rates without and with the
    slip enhancement (1/s); `flux` F from `swept_flux` (1/s).
    Returns: the capped formation rate in 1/s.
    """
    xp = namespace(rest_rate, flux)
    excess = xp.maximum(uncapped_rate - rest_rate, 0.0)
    moving = flux > 0.0
    safe_flux = xp.where(moving, flux, 1.0)
    captured = xp.where(moving, -safe_flux * xp.expm1(-excess / safe_flux), 0.0)
    return rest_rate + captured


def sample_separation(
    piece_uniform: ArrayLike, position_uniform: ArrayLike, tip_gap_um: ArrayLike,
    reactive_compliance_um: ArrayLike, spring_constant: ArrayLike, rest_length_um: ArrayLike,
    thermal_energy: ArrayLike, pieces: GaussianPieces | None = None,
) -> ArrayLike:
    """Tip separation s of a new bond, distributed ∝ k_f(s) on [ε, s_c] (exact inversion).

    Arguments: `piece_uniform` chooses the Gaussian piece, `position_uniform` the place within
    it (both uniforms on [0, 1)); `tip_gap_um` ε (µm); `reactive_compliance_um` γ (µm);
    `spring_constant` σ (pN/µm); `rest_length_um` λ (µm); `thermal_energy` kT (pN·µm);
    `pieces` the `gaussian_pieces` at this gap, if already computed.
    Returns: s in µm, in [ε, s_c].
    """
    xp = namespace(tip_gap_um, piece_uniform)
    if pieces is None:
        pieces = gaussian_pieces(tip_gap_um, reactive_compliance_um, spring_constant,
                                 rest_length_um, thermal_energy)
    lower, upper, centres, mirrored, cdf_lower, probability, width = pieces
    total = xp.maximum(probability.sum(axis=-1), 1e-37)
    choose_right = piece_uniform * total >= probability[..., 0]
    pick = lambda values: xp.where(choose_right, values[..., 1], values[..., 0])  # noqa: E731
    quantile = _normal_quantile(pick(cdf_lower) + position_uniform * pick(probability))
    separation = pick(centres) + xp.where(pick(mirrored), -1.0, 1.0) * width * quantile
    return xp.clip(separation, pick(lower), pick(upper))


def anchor_from_separation(separation_um: ArrayLike, tip_gap_um: ArrayLike,
                           tip_radius_um: ArrayLike, angle_uniform: ArrayLike
                           ) -> tuple[ArrayLike, ArrayLike]:
    """Position relative to the centre of the anchors of a vertical bond of length s.

    The anchor sits where the tip sphere's height above its lowest point, a_tip − sqrt(a_tip²
    − r²), equals s − ε: r² = (s − ε)(2 a_tip − (s − ε)). Its polar angle is 2π·`angle_uniform`.
    A separation clipped to the gap (s = ε) gives r = 0 with a finite derivative (`safe_sqrt`).

    Arguments: `separation_um` s, `tip_gap_um` ε, `tip_radius_um` a_tip (µm); `angle_uniform` a
    uniform on [0, 1).
    Returns: `(x, y)` in µm.
    """
    xp = namespace(separation_um, angle_uniform)
    height = xp.maximum(separation_um - tip_gap_um, 0.0)
    radius = safe_sqrt(height * (2.0 * tip_radius_um - height))
    angle = 2.0 * math.pi * angle_uniform
    return radius * xp.cos(angle), radius * xp.sin(angle)

