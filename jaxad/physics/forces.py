"""Forces and torques on the sphere: bonds, wall repulsion, gravity (pure functions).

Geometry (docs/design/model.md). The wall is z = 0; the sphere has radius a and smooth-surface gap
δ. Bonds and repulsion act between roughness-bump tips: the sphere's tips lie on a sphere of radius
a_tip = a + ε_sphere about the centre, the wall's on the plane z = ε_wall, and their separation at
the closest point is the *tip gap* ε = δ − ε_sphere − ε_wall.

Bond anchors are stored in relative coordinates (docs/design/algorithms.md, item 5):
- `wall_anchor_x`, `wall_anchor_y`: the wall anchor's x, y relative to the sphere centre;
- `extension_x`, `extension_y`: the sphere-side anchor's x, y minus the wall anchor's, the
  bond's horizontal extent (zero when it forms vertically).
The sphere anchor, at p_xy = wall anchor + extension, lies on the lower hemisphere of the
tip sphere, so its height above the sphere's lowest tip is u = ρ² / (a_tip + sqrt(a_tip² − ρ²)),
ρ² = |p_xy|² (the cancellation-free form of a_tip − sqrt(a_tip² − ρ²)). The bond vector from
wall anchor to sphere anchor is then d = (extension_x, extension_y, ε + u). Every component is
a small number, and the extension is updated by the anchor's motion *relative to the wall*, so
float32 resolves a bond's stretch to ~1e-7 of its length even when the cell's per-step motion is
below float32's spacing of the anchors' positions (a firmly adherent cell at dt = 1e-7 s).

Units: µm, pN, pN·µm, pN/µm.
"""

from typing import NamedTuple

from jax.typing import ArrayLike
from jaxtyping import Bool, Float

from ..numerics import namespace, safe_sqrt, sums_over_last_axis
from ..units import G_PER_CM3_TIMES_GRAVITY


class BondGeometry(NamedTuple):
    """Geometry of a set of bond slots, each component an array over slots (µm).

    `anchor` (p_x, p_y, p_z): sphere anchors relative to the centre (|p| = a_tip);
    `vector` (d_x, d_y, d_z): from wall anchor to sphere anchor; `length` |d|.
    Components are kept as separate arrays (structure of arrays): under `vmap` every operation
    then runs over contiguous slot arrays.
    """

    anchor: tuple[ArrayLike, ArrayLike, ArrayLike]
    vector: tuple[ArrayLike, ArrayLike, ArrayLike]
    length: Float[ArrayLike, "*batch slots"]


def anchor_height(anchor_x: ArrayLike, anchor_y: ArrayLike, tip_radius_um: ArrayLike
                  ) -> ArrayLike:
    """Height u (µm) of a lower-hemisphere anchor above the sphere's lowest tip point.

    An anchor at or beyond the tip sphere's rim (ρ ≥ a_tip: the stale anchor of a freed slot,
    which keeps moving with the sphere) sits at u = a_tip, with a finite derivative
    (`safe_sqrt`).

    Arguments: `anchor_x`, `anchor_y` the anchor's horizontal position relative to the centre
    (µm, any shape); `tip_radius_um` a_tip (µm).
    Returns: u = ρ² / (a_tip + sqrt(a_tip² − ρ²)) in µm, ρ² = x² + y² clipped at a_tip², in
    the arguments' shape and namespace."""
    xp = namespace(anchor_x, anchor_y)
    radial_squared = xp.minimum(anchor_x**2 + anchor_y**2, tip_radius_um**2)
    return radial_squared / (tip_radius_um + safe_sqrt(tip_radius_um**2 - radial_squared))


def bond_geometry(wall_anchor_x: ArrayLike, wall_anchor_y: ArrayLike, extension_x: ArrayLike,
                  extension_y: ArrayLike, tip_gap_um: ArrayLike, tip_radius_um: ArrayLike
                  ) -> BondGeometry:
    """`BondGeometry` of slots from their wall anchors and extensions (module docstring).

    Arguments: `wall_anchor_x`, `wall_anchor_y` the wall anchors relative to the sphere centre
    and `extension_x`, `extension_y` the bonds' horizontal extents (µm, (…, slots)); `tip_gap_um`
    ε and `tip_radius_um` a_tip (µm, broadcast against the slots).
    Returns: the slots' `BondGeometry` (µm)."""
    xp = namespace(wall_anchor_x, extension_x)
    anchor_x = wall_anchor_x + extension_x
    anchor_y = wall_anchor_y + extension_y
    height = anchor_height(anchor_x, anchor_y, tip_radius_um)
    vertical = tip_gap_um + height
    length = xp.sqrt(extension_x**2 + extension_y**2 + vertical**2)
    return BondGeometry(
        anchor=(anchor_x, anchor_y, height - tip_radius_um),
        vector=(extension_x, extension_y, vertical),
        length=length,
    )


def bond_tension(bond_length_um: ArrayLike, spring_constant: ArrayLike,
                 rest_length_um: ArrayLike) -> ArrayLike:
    """Tension σ (L − λ) of a Hookean bond in pN (negative when compressed).

    Linear spring of Bell (1978) and Hammer & Apte (1992).

    Arguments: `bond_length_um` L (µm); `spring_constant` σ (pN/µm); `rest_length_um` λ (µm).
    Returns: the tension in pN, in the broadcast shape of the arguments.
    """
    return spring_constant * (bond_length_um - rest_length_um)


def tether_extension(tether_length_um: ArrayLike, tension_pn: ArrayLike,
                     spring_constant: ArrayLike, crossover_force_pn: ArrayLike,
                     effective_viscosity_pn_s_per_um: ArrayLike, dt_s: ArrayLike) -> ArrayLike:
    """Tether length (µm) after one step of a bond whose cell-side anchor can be extruded into
    a membrane tether (effect `tether_extraction`, docs/design/model.md).

    The bond (force law σ, `spring_constant` pN/µm) is in series with a membrane tether of length
    ℓ, so the bond's rest length is λ + ℓ. Above the crossover force f_c the tether is extruded
    at the velocity that the force in excess drives through its effective viscosity η,
    F = f_c + η dℓ/dt (the threshold-plus-viscosity law of neutrophil tether extraction, Shao &
    Hochmuth 1996, Biophys J 71:2892; Shao, Ting-Beall & Hochmuth 1998, PNAS 95:6797); below it
    the tether holds its length. The step is implicit in the force's drop as ℓ grows,
    Δℓ = dt (F − f_c) / (η + σ dt), so it is stable at any dt. A tether never pushes: a
    compressed bond (F < 0) takes up its slack by retracting the tether, ℓ → max(ℓ + F/σ, 0),
    which leaves a bare bond's behaviour (ℓ = 0) unchanged.

    Arguments: `tether_length_um` ℓ at the step's start (µm); `tension_pn` F (pN), the step's
    start tension; `spring_constant` σ (pN/µm); `crossover_force_pn` f_c (pN);
    `effective_viscosity_pn_s_per_um` η (pN·s/µm); `dt_s` the time step (s).
    Returns: the tether length ℓ (µm, ≥ 0) at the step's end."""
    xp = namespace(tether_length_um, tension_pn)
    extruded = dt_s * (tension_pn - crossover_force_pn) / (
        effective_viscosity_pn_s_per_um + spring_constant * dt_s)
    change = xp.where(tension_pn > crossover_force_pn, extruded,
                      xp.minimum(tension_pn, 0.0) / spring_constant)
    return xp.maximum(tether_length_um + change, 0.0)


def cross(a: tuple[ArrayLike, ArrayLike, ArrayLike], b: tuple[ArrayLike, ArrayLike, ArrayLike]
          ) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
    """Cross product of two 3-vectors given as tuples of component arrays.

    Arguments: `a`, `b` the vectors' (x, y, z) components (any unit, broadcastable shapes).
    Returns: a × b as a tuple of three component arrays (the product of the units)."""
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def _bond_forces(geometry, active, spring_constant, rest_length_um):
    xp = namespace(geometry.length)
    safe_length = xp.where(active, geometry.length, rest_length_um)
    inverse_length = 1.0 / safe_length  # one division per slot, reused
    direction = tuple(component * inverse_length for component in geometry.vector)
    tension = xp.where(active, bond_tension(safe_length, spring_constant, rest_length_um), 0.0)
    force = tuple(-tension * component for component in direction)
    torque = cross(geometry.anchor, force)
    return (*force, *torque), tension, direction, inverse_length


def bond_load(geometry: BondGeometry, active: Bool[ArrayLike, "*batch slots"],
              spring_constant: ArrayLike, rest_length_um: ArrayLike
              ) -> tuple[Float[ArrayLike, "*batch 6"], Float[ArrayLike, "*batch slots"]]:
    """Generalized force of a set of bonds on the sphere and their tensions: each bond pulls
    its sphere anchor towards its wall anchor with F = −σ (L − λ) d/L and torque p × F about
    the centre (Hammer & Apte 1992). For explicit Euler, which needs no stiffness
    (`jaxad.reference`).

    Arguments: `geometry` a `BondGeometry` over C slots; `active` (C,) mask of bound slots;
    `spring_constant` σ (pN/µm); `rest_length_um` λ (µm).
    Returns: `(load (6,), tension (C,))`: the force (pN) and torque (pN·µm) components, and
    the tensions in pN (0 in empty slots)."""
    generalized_force, tension, _, _ = _bond_forces(geometry, active, spring_constant,
                                                    rest_length_um)
    xp = namespace(geometry.length)
    return xp.stack(sums_over_last_axis(generalized_force), axis=-1), tension


def bond_load_and_stiffness(
    geometry: BondGeometry, active: Bool[ArrayLike, "*batch slots"], spring_constant: ArrayLike,
    rest_length_um: ArrayLike,
) -> tuple[Float[ArrayLike, "*batch 6"], Float[ArrayLike, "*batch 6 6"],
           Float[ArrayLike, "*batch slots"]]:
    """Generalized force of a set of bonds on the sphere, and its 6×6 stiffness.

    Arguments: `geometry` a `BondGeometry` over C slots, `active` (C,) mask, σ
    `spring_constant` (pN/µm), λ `rest_length_um` (µm).

    Each bond pulls its sphere anchor towards its wall anchor with force F = −σ (L − λ) d/L and
    torque p × F about the centre (Hammer & Apte 1992). In generalized coordinates
    q = (x, y, z, θx, θy, θz) a displacement dq moves the anchor by J dq, J = [I, −[p]×], so the
    load is Q = Σ Jᵀ F (pN and pN·µm) and its Jacobian is K = ∂Q/∂q = −Σ Jᵀ S J with
    S = σ [c (I − n nᵀ) + n nᵀ], n = d/L, c = 1 − λ/L, which expands to
    Jᵀ S J = σ [c JᵀJ + (1 − c) g gᵀ], g = (n, p × n), JᵀJ = [[I, −[p]×], [[p]×, |p|² I − p pᵀ]].
    Two approximations keep K symmetric negative semi-definite, so that the implicit system
    stays symmetric positive definite: c is clipped at 0 (the negative transverse stiffness of
    compressed bonds is dropped) and the geometric term ∂(p×F)/∂θ at fixed F, of relative size
    |F|/(σ a) ≲ 1e-3, is left out.

    Returns: `(load (6,), stiffness (6, 6), tension (C,))`: load in pN and pN·µm, stiffness in
    pN/µm, pN and pN·µm by block, tension in pN (0 in empty slots).
    """
    xp = namespace(geometry.length)
    generalized_force, tension, direction, inverse_length = _bond_forces(
        geometry, active, spring_constant, rest_length_um)
    weight = xp.where(active, spring_constant, 0.0)
    transverse = weight * xp.maximum(1.0 - rest_length_um * inverse_length, 0.0)
    axial = weight - transverse
    generalized = (*direction, *cross(geometry.anchor, direction))
    position = geometry.anchor
    # every sum over the slots in one pass (`sums_over_last_axis`): the 6 load components,
    # 21 axial products, the transverse weight and its 3 first and 6 second moments of the
    # anchor positions
    axial_pairs = [(a, b) for a in range(6) for b in range(a, 6)]
    position_pairs = [(i, j) for i in range(3) for j in range(i, 3)]
    sums = iter(sums_over_last_axis(
        list(generalized_force)
        + [axial * generalized[a] * generalized[b] for a, b in axial_pairs]
        + [transverse] + [transverse * position[i] for i in range(3)]
        + [transverse * position[i] * position[j] for i, j in position_pairs]))
    load = xp.stack([next(sums) for _ in range(6)], axis=-1)
    axial_part = [[None] * 6 for _ in range(6)]
    for a, b in axial_pairs:
        axial_part[a][b] = axial_part[b][a] = next(sums)
    total = next(sums)
    first = [next(sums) for _ in range(3)]
    second = [[None] * 3 for _ in range(3)]
    for i, j in position_pairs:
        second[i][j] = second[j][i] = next(sums)
    trace = second[0][0] + second[1][1] + second[2][2]
    zero = xp.zeros_like(total)
    skew = [[zero, -first[2], first[1]], [first[2], zero, -first[0]],
            [-first[1], first[0], zero]]
    transverse_part = [
        [total if i == j else zero for j in range(3)] + [-skew[i][j] for j in range(3)]
        for i in range(3)
    ] + [
        [skew[i][j] for j in range(3)]
        + [(trace if i == j else zero) - second[i][j] for j in range(3)]
        for i in range(3)
    ]
    stiffness = -xp.stack(
        [xp.stack([axial_part[a][b] + transverse_part[a][b] for b in range(6)], axis=-1)
         for a in range(6)],
        axis=-2,
    )
    return load, stiffness, tension


def repulsion_force(tip_gap_um: ArrayLike, force_scale_pn_um: ArrayLike,
                    decay_per_um: ArrayLike) -> ArrayLike:
    """Normal repulsion between bump tips, F = F0 τ e^(−τε) / (1 − e^(−τε)), in pN (+z).

    Form of Bell, Dembo & Bongrand (1984, Biophys J 45:1051) as used in adhesive dynamics
    (Hammer & Apte 1992; Chang, Tees & Hammer 2000). Written as F0 τ / expm1(τε), which neither
    overflows at large τε nor loses digits at small τε. F ≈ F0 / ε as ε → 0: no finite load
    pushes the tips through each other.

    Arguments: `tip_gap_um` ε (µm, > 0); `force_scale_pn_um` F0 (pN·µm); `decay_per_um` τ
    (1/µm).
    Returns: the force on the sphere in pN (+z, away from the wall).
    """
    xp = namespace(tip_gap_um)
    return force_scale_pn_um * decay_per_um / xp.expm1(decay_per_um * tip_gap_um)


def repulsion_stiffness(tip_gap_um: ArrayLike, force_scale_pn_um: ArrayLike,
                        decay_per_um: ArrayLike) -> ArrayLike:
    """dF_rep/dε: −F0 τ² / (expm1(τε) · (1 − e^(−τε))), overflow-safe.

    Arguments: as `repulsion_force`.
    Returns: the derivative in pN/µm (negative)."""
    xp = namespace(tip_gap_um)
    scaled = decay_per_um * tip_gap_um
    return -force_scale_pn_um * decay_per_um**2 / (xp.expm1(scaled) * -xp.expm1(-scaled))


def repulsion_equilibrium_gap(weight_pn: ArrayLike, force_scale_pn_um: ArrayLike,
                              decay_per_um: ArrayLike) -> ArrayLike:
    """Tip gap where the repulsion balances a downward load: the closed form of
    F0 τ / expm1(τ ε) = W, ε = ln(1 + F0 τ / W) / τ.

    Arguments: `weight_pn` W (pN, > 0); `force_scale_pn_um` F0 (pN·µm); `decay_per_um` τ
    (1/µm).
    Returns: ε in µm.
    """
    xp = namespace(weight_pn)
    return xp.log1p(force_scale_pn_um * decay_per_um / weight_pn) / decay_per_um


def buoyant_weight(radius_um: ArrayLike, density_difference_g_per_cm3: ArrayLike) -> ArrayLike:
    """Weight in water (4/3) π a³ Δρ g of the sphere (0.257 pN for a = 5 µm, 0.05 g/cm³).

    Arguments: `radius_um` a (µm); `density_difference_g_per_cm3` Δρ, the cell's density less
    the medium's (g/cm³).
    Returns: the weight in pN."""
    return (4.0 / 3.0) * 3.141592653589793 * radius_um**3 * (
        density_difference_g_per_cm3 * G_PER_CM3_TIMES_GRAVITY
    )
