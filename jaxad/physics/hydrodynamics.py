"""Resistance of a rigid sphere moving in linear shear flow above a plane wall (pure functions).

Geometry (docs/design/model.md): the wall is z = 0, the flow u = G·z·x̂, the sphere has radius a,
centre height h and smooth-surface gap δ = h − a. Generalized coordinates are (x, y, z, θx, θy, θz);
Ω_y > 0 is forward rolling (rolling without slip would be Ω_y = U_x / a). Stokes flow.

Dimensionless resistance functions, all functions of δ/a (`ResistanceFunctions`):

- the Goldman–Cox–Brenner (GCB) symbols, defined by the force along x and torque about y exerted
  BY THE FLUID on a sphere translating at U along x and rotating at Ω about y in the shear flow
  (Goldman, Cox & Brenner 1967a, Chem Eng Sci 22:637; 1967b, 22:653; the exact bispherical
  solutions for translation and rotation are O'Neill 1964, Mathematika 11:67, and for shear
  O'Neill 1968, Chem Eng Sci 23:1293):

      F_x = 6πμa (U f_t + aΩ f_r) + 6πμa h G f_s
      T_y = 8πμa² (U t_t + aΩ t_r) + 4πμa³ G t_s

  f_t translation drag (→ −1 far away), f_r force from rotation (→ 0), t_t torque from
  translation (→ 0), t_r rotation drag (→ −1), f_s and t_s force and torque of the shear flow on
  a sphere held fixed (→ 1). Lorentz reciprocity gives f_r = (4/3) t_t exactly.
- `normal`: Brenner's (1961, Chem Eng Sci 16:242) factor λ ≥ 1 for motion normal to the wall,
  F_z = −6πμa U_z λ.
- `twist`: Jeffery's (1915, Proc Lond Math Soc 14:327) factor for rotation about the wall
  normal, T_z = −8πμa³ Ω_z t_z, with t_z = Σ_{n≥1} (sinh α / sinh nα)³, cosh α = h/a.

How the functions are built (all at import, in float64 NumPy; a call costs one table look-up,
a cubic polynomial and a few elementary functions):

GCB functions, from the 8 points of `jaxad/data/gcb_resistance.csv` (conventions in its
header). With x = ln(δ/a) and s = a/h = 1/(1 + δ/a):

1. Between the first and last table points (3.2e-3 ≤ δ/a ≤ 9.07) a cubic spline in x runs
   through the table values (exactly, up to float64 rounding): of f itself for f_t, t_r, f_s,
   t_s, and of ln t_t for the coupling, which falls by 4.6 decades over the table and
   overshoots (turns non-monotone) if splined directly. t_t is fitted to the mean of the table's t_t
   and (3/4) f_r (the two columns agree to 2e-5), and f_r = (4/3) t_t is derived from it, so
   that reciprocity, and hence the symmetry of the resistance matrix, holds exactly.
2. Near contact (δ/a below the first point δ₁/a = 3.2e-3) the function is its lubrication
   asymptote (Goldman et al. 1967a,b; header of the csv), f ≈ A ln(δ/a) + B, plus the residual
   r₁·δ/δ₁ that the first table point leaves (r₁ = f(δ₁) − A ln(δ₁/a) − B: −4e-5, −2.3e-3,
   4e-5, −8e-6, 2.7e-4 for f_t, f_s, t_t, t_r, t_s), so the residual vanishes at contact like
   the next, O(δ) term of the inner expansion, and stays of one sign (f_s and t_s, whose
   asymptotes are constants, stay monotone). The spline starts with the slope of this form,
   so the join is C¹. (The csv's f_s and t_s residuals at its first two points are in the
   ratio of the gaps, as this form has it.)
3. Far from the wall (δ/a above the last point) a far-field form F(s) + c·s^m: the known
   reflection expansion F plus one correction, c matched to the last table value:
   f_t: F = −1 / (1 − 9/16 s + 1/8 s³ − 45/256 s⁴ − 1/16 s⁵) (Faxén), m = 6;
   t_r: F = −1 / (1 − 5/16 s³), m = 4;
   t_t: F = 3/32 s⁴ (so f_r ≈ s⁴/8), m = 5;
   f_s: F = 1 / (1 − 9/16 s + …) (the Faxén factor above: the reflections of the sphere's own
   Stokeslet, giving the leading 1 + 9/16 s), m = 3;
   t_s: F = 1, m = 3.
   The spline's end slope is clamped to this form's slope, so the join is C¹ too. (The matched
   c are −41, 0.065, −0.036, −0.37, −0.19: the f_t and t_r corrections are at the level of
   the table's rounding, 5e-5; the t_t one is close to −3/64 · 3/4, the next reflection.)
4. The spline is C² through the interior table points, C¹ at the two joins.

Brenner's λ and Jeffery's t_z, from their exact series summed at import on 201 points uniform in
x over 1e-4 ≤ δ/a ≤ 1e3 (until the neglected terms are below e^-80; in a form free of overflow
and cancellation, see `_brenner_normal_series`), splined (ln λ and t_z, clamped at both ends to
the slopes of what they join) and joined:
- near contact (δ/a < δ₀/a = 1e-4) to λ ≈ a/δ + (1/5) ln(a/δ) + 0.9713 (Cox & Brenner 1967,
  Chem Eng Sci 22:1753) and t_z → ζ(3), each plus the residual (δ/δ₀)[r₀ + (r₀′ − r₀) ln(δ/δ₀)],
  the O(δ ln δ) form of the next term, with r₀ and r₀′ the series' residual and its x-slope at
  δ₀ (C¹; Jeffery's series itself departs from ζ(3) as δ ln δ). The series tends to the constant
  0.97128 rather than the rounded 0.9713: 2e-5 out of λ ≥ 1e4, which is ignored;
- far away (δ/a > 1e3) to λ = 1 / (1 − 9/8 s + 1/2 s³) (method of reflections, leading term
  Lorentz 1907; equal to the series to 5e-9 at δ/a = 1e2 and 5e-13 at 1e3) and
  t_z = 1 + s³/8 + (s² / (4 − s²))³ (the series' first three terms, exact to O(s⁹)), C¹.
The dense spline reproduces the series to 1.1e-8 (λ) and 5e-9 (t_z) relative.

Every function runs on NumPy arrays (float64, for `jaxad.reference`) and on JAX arrays (jit,
vmap and grad; the input's float dtype is kept), through `jaxad.numerics.namespace`. Gaps below
`SMALLEST_GAP_OVER_RADIUS`·a, or negative, are evaluated at that gap so the step never sees a
NaN; the roughness bumps of the model keep δ/a above about 0.04.

Units: lengths µm, viscosity pN·s/µm², shear rate 1/s, velocities µm/s, angular velocities 1/s,
forces pN, torques pN·µm.
"""

from pathlib import Path
from typing import NamedTuple

import numpy as np
from jax.typing import ArrayLike
from jaxtyping import Float

from ..numerics import namespace
from . import imported_jaxad

SMALLEST_GAP_OVER_RADIUS = 1e-12
"""δ/a below which (including δ ≤ 0) the functions are evaluated at this value."""

ZETA_3 = 1.2020569031595942
"""Apéry's constant ζ(3) = Σ 1/n³: Jeffery's twist factor at contact."""


class ResistanceFunctions(NamedTuple):
    """Dimensionless sphere–wall resistance functions of δ/a (definitions in the module doc)."""

    f_t: ArrayLike
    f_r: ArrayLike
    t_t: ArrayLike
    t_r: ArrayLike
    f_s: ArrayLike
    t_s: ArrayLike
    normal: ArrayLike
    twist: ArrayLike


# --------------------------------------------------------------------------------------------
# Import-time construction (float64 NumPy)
# --------------------------------------------------------------------------------------------


def read_package_data(name: str) -> str:
    """Text of jaxad's data file `jaxad/data/NAME`, located beside this code.

    Arguments: `name` the file's name in `jaxad/data/`.
    Returns: the file's text (UTF-8).
    Raises: FileNotFoundError, saying which jaxad was imported, when the file is missing."""
    path = Path(__file__).resolve().parent.parent / "data" / name
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(
            f"jaxad's data file {name} is missing: expected at {path}. The jaxad imported is "
            f"{imported_jaxad()}."
        ) from None


def _read_gcb_table():
    """The csv's columns as a dict of float64 arrays, keyed by the header names."""
    text = read_package_data("gcb_resistance.csv")
    rows = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    names = [name.strip() for name in rows[0].split(",")]
    values = np.array([[float(v) for v in row.split(",")] for row in rows[1:]])
    return {name: values[:, column] for column, name in enumerate(names)}


def _cubic_spline(knots, values, first_end, last_end):
    """Piecewise-cubic coefficients (segments, 4) of the C² spline through `values`.

    Each end condition is a triple (p, q, r) meaning p·y′ + q·y″ = r at that end: (0, 1, 0) is
    natural, (1, 0, slope) clamped. Segment i is c0 + c1 t + c2 t² + c3 t³ with t = x − knots[i].
    Solved in the second-derivative (moment) form of the spline.
    """
    count = len(knots)
    widths = np.diff(knots)
    secants = np.diff(values) / widths
    system = np.zeros((count, count))
    right_side = np.zeros(count)
    for i in range(1, count - 1):
        system[i, i - 1 : i + 2] = widths[i - 1], 2 * (widths[i - 1] + widths[i]), widths[i]
        right_side[i] = 6 * (secants[i] - secants[i - 1])
    # y′(x₀) = secant₀ − w₀ (2 M₀ + M₁) / 6 and y′(x_n) = secant_n + w_n (M_{n−1} + 2 M_n) / 6.
    slope_weight, curvature_weight, target = first_end
    system[0, 0] = curvature_weight - slope_weight * widths[0] / 3
    system[0, 1] = -slope_weight * widths[0] / 6
    right_side[0] = target - slope_weight * secants[0]
    slope_weight, curvature_weight, target = last_end
    system[-1, -1] = curvature_weight + slope_weight * widths[-1] / 3
    system[-1, -2] = slope_weight * widths[-1] / 6
    right_side[-1] = target - slope_weight * secants[-1]
    moments = np.linalg.solve(system, right_side)
    return np.stack(
        [
            values[:-1],
            secants - widths * (2 * moments[:-1] + moments[1:]) / 6,
            moments[:-1] / 2,
            (moments[1:] - moments[:-1]) / (6 * widths),
        ],
        axis=-1,
    )


def _faxen_translation_denominator(s):
    """1 − 9/16 s + 1/8 s³ − 45/256 s⁴ − 1/16 s⁵ (Faxén; Goldman et al. 1967a, far field)."""
    return 1 - s * (9 / 16 - s * s * (1 / 8 - s * (45 / 256 + s / 16)))


def _gcb_far_field(s, corrections):
    """(f_t, t_t, t_r, f_s, t_s) far from the wall: reflection forms + corrections·s^m.

    Plain arithmetic, so it runs on NumPy and JAX arrays alike; `corrections` is a length-5
    sequence of the matched coefficients c (zeros give the bare reflection forms).
    """
    s2 = s * s
    s3 = s2 * s
    faxen = 1 / _faxen_translation_denominator(s)
    return (
        -faxen + corrections[0] * s3 * s3,
        3 / 32 * s2 * s2 + corrections[1] * s2 * s3,
        -1 / (1 - 5 / 16 * s3) + corrections[2] * s2 * s2,
        faxen + corrections[3] * s3,
        1 + corrections[4] * s3,
    )


_GCB_NAMES = ("f_t", "t_t", "t_r", "f_s", "t_s")
"""Order of the independently tabulated GCB functions in the tables below (f_r = 4/3 t_t)."""

_GCB_CORRECTION_POWERS = np.array([6, 5, 4, 3, 3])
"""The power m of the matched correction c·s^m in `_gcb_far_field`, per function."""

_GCB_LUBRICATION = np.array(
    # (coefficient of ln(δ/a), constant): Goldman, Cox & Brenner 1967a,b (csv header).
    [[8 / 15, -0.9588], [-1 / 10, -0.1895], [2 / 5, -0.3817], [0.0, 1.7005], [0.0, 0.9440]]
)

_GCB_IN_LOG = np.array([False, True, False, False, False])
"""Which GCB functions are splined as ln f: the coupling t_t (column 1) alone."""


def _build_gcb_tables():
    table = _read_gcb_table()
    gap_over_radius = table["delta_over_a"]
    knots = np.log(gap_over_radius)
    s = 1 / (1 + gap_over_radius)
    coupling = 0.5 * (table["t_t"] + 0.75 * table["f_r"])
    values = np.stack([table["f_t"], coupling, table["t_r"], table["f_s"], table["t_s"]], axis=-1)
    far_bare = np.stack(_gcb_far_field(s[-1], np.zeros(5)))
    corrections = (values[-1] - far_bare) / s[-1] ** _GCB_CORRECTION_POWERS

    def far_field_in_spline_variable(x):
        far = np.stack(_gcb_far_field(1 / (1 + np.exp(x)), corrections))
        return np.where(_GCB_IN_LOG, np.log(np.abs(far)), far)

    step = 1e-5  # central difference: truncation ~1e-10, rounding ~1e-11
    far_slopes = (
        far_field_in_spline_variable(knots[-1] + step)
        - far_field_in_spline_variable(knots[-1] - step)
    ) / (2 * step)
    slope_coefficient, constant = _GCB_LUBRICATION.T
    residual = values[0] - (slope_coefficient * knots[0] + constant)
    # Near contact the residual is residual·δ/δ₁, of x-slope `residual`: the spline starts with
    # the slope A + residual of f (divided by f for the ln t_t spline), so the join is C¹.
    first_slopes = slope_coefficient + residual
    first_slopes = np.where(_GCB_IN_LOG, first_slopes / values[0], first_slopes)
    spline_values = np.where(_GCB_IN_LOG, np.log(np.abs(values)), values)
    coefficients = np.stack(
        [
            _cubic_spline(
                knots, spline_values[:, k], (1.0, 0.0, first_slopes[k]), (1.0, 0.0, far_slopes[k])
            )
            for k in range(len(_GCB_NAMES))
        ],
        axis=-1,
    )  # (segments, 4, functions)
    near_contact = np.stack([np.zeros(5), slope_coefficient, constant, residual, residual], axis=-1)
    return knots, coefficients, near_contact, corrections


def _bispherical_alpha(gap_over_radius):
    """α with cosh α = 1 + δ/a, as a column (…, 1): 2 asinh(sqrt(δ/2a)), since cosh α − 1 =
    2 sinh²(α/2). (arccosh(1 + δ/a) would lose 12 digits of δ/a = 1e-4 in forming 1 + δ/a.)"""
    gap_over_radius = np.asarray(gap_over_radius, dtype=float)
    return 2 * np.arcsinh(np.sqrt(gap_over_radius / 2))[:, None]


def _sinh_minus_identity(u):
    """sinh u − u without cancellation (Taylor series through u¹⁹ below 1), float64."""
    u = np.asarray(u, dtype=float)
    small = np.minimum(u, 1.0)
    square = small * small
    series = np.zeros_like(small)
    for order in range(19, 1, -2):  # u³/3! + u⁵/5! + … + u¹⁹/19!, Horner from the top
        series = (series + 1 / _factorial(order)) * square
    series = series * small
    with np.errstate(over="ignore"):
        direct = np.sinh(u) - u
    return np.where(u < 1.0, series, direct)


def _factorial(n):
    return float(np.prod(np.arange(1, n + 1, dtype=float)))


def _brenner_normal_series(gap_over_radius):
    """Brenner's (1961) exact series for λ, float64, vectorized over `gap_over_radius` (1-D).

    λ = (4/3) sinh α Σ_{n≥1} n(n+1)/((2n−1)(2n+3)) · [N_n / D_n − 1], cosh α = 1 + δ/a,
    N_n = 2 sinh(kα) + k sinh 2α, D_n = 4 sinh²(kα/2) − k² sinh²α, k = 2n + 1.
    Both are divided by e^{kα} (E = e^{−kα}) and N/D − 1 is formed as (N − D)/D:
    (N − D) E = E [2(1 − E) + k sinh 2α + k² sinh²α],
    D E = [e^{−kα/2} (2 sinh(kα/2) − k sinh α)] · [(1 − E) + k sinh α e^{−kα/2}].
    The first factor of D is a difference of nearly equal numbers, kα³(k² − 4)/24 for small
    α; it is formed as 2 g(kα/2) − k g(α) with g(u) = sinh u − u summed as a series, which
    keeps the terms accurate to ~1e-15 where the plain form loses 4 digits at δ/a = 1e-4.
    Terms with kα > 200 (below e^-200 relative) are dropped, so nothing overflows.
    """
    alpha = _bispherical_alpha(gap_over_radius)
    n = np.arange(1, int(np.ceil(40 / alpha.min())) + 2, dtype=float)[None, :]
    order = 2 * n + 1
    kept = order * alpha <= 200
    exponent = np.minimum(order * alpha, 200)
    decay = np.exp(-exponent)
    half_decay = np.exp(-exponent / 2)
    sinh_alpha = np.sinh(alpha)
    spread = half_decay * (
        2 * _sinh_minus_identity(exponent / 2) - order * _sinh_minus_identity(alpha)
    )
    denominator = spread * (-np.expm1(-exponent) + order * sinh_alpha * half_decay)
    difference = decay * (
        -2 * np.expm1(-exponent) + order * np.sinh(2 * alpha) + order**2 * sinh_alpha**2
    )
    weights = n * (n + 1) / ((2 * n - 1) * (2 * n + 3))
    terms = np.where(kept, weights * difference / denominator, 0.0)
    return 4 / 3 * sinh_alpha[:, 0] * terms[:, ::-1].sum(axis=1)


def _jeffery_twist_series(gap_over_radius):
    """Jeffery's (1915) t_z = Σ_{n≥1} (sinh α / sinh nα)³, float64, vectorized (1-D).

    sinh α / sinh nα = e^{−(n−1)α} (1 − e^{−2α}) / (1 − e^{−2nα}), which cannot overflow.
    """
    alpha = _bispherical_alpha(gap_over_radius)
    n = np.arange(1, int(np.ceil(40 / alpha.min())) + 2, dtype=float)[None, :]
    ratio = np.exp(-(n - 1) * alpha) * np.expm1(-2 * alpha) / np.expm1(-2 * n * alpha)
    return (ratio**3)[:, ::-1].sum(axis=1)


def _normal_far_field(s):
    """λ = 1 / (1 − 9/8 s + 1/2 s³) far from the wall (reflections; plain arithmetic)."""
    return 1 / (1 - s * (9 / 8 - s * s / 2))


def _twist_far_field(s):
    """t_z = 1 + s³/8 + (s² / (4 − s²))³: Jeffery's series through n = 3 (plain arithmetic)."""
    s2 = s * s
    third = s2 / (4 - s2)
    return 1 + s2 * s / 8 + third * third * third


_DENSE_RANGE = (1e-4, 1e3)
"""δ/a range of the tabulated Brenner and Jeffery series."""

_DENSE_POINTS = 201

_DENSE_NEAR_CONTACT = np.array([[1.0, -1 / 5, 0.9713], [0.0, 0.0, ZETA_3]])
"""(coefficient of a/δ, of ln(δ/a), constant) of the contact asymptotes of λ and t_z."""


def _build_dense_tables():
    knots = np.linspace(np.log(_DENSE_RANGE[0]), np.log(_DENSE_RANGE[1]), _DENSE_POINTS)
    normal = _brenner_normal_series(np.exp(knots))
    twist = _jeffery_twist_series(np.exp(knots))
    # The last knot takes the far-field value (which it equals to 5e-13), so the join is exact.
    s_last = 1 / (1 + np.exp(knots[-1]))
    normal[-1] = _normal_far_field(s_last)
    twist[-1] = _twist_far_field(s_last)

    inverse_coefficient, log_coefficient, constant = _DENSE_NEAR_CONTACT.T

    def contact_residual(x):
        """Series minus contact asymptote at x = ln(δ/a), (2,)."""
        asymptote = inverse_coefficient * np.exp(-x) + log_coefficient * x + constant
        gap = np.array([np.exp(x)])
        series = np.array([_brenner_normal_series(gap)[0], _jeffery_twist_series(gap)[0]])
        return series - asymptote

    def far_in_spline_variable(x):
        s = 1 / (1 + np.exp(x))
        return np.array([np.log(_normal_far_field(s)), _twist_far_field(s)])

    # Central differences: of the smooth, small residual (step 1e-3: truncation ~1e-11,
    # rounding ~3e-9, of a slope ~1e-4) and of the analytic far forms (step 1e-5).
    step = 1e-3
    residual = contact_residual(knots[0])
    residual_slope = (contact_residual(knots[0] + step) - contact_residual(knots[0] - step)) / (
        2 * step
    )
    asymptote_slope = -inverse_coefficient * np.exp(-knots[0]) + log_coefficient
    first_values = np.array([normal[0], twist[0]])
    first_slopes = (asymptote_slope + residual_slope) / np.array([first_values[0], 1.0])
    step = 1e-5
    far_slopes = (
        far_in_spline_variable(knots[-1] + step) - far_in_spline_variable(knots[-1] - step)
    ) / (2 * step)
    coefficients = np.stack(
        [
            _cubic_spline(
                knots, spline_values, (1.0, 0.0, first_slopes[k]), (1.0, 0.0, far_slopes[k])
            )
            for k, spline_values in enumerate([np.log(normal), twist])
        ],
        axis=-1,
    )  # (segments, 4, 2): ln λ and t_z
    near_contact = np.stack(
        [inverse_coefficient, log_coefficient, constant, residual, residual_slope], axis=-1
    )
    return knots, coefficients, near_contact


_GCB_KNOTS, _GCB_COEFFICIENTS, _GCB_NEAR_CONTACT, _GCB_CORRECTIONS = _build_gcb_tables()
_DENSE_KNOTS, _DENSE_COEFFICIENTS, _DENSE_NEAR_CONTACT_JOIN = _build_dense_tables()


# --------------------------------------------------------------------------------------------
# Call-time evaluation (NumPy or JAX)
# --------------------------------------------------------------------------------------------


def _float_dtype(xp, *arrays):
    """float64 for NumPy; for JAX the arrays' promoted float dtype (float32 stays float32)."""
    if xp is np:
        return np.float64
    dtype = xp.result_type(*arrays)
    if not xp.issubdtype(dtype, xp.floating):
        dtype = xp.result_type(float)
    return dtype


def _clamp(value, lower, upper, xp):
    """`value` limited to [lower, upper] (None: no limit), written with `where` so that the
    derivative is exactly 1 at the bounds themselves (`clip`, `minimum` and `maximum` give ½
    there, which would halve jax.grad at a join point)."""
    if lower is not None:
        value = xp.where(value < lower, lower, value)
    if upper is not None:
        value = xp.where(value > upper, upper, value)
    return value


def _piecewise_cubic(x, knots, coefficients, xp, dtype, uniform):
    """Evaluate (…, functions) piecewise cubics at x (…), clamped into [knots[0], knots[-1]]."""
    knots_array = xp.asarray(knots, dtype=dtype)
    first, last = float(knots[0]), float(knots[-1])
    x = _clamp(x, first, last, xp)
    if uniform:
        spacing = (last - first) / (len(knots) - 1)
        index = xp.floor((x - first) / spacing).astype(np.int32)
    else:
        index = xp.sum(x[..., None] >= knots_array[1:-1], axis=-1)
    index = xp.clip(index, 0, len(knots) - 2)
    local = (x - knots_array[index])[..., None]
    c = xp.asarray(coefficients, dtype=dtype)[index]  # (…, 4, functions)
    return c[..., 0, :] + local * (c[..., 1, :] + local * (c[..., 2, :] + local * c[..., 3, :]))


def _near_contact(x, join_x, join, xp, dtype):
    """Contact asymptote b₋₁ e^{−x} + b₀ x + b₁ plus the O(δ ln δ) residual, (…, functions).

    `join` rows: (b₋₁, b₀, b₁, residual r₁, residual slope r₁′) at x = `join_x`; the residual is
    e^t [r₁ + (r₁′ − r₁) t], t = x − join_x ≤ 0, so value and slope match at the join.
    """
    join_x = float(join_x)
    x = _clamp(x, None, join_x, xp)[..., None]
    inverse, log_coefficient, constant, residual, residual_slope = (
        xp.asarray(join[:, k], dtype=dtype) for k in range(5)
    )
    t = x - join_x
    return (
        inverse * xp.exp(-x)
        + log_coefficient * x
        + constant
        + xp.exp(t) * (residual + (residual_slope - residual) * t)
    )


def resistance_functions(gap_over_radius: ArrayLike) -> ResistanceFunctions:
    """Dimensionless sphere–wall resistance functions at δ/a = `gap_over_radius`.

    Arguments: `gap_over_radius` δ/a (dimensionless, any shape; values below
    `SMALLEST_GAP_OVER_RADIUS` are evaluated there).
    Returns: `ResistanceFunctions(f_t, f_r, t_t, t_r, f_s, t_s, normal, twist)`, each an array
    of the input's shape: the Goldman, Cox & Brenner (1967a, Chem Eng Sci 22:637; 1967b,
    22:653) functions in the conventions of `jaxad/data/gcb_resistance.csv`, Brenner's (1961,
    Chem Eng Sci 16:242) normal factor λ (F_z = −6πμa U_z λ; near contact Cox & Brenner 1967,
    Chem Eng Sci 22:1753) and Jeffery's (1915, Proc Lond Math Soc 14:327) twist factor t_z
    (T_z = −8πμa³ Ω_z t_z). Construction and joins: module docstring. Smooth (C¹) in δ/a > 0.
    """
    xp = namespace(gap_over_radius)
    dtype = _float_dtype(xp, gap_over_radius)
    gap_over_radius = _clamp(
        xp.asarray(gap_over_radius, dtype=dtype), SMALLEST_GAP_OVER_RADIUS, None, xp
    )
    x = xp.log(gap_over_radius)

    # Goldman, Cox & Brenner: (…, 5) in the order of _GCB_NAMES.
    inner = _piecewise_cubic(x, _GCB_KNOTS, _GCB_COEFFICIENTS, xp, dtype, uniform=False)
    inner = xp.concatenate([inner[..., :1], xp.exp(inner[..., 1:2]), inner[..., 2:]], axis=-1)
    near = _near_contact(x, _GCB_KNOTS[0], _GCB_NEAR_CONTACT, xp, dtype)
    far_s = 1 / (1 + _clamp(gap_over_radius, float(np.exp(_GCB_KNOTS[-1])), None, xp))
    far = xp.stack(_gcb_far_field(far_s, [float(c) for c in _GCB_CORRECTIONS]), axis=-1)
    column = x[..., None]
    first, last = float(_GCB_KNOTS[0]), float(_GCB_KNOTS[-1])
    gcb = xp.where(column < first, near, xp.where(column > last, far, inner))

    # Brenner and Jeffery: (…, 2) = (ln λ, t_z) splined, then (λ, t_z).
    inner = _piecewise_cubic(x, _DENSE_KNOTS, _DENSE_COEFFICIENTS, xp, dtype, uniform=True)
    inner = xp.stack([xp.exp(inner[..., 0]), inner[..., 1]], axis=-1)
    near = _near_contact(x, _DENSE_KNOTS[0], _DENSE_NEAR_CONTACT_JOIN, xp, dtype)
    dense_s = 1 / (1 + _clamp(gap_over_radius, float(np.exp(_DENSE_KNOTS[-1])), None, xp))
    far = xp.stack([_normal_far_field(dense_s), _twist_far_field(dense_s)], axis=-1)
    first, last = float(_DENSE_KNOTS[0]), float(_DENSE_KNOTS[-1])
    dense = xp.where(column < first, near, xp.where(column > last, far, inner))

    t_t = gcb[..., 1]
    return ResistanceFunctions(
        f_t=gcb[..., 0],
        f_r=4 / 3 * t_t,
        t_t=t_t,
        t_r=gcb[..., 2],
        f_s=gcb[..., 3],
        t_s=gcb[..., 4],
        normal=dense[..., 0],
        twist=dense[..., 1],
    )


def sphere_wall_resistance(gap_um: ArrayLike, radius_um: ArrayLike, viscosity: ArrayLike,
                           shear_rate_per_s: ArrayLike
                           ) -> tuple[Float[ArrayLike, "*batch 6 6"], Float[ArrayLike, "*batch 6"]]:
    """Resistance matrix and shear load of a sphere above the wall z = 0 in the flow u = G z x̂.

    Arguments (broadcast together; scalars under `jax.vmap`): smooth-surface gap δ `gap_um`
    (µm), radius a `radius_um` (µm), `viscosity` μ (pN·s/µm², water 1e-3), wall shear rate G
    `shear_rate_per_s` (1/s).

    Returns: `(resistance, shear_load)`: the force and torque exerted BY THE FLUID on the sphere
    moving with generalized velocity V = (U_x, U_y, U_z, Ω_x, Ω_y, Ω_z) (µm/s, 1/s) is
    −resistance @ V + shear_load.

    - `resistance` (…, 6, 6), symmetric positive definite. Translation entries in pN·s/µm,
      translation–rotation couplings in pN·s, rotation entries in pN·µm·s:
      R_xx = R_yy = −6πμa f_t, R_zz = 6πμa λ;
      R_x,θy = R_θy,x = −6πμa² f_r = −8πμa² t_t; R_y,θx = R_θx,y = +6πμa² f_r (the 90° turn
      of the x-block about z);
      R_θxθx = R_θyθy = −8πμa³ t_r, R_θzθz = 8πμa³ t_z; every other entry 0.
    - `shear_load` (…, 6) = (6πμa h G f_s, 0, 0, 0, 4πμa³ G t_s, 0): the force (pN) and
      torque (pN·µm) on the sphere held still, h = a + δ.

    Functions of δ/a from `resistance_functions` (Goldman, Cox & Brenner 1967a,b; Brenner 1961;
    Jeffery 1915).
    """
    xp = namespace(gap_um, radius_um, viscosity, shear_rate_per_s)
    dtype = _float_dtype(xp, gap_um, radius_um, viscosity, shear_rate_per_s)
    gap_um, radius_um, viscosity, shear_rate_per_s = (
        xp.asarray(v, dtype=dtype) for v in (gap_um, radius_um, viscosity, shear_rate_per_s)
    )
    functions = resistance_functions(gap_um / radius_um)
    translation = 6 * np.pi * viscosity * radius_um
    coupling = translation * radius_um * functions.f_r
    rotation = 8 * np.pi * viscosity * radius_um**3
    drag = -translation * functions.f_t
    zero = xp.zeros_like(drag)
    rows = [
        [drag, zero, zero, zero, -coupling, zero],
        [zero, drag, zero, coupling, zero, zero],
        [zero, zero, translation * functions.normal, zero, zero, zero],
        [zero, coupling, zero, -rotation * functions.t_r, zero, zero],
        [-coupling, zero, zero, zero, -rotation * functions.t_r, zero],
        [zero, zero, zero, zero, zero, rotation * functions.twist],
    ]
    resistance = xp.stack([xp.stack(row, axis=-1) for row in rows], axis=-2)
    height = radius_um + gap_um
    shear_force = translation * height * shear_rate_per_s * functions.f_s
    shear_torque = 0.5 * rotation * shear_rate_per_s * functions.t_s
    shear_load = xp.stack([shear_force, zero, zero, zero, shear_torque, zero], axis=-1)
    return resistance, shear_load


def free_motion(gap_um: ArrayLike, radius_um: ArrayLike, viscosity: ArrayLike,
                shear_rate_per_s: ArrayLike) -> tuple[ArrayLike, ArrayLike]:
    """Velocity of a force- and torque-free sphere in the shear flow at a fixed gap, from the
    x/θy block, f_t U + a f_r Ω + h G f_s = 0 and t_t U + a t_r Ω + (a/2) G t_s = 0 (Goldman,
    Cox & Brenner 1967b). Far from the wall U → G h and Ω → G/2; near contact it lags the flow
    and slips: at δ/a = 0.0453 (a table point) U/(G h) = 0.654 and aΩ/U = 0.49; at
    δ/a = 0.01, U/(G h) = 0.52. μ cancels.

    Arguments: as `sphere_wall_resistance` (µm, µm, pN·s/µm², 1/s).
    Returns: `(velocity_um_per_s, angular_velocity_per_s)`: U_x (µm/s) and Ω_y (1/s, positive
    for forward rolling).
    """
    xp = namespace(gap_um, radius_um, viscosity, shear_rate_per_s)
    dtype = _float_dtype(xp, gap_um, radius_um, viscosity, shear_rate_per_s)
    gap_um, radius_um, shear_rate_per_s = (
        xp.asarray(v, dtype=dtype) for v in (gap_um, radius_um, shear_rate_per_s)
    )
    functions = resistance_functions(gap_um / radius_um)
    height = radius_um + gap_um
    force_load = -height * shear_rate_per_s * functions.f_s
    torque_load = -0.5 * radius_um * shear_rate_per_s * functions.t_s
    # [[f_t, f_r], [t_t, t_r]] @ [U, aΩ] = [force_load, torque_load], by Cramer's rule.
    determinant = functions.f_t * functions.t_r - functions.f_r * functions.t_t
    velocity = (functions.t_r * force_load - functions.f_r * torque_load) / determinant
    rim_velocity = (functions.f_t * torque_load - functions.t_t * force_load) / determinant
    return velocity, rim_velocity / radius_um
