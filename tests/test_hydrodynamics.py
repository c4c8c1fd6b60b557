"""Sphere–wall resistance functions (jaxad.physics.hydrodynamics) against the physics they encode.

Each test states the physical fact it checks and why its tolerance is what it is. Reference
values are computed here independently of the module: the csv is read with NumPy, and Brenner's
and Jeffery's series are summed term by term in their textbook form.
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxad.physics.hydrodynamics import (
    ResistanceFunctions,
    free_motion,
    resistance_functions,
    sphere_wall_resistance,
)

GCB_NAMES = ("f_t", "f_r", "t_t", "t_r", "f_s", "t_s")
CSV = Path(__file__).resolve().parents[1] / "jaxad" / "data" / "gcb_resistance.csv"
ZETA_3 = 1.2020569031595942

# Lubrication asymptotes A ln(δ/a) + B of the csv header.
LUBRICATION = {
    "f_t": (8 / 15, -0.9588),
    "f_r": (-2 / 15, -0.2526),
    "t_t": (-1 / 10, -0.1895),
    "t_r": (2 / 5, -0.3817),
    "f_s": (0.0, 1.7005),
    "t_s": (0.0, 0.9440),
}

RADIUS = 5.0  # µm
VISCOSITY = 1e-3  # pN·s/µm², water
SHEAR_RATE = 100.0  # 1/s


def read_table():
    lines = [line for line in CSV.read_text().splitlines() if line and not line.startswith("#")]
    values = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    return {name: values[:, k] for k, name in enumerate(lines[0].split(","))}


TABLE = read_table()
TABLE_GAPS = TABLE["delta_over_a"]


def brenner_direct(gap_over_radius, terms=4000):
    """Brenner (1961) λ summed in its printed form (float64, no rescaling)."""
    alpha = 2 * np.arcsinh(np.sqrt(gap_over_radius / 2))  # cosh α = 1 + δ/a, without 1 + δ/a
    n = np.arange(1, terms + 1, dtype=float)
    n = n[(2 * n + 1) * alpha < 600]  # sinh stays finite; later terms are below e^-600
    k = 2 * n + 1
    numerator = 2 * np.sinh(k * alpha) + k * np.sinh(2 * alpha)
    denominator = 4 * np.sinh((n + 0.5) * alpha) ** 2 - k**2 * np.sinh(alpha) ** 2
    weights = n * (n + 1) / ((2 * n - 1) * (2 * n + 3))
    return 4 / 3 * np.sinh(alpha) * np.sum(weights * (numerator / denominator - 1))


def jeffery_direct(gap_over_radius, terms=4000):
    """Jeffery (1915) t_z = Σ (sinh α / sinh nα)³ in its printed form (float64)."""
    alpha = 2 * np.arcsinh(np.sqrt(gap_over_radius / 2))
    n = np.arange(1, terms + 1, dtype=float)
    n = n[n * alpha < 700]
    return np.sum((np.sinh(alpha) / np.sinh(n * alpha)) ** 3)


def one_sided_slopes(function, x, step=1e-4):
    """Second-order one-sided d/dx from the left and from the right of x (error ~ step²·f‴)."""
    f = lambda offsets: function(np.exp(x + offsets * step))  # noqa: E731
    left = (3 * f(0.0) - 4 * f(-1.0) + f(-2.0)) / (2 * step)
    right = (-3 * f(0.0) + 4 * f(1.0) - f(2.0)) / (2 * step)
    return left, right


# ---------------------------------------------------------------- Goldman, Cox & Brenner table


def test_gcb_functions_reproduce_the_table():
    """The interpolant runs through the 8 tabulated points.

    It is an exact interpolant, so the only deviation allowed is for f_r and t_t, which are
    fitted to the mean of the two reciprocal columns (they differ by ≤ 2e-5 relative in the csv):
    tolerance 1e-4 relative, ten times tighter than the brief's 1e-3. No table value is near 0.
    """
    functions = resistance_functions(TABLE_GAPS)
    for name in GCB_NAMES:
        np.testing.assert_allclose(getattr(functions, name), TABLE[name], rtol=1e-4, err_msg=name)


def test_lorentz_reciprocity_holds_exactly_and_in_the_table():
    """f_r = (4/3) t_t (the resistance matrix is symmetric): exact by construction, and the csv
    columns agree with it to their 5 significant figures (≤ 3e-5 relative)."""
    np.testing.assert_allclose(TABLE["f_r"], 4 / 3 * TABLE["t_t"], rtol=3e-5)
    gaps = np.geomspace(1e-6, 1e4, 301)
    functions = resistance_functions(gaps)
    np.testing.assert_allclose(functions.f_r, 4 / 3 * functions.t_t, rtol=1e-15)


def test_interpolant_is_monotone_where_the_table_is():
    """Between and beyond the table points every function keeps the table's direction of change
    (no spline overshoot: the coupling, which falls 4.6 decades, is splined as ln t_t)."""
    gaps = np.geomspace(1e-6, 1e3, 6001)
    functions = resistance_functions(gaps)
    for name in GCB_NAMES:
        direction = np.sign(np.diff(TABLE[name]))
        assert np.all(direction == direction[0]), name
        steps = np.diff(getattr(functions, name)) * direction[0]
        assert np.all(steps > 0), name
    assert np.all(np.diff(functions.normal) < 0)
    assert np.all(np.diff(functions.twist) < 0)


@pytest.mark.parametrize("name", ResistanceFunctions._fields)
def test_first_derivatives_are_continuous_at_knots_and_joins(name):
    """Smoothness in x = ln(δ/a): value and dF/dx agree from both sides at every table knot
    (C² spline), at the two joins of the GCB table (lubrication asymptote, far-field form) and
    at the two joins of the Brenner/Jeffery tables (1e-4, 1e3). The one-sided differences are
    second order, error ~ 1e-8 |F‴|; a kink would show as a slope jump of order the slope.
    Tolerance 1e-5 relative to the slope's scale (plus 1e-9 absolute for the tiny far-field
    slopes)."""
    function = lambda gaps: getattr(resistance_functions(gaps), name)  # noqa: E731
    for x in [*np.log(TABLE_GAPS), np.log(1e-4), np.log(1e3)]:
        left, right = one_sided_slopes(function, x)
        scale = max(abs(left), abs(right))
        assert abs(left - right) <= 1e-5 * scale + 1e-9, (name, np.exp(x), left, right)
        below, above = function(np.exp(x - 1e-12)), function(np.exp(x + 1e-12))
        assert abs(below - above) <= 1e-10 * abs(below), (name, np.exp(x))


def test_lubrication_asymptotes_near_contact():
    """For δ/a = 1e-4 … 1e-3 each GCB function equals its lubrication asymptote A ln(δ/a) + B up
    to the next term of the inner expansion, O(δ/a). The table's first point fixes that term's
    coefficient: its largest residual is f_s's, −2.3e-3 at δ/a = 3.2e-3, i.e. 0.72 δ/a.
    Tolerance 1.0 · δ/a (absolute)."""
    gaps = np.geomspace(1e-4, 1e-3, 7)
    functions = resistance_functions(gaps)
    for name, (log_coefficient, constant) in LUBRICATION.items():
        asymptote = log_coefficient * np.log(gaps) + constant
        assert np.all(np.abs(getattr(functions, name) - asymptote) <= 1.0 * gaps), name


def test_gcb_far_field_limits():
    """Far from the wall the sphere feels the unbounded-fluid values: f_t, t_r → −1,
    f_r, t_t → 0, f_s, t_s → 1. The leading wall correction is 9/16 (a/h) for the forces, so at
    δ/a = 1e2 (1e3) the tolerance is 0.6 a/h = 6e-3 (6e-4)."""
    for gap in (1e2, 1e3):
        s = 1 / (1 + gap)
        functions = resistance_functions(np.array(gap))
        limits = {"f_t": -1, "f_r": 0, "t_t": 0, "t_r": -1, "f_s": 1, "t_s": 1}
        for name, limit in limits.items():
            assert abs(getattr(functions, name) - limit) <= 0.6 * s, (name, gap)


def test_gcb_far_field_agrees_with_reflection_expansions():
    """At δ/a ≥ 10 (s = a/h ≤ 0.091) each function follows its method-of-reflections expansion
    to the order stated:
    - f_t = −1/(1 − 9/16 s + 1/8 s³ − 45/256 s⁴ − 1/16 s⁵) (Faxén) + O(s⁶); the s⁶ coefficient
      is set by the table's last value, whose rounding (5e-5 at s = 0.099) bounds it by ~52;
    - t_r = −1/(1 − 5/16 s³) + O(s⁴), coefficient bounded by the rounding, 5e-5/s⁴ ≈ 0.5;
    - f_r = s⁴/8 (1 + O(s)), t_t = 3/32 s⁴ (1 + O(s)), observed next term −3/8 s;
    - f_s = 1 + 9/16 s + O(s²), with (9/16)² s² from the Stokeslet's double reflection;
    - t_s = 1 + O(s³), observed coefficient −0.19.
    """
    for gap in (10.0, 30.0, 100.0, 1000.0):
        s = 1 / (1 + gap)
        f = resistance_functions(np.array(gap))
        faxen = 1 - 9 / 16 * s + 1 / 8 * s**3 - 45 / 256 * s**4 - 1 / 16 * s**5
        assert abs(f.f_t + 1 / faxen) <= 52 * s**6, gap
        assert abs(f.t_r + 1 / (1 - 5 / 16 * s**3)) <= 0.6 * s**4, gap
        assert abs(f.f_r / (s**4 / 8) - 1) <= 0.5 * s, gap
        assert abs(f.t_t / (3 / 32 * s**4) - 1) <= 0.5 * s, gap
        assert abs(f.f_s - (1 + 9 / 16 * s)) <= 0.5 * s**2, gap
        assert abs(f.t_s - 1) <= 0.3 * s**3, gap


# ---------------------------------------------------------------------- Brenner and Jeffery


@pytest.mark.parametrize("gap", [1.7e-4, 2.3e-3, 0.031, 0.3, 2.0, 17.0, 500.0])
def test_normal_and_twist_match_their_series(gap):
    """Brenner's λ and Jeffery's t_z equal their exact series, summed here term by term until
    the terms fall below e^-600. The module interpolates a cubic spline through 201 points of
    the series; its interpolation error is ~ (Δx)⁴/384 |F⁗| ≈ 1e-8: tolerance 1e-7 relative."""
    functions = resistance_functions(np.array(gap))
    assert functions.normal == pytest.approx(brenner_direct(gap), rel=1e-7)
    assert functions.twist == pytest.approx(jeffery_direct(gap), rel=1e-7)


def test_normal_approach_near_contact_follows_cox_brenner():
    """λ = a/δ + (1/5) ln(a/δ) + 0.9713 + O(δ ln δ) (Cox & Brenner 1967). At δ/a = 1e-4 … 1e-3
    the series itself leaves 4e-5 … 5e-4, i.e. 0.05–0.07 δ|ln δ|; below the table (1e-6) the
    module's own continuation must keep this: tolerance 0.2 δ/a |ln δ/a|."""
    for gap in (1e-6, 1e-5, 1e-4, 3e-4, 1e-3):
        asymptote = 1 / gap + 0.2 * np.log(1 / gap) + 0.9713
        normal = resistance_functions(np.array(gap)).normal
        assert abs(normal - asymptote) <= 0.2 * gap * abs(np.log(gap)), gap
    assert brenner_direct(1e-4) - (1e4 + 0.2 * np.log(1e4) + 0.9713) == pytest.approx(
        resistance_functions(np.array(1e-4)).normal - (1e4 + 0.2 * np.log(1e4) + 0.9713),
        abs=1e-6,
    )


def test_normal_far_field_is_lorentz():
    """λ = 1 + 9/8 (a/h) + O((a/h)²) far away (Lorentz 1907); the next terms are the repeated
    reflections (9/8)² s² + (9/8)³ s³ = 1.4 s² at s = 0.09, so the tolerance is 1.5 s² at
    δ/a = 10, 1e2, 1e3 and 1e4."""
    for gap in (10.0, 1e2, 1e3, 1e4):
        s = 1 / (1 + gap)
        normal = resistance_functions(np.array(gap)).normal
        assert abs(normal - (1 + 9 / 8 * s)) <= 1.5 * s**2, gap


def test_twist_limits():
    """t_z → ζ(3) at contact (all terms 1/n³); its departure is O(δ ln δ): at δ/a = 1e-4 the
    series gives 4.2e-4 = 0.45 δ|ln δ|, tolerance 1.0 δ|ln δ| down to 1e-8. Far away
    t_z = 1 + s³/8 + O(s⁶) (the n = 2 term is exactly s³/8; the n = 3 term is s⁶/64 + …):
    tolerance s⁶/32, plus 1e-11 for the dense spline's interpolation error below δ/a = 1e3."""
    for gap in (1e-8, 1e-6, 1e-4):
        twist = resistance_functions(np.array(gap)).twist
        assert abs(twist - ZETA_3) <= gap * abs(np.log(gap)), gap
    for gap in (3.0, 10.0, 1e2, 1e3):
        s = 1 / (1 + gap)
        twist = resistance_functions(np.array(gap)).twist
        assert abs(twist - (1 + s**3 / 8)) <= s**6 / 32 + 1e-11, gap


# ------------------------------------------------------------------------ resistance matrix


def test_resistance_is_symmetric_positive_definite():
    """Stokes flow dissipates energy for every motion, and reciprocity makes R symmetric. Over
    δ/a ∈ [1e-4, 1e3] R must equal its transpose exactly and have a Cholesky factor; the
    smallest eigenvalue of D^-½ R D^-½ (D its diagonal, which removes the mixed units) must
    be positive (the coupling is at most 0.18 of the diagonal product near contact)."""
    gaps = RADIUS * np.geomspace(1e-4, 1e3, 200)
    resistance, _ = sphere_wall_resistance(gaps, RADIUS, VISCOSITY, SHEAR_RATE)
    assert resistance.shape == (200, 6, 6)
    np.testing.assert_array_equal(resistance, np.swapaxes(resistance, -1, -2))
    np.linalg.cholesky(resistance)
    scale = 1 / np.sqrt(np.diagonal(resistance, axis1=-2, axis2=-1))
    normalized = resistance * scale[:, :, None] * scale[:, None, :]
    assert np.all(np.linalg.eigvalsh(normalized)[:, 0] > 0.5)


def test_resistance_entries_follow_the_gcb_convention():
    """At a table point R and the shear load carry the csv's functions with the prefactors of
    the brief's convention (6πμa, 6πμa², 8πμa², 8πμa³, 6πμa h G, 4πμa³ G), the y-block the
    x-block turned by 90° about z. Tolerance 1e-4: table reproduction."""
    k = 3
    gap_over_radius = TABLE_GAPS[k]
    f = {name: TABLE[name][k] for name in GCB_NAMES}
    mu, a, g = VISCOSITY, RADIUS, SHEAR_RATE
    h = a * (1 + gap_over_radius)
    resistance, load = sphere_wall_resistance(a * gap_over_radius, a, mu, g)
    normal, twist = brenner_direct(gap_over_radius), jeffery_direct(gap_over_radius)
    expected = np.zeros((6, 6))
    expected[0, 0] = expected[1, 1] = -6 * np.pi * mu * a * f["f_t"]
    expected[2, 2] = 6 * np.pi * mu * a * normal
    expected[0, 4] = -6 * np.pi * mu * a**2 * f["f_r"]
    expected[4, 0] = -8 * np.pi * mu * a**2 * f["t_t"]
    expected[1, 3] = 6 * np.pi * mu * a**2 * f["f_r"]
    expected[3, 1] = 8 * np.pi * mu * a**2 * f["t_t"]
    expected[3, 3] = expected[4, 4] = -8 * np.pi * mu * a**3 * f["t_r"]
    expected[5, 5] = 8 * np.pi * mu * a**3 * twist
    np.testing.assert_allclose(resistance, expected, rtol=1e-4, atol=0)
    expected_load = [
        6 * np.pi * mu * a * h * g * f["f_s"],
        0,
        0,
        0,
        4 * np.pi * mu * a**3 * g * f["t_s"],
        0,
    ]
    np.testing.assert_allclose(load, expected_load, rtol=1e-4, atol=0)


def test_far_from_the_wall_the_sphere_sees_stokes_drag():
    """At δ/a = 1e3 the wall corrections are ≤ 9/8 a/h = 1.1e-3: R ≈ diag(6πμa ×3, 8πμa³ ×3)
    and the load is Stokes drag at the local flow speed G h, 6πμa h G, and the vorticity torque
    4πμa³ G (tolerance 1.2e-3 relative). The order of magnitude of docs/design/overview.md: held
    still at contact, G = 100/s, the shear force is 6πμa h G f_s ≈ 80 pN."""
    mu, a, g = VISCOSITY, RADIUS, SHEAR_RATE
    resistance, load = sphere_wall_resistance(1e3 * a, a, mu, g)
    translation, rotation = 6 * np.pi * mu * a, 8 * np.pi * mu * a**3
    expected = np.diag([translation] * 3 + [rotation] * 3)
    np.testing.assert_allclose(np.diagonal(resistance), np.diagonal(expected), rtol=1.2e-3)
    assert np.max(np.abs(resistance - np.diag(np.diagonal(resistance)))) < 1e-9 * translation
    h = 1001 * a
    np.testing.assert_allclose(load[[0, 4]], [translation * h * g, 0.5 * rotation * g], rtol=1.2e-3)
    _, contact_load = sphere_wall_resistance(1e-3 * a, a, mu, g)
    assert 75 < contact_load[0] < 90


def test_dimensional_scaling():
    """At fixed δ/a, R's translation entries scale as μa, couplings as μa², rotations as μa³;
    the shear force as μ a h G (h ∝ a), the torque as μa³G. Doubling a, tripling μ and
    multiplying G by 5 must multiply them by 6, 12, 24, 60 and 120; losing a factor a (or a³)
    anywhere would break one of these by 2× or more. Tolerance 1e-12 (pure arithmetic)."""
    gap_over_radius = 0.1
    r1, load1 = sphere_wall_resistance(gap_over_radius * 5.0, 5.0, 1e-3, 100.0)
    r2, load2 = sphere_wall_resistance(gap_over_radius * 10.0, 10.0, 3e-3, 500.0)
    ratio = r2 / np.where(r1 == 0, 1, r1)
    translation, coupling, rotation = (0, 1, 2), ((0, 4), (4, 0), (1, 3), (3, 1)), (3, 4, 5)
    for i in translation:
        assert ratio[i, i] == pytest.approx(6, rel=1e-12)
    for i, j in coupling:
        assert ratio[i, j] == pytest.approx(12, rel=1e-12)
    for i in rotation:
        assert ratio[i, i] == pytest.approx(24, rel=1e-12)
    assert load2[0] / load1[0] == pytest.approx(60, rel=1e-12)
    assert load2[4] / load1[4] == pytest.approx(120, rel=1e-12)


def test_broadcasting_of_batched_inputs():
    """Inputs broadcast: gaps (3, 1) against radii (4,) give (3, 4, 6, 6) and (3, 4, 6)."""
    gaps = np.array([[0.1], [1.0], [10.0]])
    radii = np.array([1.0, 2.0, 4.0, 8.0])
    resistance, load = sphere_wall_resistance(gaps, radii, VISCOSITY, SHEAR_RATE)
    assert resistance.shape == (3, 4, 6, 6) and load.shape == (3, 4, 6)
    single, _ = sphere_wall_resistance(1.0, 4.0, VISCOSITY, SHEAR_RATE)
    np.testing.assert_array_equal(resistance[1, 2], single)


# ------------------------------------------------------------------------------ free motion


def test_free_motion_far_field():
    """Far from the wall a free sphere moves with the flow at its centre, U = G h, and spins at
    half the vorticity, Ω = G/2. The wall slows both at O(s³) (f_s/(−f_t) = 1 − 0.37 s³,
    t_s/(−t_r) = 1 − 0.5 s³, couplings O(s⁴)): tolerance s³ relative at δ/a = 10, 1e2, 1e3."""
    for gap_over_radius in (10.0, 1e2, 1e3):
        s = 1 / (1 + gap_over_radius)
        height = RADIUS * (1 + gap_over_radius)
        velocity, spin = free_motion(gap_over_radius * RADIUS, RADIUS, VISCOSITY, SHEAR_RATE)
        assert abs(velocity / (SHEAR_RATE * height) - 1) <= s**3
        assert abs(spin / (SHEAR_RATE / 2) - 1) <= s**3


@pytest.mark.parametrize("k", [2, 4])
def test_free_motion_at_a_table_point_by_hand(k):
    """Force- and torque-free: f_t U + a f_r Ω + h G f_s = 0, t_t U + a t_r Ω + (a/2) G t_s = 0
    (csv convention), solved here by hand from the table values. At δ/a = 0.0453 the sphere
    translates at 0.65 G h and slips (aΩ ≠ U). Tolerance 1e-4: table reproduction."""
    f = {name: TABLE[name][k] for name in GCB_NAMES}
    a, g = RADIUS, SHEAR_RATE
    h = a * (1 + TABLE_GAPS[k])
    matrix = np.array([[f["f_t"], a * f["f_r"]], [f["t_t"], a * f["t_r"]]])
    expected_velocity, expected_spin = np.linalg.solve(
        matrix, [-h * g * f["f_s"], -a / 2 * g * f["t_s"]]
    )
    velocity, spin = free_motion(a * TABLE_GAPS[k], a, VISCOSITY, g)
    assert velocity == pytest.approx(expected_velocity, rel=1e-4)
    assert spin == pytest.approx(expected_spin, rel=1e-4)
    if k == 2:
        assert 0.6 < velocity / (g * h) < 0.7
        assert abs(a * spin / velocity - 1) > 0.01


def test_free_motion_does_not_depend_on_viscosity():
    """Stokes flow is linear in μ on both sides: the free velocity is independent of it."""
    slow = free_motion(0.5, RADIUS, 1e-3, SHEAR_RATE)
    thick = free_motion(0.5, RADIUS, 7e-3, SHEAR_RATE)
    np.testing.assert_allclose(slow, thick, rtol=1e-14)


# ------------------------------------------------------------------------------ NumPy vs JAX

GAPS_ACROSS_ALL_PIECES = RADIUS * np.array(
    [1e-7, 5e-5, 1e-4, 1e-3, 3.202e-3, 0.02, 0.0453, 0.3, 1.0, 9.0677, 30.0, 999.0, 5e3]
)


def test_numpy_path_returns_float64_numpy():
    resistance, load = sphere_wall_resistance(np.float32(0.5), 5, 1e-3, 100)
    assert isinstance(resistance, np.ndarray) and resistance.dtype == np.float64
    assert isinstance(load, np.ndarray) and load.dtype == np.float64


def test_jax_float64_matches_numpy():
    """Same formulas on both paths: in float64 they agree to rounding (1e-12 relative)."""
    expected = sphere_wall_resistance(GAPS_ACROSS_ALL_PIECES, RADIUS, VISCOSITY, SHEAR_RATE)
    with jax.enable_x64(True):
        gaps = jnp.asarray(GAPS_ACROSS_ALL_PIECES, dtype=jnp.float64)
        resistance, load = jax.jit(sphere_wall_resistance)(gaps, RADIUS, VISCOSITY, SHEAR_RATE)
        assert resistance.dtype == jnp.float64
        np.testing.assert_allclose(resistance, expected[0], rtol=1e-12, atol=0)
        np.testing.assert_allclose(load, expected[1], rtol=1e-12, atol=0)


def test_jax_float32_matches_numpy_and_keeps_its_dtype():
    """float32 in, float32 out, equal to the float64 NumPy result to float32 rounding: ln(δ/a)
    carries 6e-8 |x| ≲ 1e-6 of error, amplified at most 12× by ln t_t ≈ −12 far away:
    tolerance 2e-5 relative (zeros exactly zero). Eager (unjitted) calls work too."""
    expected_resistance, expected_load = sphere_wall_resistance(
        GAPS_ACROSS_ALL_PIECES, RADIUS, VISCOSITY, SHEAR_RATE
    )
    expected_velocity, expected_spin = free_motion(
        GAPS_ACROSS_ALL_PIECES, RADIUS, VISCOSITY, SHEAR_RATE
    )
    gaps = jnp.asarray(GAPS_ACROSS_ALL_PIECES, dtype=jnp.float32)

    @jax.jit
    def everything(gaps):
        return (
            *sphere_wall_resistance(gaps, RADIUS, VISCOSITY, SHEAR_RATE),
            *free_motion(gaps, RADIUS, VISCOSITY, SHEAR_RATE),
        )

    resistance, load, velocity, spin = everything(gaps)
    assert resistance.dtype == load.dtype == velocity.dtype == spin.dtype == jnp.float32
    np.testing.assert_allclose(resistance, expected_resistance, rtol=2e-5, atol=0)
    np.testing.assert_allclose(load, expected_load, rtol=2e-5, atol=0)
    np.testing.assert_allclose(velocity, expected_velocity, rtol=2e-5)
    np.testing.assert_allclose(spin, expected_spin, rtol=2e-5)
    eager = resistance_functions(jnp.float32(0.3))
    assert eager.normal.dtype == jnp.float32
    assert float(eager.normal) == pytest.approx(float(resistance_functions(0.3).normal), rel=1e-6)


def test_jit_vmap_and_grad():
    """The functions jit, vmap over cells (scalars inside) and differentiate in the gap: the
    gradient is finite in every piece (contact continuation, spline, far field, and exactly at
    the joins δ/a = 1e-4, 3.202e-3, 9.0677, where a `clip` would halve it), equals the central
    finite difference of the float64 NumPy path (to 1e-6: relative step 1e-6, error ~1e-12),
    and dR_zz/dδ < 0 (λ falls with the gap)."""
    batched = jax.jit(jax.vmap(sphere_wall_resistance, in_axes=(0, None, None, None)))
    gaps = jnp.asarray(GAPS_ACROSS_ALL_PIECES, dtype=jnp.float32)
    resistance, load = batched(gaps, RADIUS, VISCOSITY, SHEAR_RATE)
    assert resistance.shape == (len(gaps), 6, 6) and load.shape == (len(gaps), 6)
    direct, _ = jax.jit(sphere_wall_resistance)(gaps, RADIUS, VISCOSITY, SHEAR_RATE)
    np.testing.assert_allclose(resistance, direct, rtol=1e-6)

    def normal_resistance_and_shear_force(gap):
        resistance, load = sphere_wall_resistance(gap, RADIUS, VISCOSITY, SHEAR_RATE)
        return jnp.stack([resistance[2, 2], load[0]])

    # Steps: 1e-6 δ for R_zz (a function of δ/a alone); 1e-6 δ + 1e-9 a for the shear force,
    # ∝ h f_s, since 1e-6 δ alone would be lost in rounding h = a + δ at the smallest gaps.
    gaps64 = GAPS_ACROSS_ALL_PIECES
    steps = np.stack([1e-6 * gaps64, 1e-6 * gaps64 + 1e-9 * RADIUS], axis=-1)

    def numpy_values(gap):
        resistance, load = sphere_wall_resistance(gap, RADIUS, VISCOSITY, SHEAR_RATE)
        return np.stack([resistance[:, 2, 2], load[:, 0]], axis=-1)

    numeric = np.stack(
        [
            (numpy_values(gaps64 + steps[:, k])[:, k] - numpy_values(gaps64 - steps[:, k])[:, k])
            / (2 * steps[:, k])
            for k in range(2)
        ],
        axis=-1,
    )
    with jax.enable_x64(True):
        gaps64 = jnp.asarray(GAPS_ACROSS_ALL_PIECES, dtype=jnp.float64)
        forward = jax.vmap(jax.jacfwd(normal_resistance_and_shear_force))
        gradient = np.asarray(jax.jit(forward)(gaps64))
        reverse = jax.vmap(jax.grad(lambda g: normal_resistance_and_shear_force(g)[0]))
        reverse = np.asarray(jax.jit(reverse)(gaps64))
    assert np.all(np.isfinite(gradient)) and np.all(gradient[:, 0] < 0)
    np.testing.assert_allclose(gradient, numeric, rtol=1e-6)
    np.testing.assert_allclose(reverse, gradient[:, 0], rtol=1e-12)
    float32_gradient = jax.jit(
        jax.vmap(
            jax.grad(lambda g: sphere_wall_resistance(g, RADIUS, VISCOSITY, SHEAR_RATE)[0].sum())
        )
    )(gaps)
    assert bool(jnp.all(jnp.isfinite(float32_gradient)))
