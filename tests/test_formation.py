"""Bond formation over the contact disk (jaxad.physics.formation; docs/design/algorithms.md,
item 1).

What is checked, each against an independent computation:
- the closed-form rate integral against dense Gauss–Legendre quadrature of the Dembo on rate
  (`jaxad.physics.kinetics.dembo_on_rate`, whose own closed form tests/test_kinetics.py checks);
- the fast path (Poisson count from `formation_rate`, separations from `sample_separation`,
  anchors from `anchor_from_separation`) against the literal per-molecule algorithm of the
  classic adhesive-dynamics code, in distribution: counts, separations, radii, x positions;
- the sampler in its tail regime, at and beyond the cutoff, and in float32 far in the tails;
- the depletion of the rate by bonds already formed.

Statistical tests use fixed seeds, so they are deterministic. Their tolerances are 4.5 standard
errors (two-sided probability 7e-6 under the null hypothesis) or a KS / chi-square p-value above
ALPHA = 1e-4; with the ~60 KS / chi-square and ~50 mean assertions of the default run, a correct
code would fail one of them for fewer than 1 in 100 choices of seeds.

Units: µm, s, pN (pN/µm for σ, pN·µm for kT).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxad.physics import formation, kinetics
from jaxad.units import ANGSTROM, DYN_PER_CM, NANOMETRE, thermal_energy

KT = thermal_energy(298.0)  # pN·µm
TIP_RADIUS = 5.175  # µm, a + ε_s of the default cell (5 µm + 175 nm)
REST = 20 * NANOMETRE  # λ
SIGMA = 100 * DYN_PER_CM  # default σ, 1e5 pN/µm
ON_RATE = 84.0  # 1/s, selectin k_f0
WIDTH = math.sqrt(KT / SIGMA)  # 2.03e-4 µm: the Gaussian width of k_f
ALPHA = 1e-4  # significance of every KS / chi-square test (module docstring)
Z_MAX = 4.5  # standard errors allowed on every mean (module docstring)


def cutoff(gamma, sigma=SIGMA):
    """s_c = λ + |γ| + CUTOFF_WIDTHS · sqrt(kT/σ), the documented rim of the contact disk."""
    return REST + abs(gamma) + formation.CUTOFF_WIDTHS * math.sqrt(KT / sigma)


def on_rate(s, gamma, sigma=SIGMA, k0=ON_RATE):
    return kinetics.dembo_on_rate(k0, gamma, sigma, REST, s, KT)


# ------------------------------------------------------------------------------------------
# Independent quadrature of k_f(s): composite Gauss–Legendre with breakpoints at the kink λ and
# at the two Gaussian centres λ ± γ, and subintervals of at most WIDTH / 8. On every
# subinterval k_f is analytic (a Gaussian); within 10 widths of its centre, where all of the
# integral lies, its logarithm changes by ≤ 1.3 per subinterval, which 8 nodes integrate to
# ~1e-16 (checked: 16 subintervals per width with 12 nodes changes no result by > 1e-15).
# ------------------------------------------------------------------------------------------
GL_NODES, GL_WEIGHTS = np.polynomial.legendre.leggauss(8)


def subinterval_edges(lo, hi, gamma, sigma):
    width = math.sqrt(KT / sigma)
    breaks = sorted({lo, hi} | {b for b in (REST, REST - gamma, REST + gamma) if lo < b < hi})
    edges = [np.linspace(a, b, max(1, math.ceil((b - a) / (width / 8))) + 1)[:-1]
             for a, b in zip(breaks[:-1], breaks[1:], strict=True)]
    return np.append(np.concatenate(edges), hi)


def gauss_legendre(function, lower, upper):
    """∫ function over [lower, upper] elementwise (arrays of intervals), 8 nodes each."""
    half = 0.5 * (upper - lower)
    nodes = 0.5 * (upper + lower)[..., None] + half[..., None] * GL_NODES
    return half * np.sum(GL_WEIGHTS * function(nodes), axis=-1)


def quadrature_integral(gap, gamma, sigma=SIGMA, weight=None):
    """2π a_tip ∫_ε^{s_c} k_f(s) [weight(s)] ds by quadrature (0 when ε ≥ s_c)."""
    top = cutoff(gamma, sigma)
    if gap >= top:
        return 0.0
    edges = subinterval_edges(gap, top, gamma, sigma)
    integrand = lambda s: on_rate(s, gamma, sigma) * (1.0 if weight is None else weight(s))  # noqa: E731
    return 2 * math.pi * TIP_RADIUS * float(np.sum(gauss_legendre(integrand, edges[:-1],
                                                                  edges[1:])))


def reference_cdf(gap, gamma, sigma=SIGMA):
    """CDF of s ∝ k_f(s) on [ε, s_c], by quadrature, as a vectorized callable (for kstest)."""
    edges = subinterval_edges(gap, cutoff(gamma, sigma), gamma, sigma)
    rate = lambda s: on_rate(s, gamma, sigma)  # noqa: E731
    pieces = gauss_legendre(rate, edges[:-1], edges[1:])
    below = np.concatenate([[0.0], np.cumsum(pieces)])
    total = below[-1]

    def cdf(s):
        s = np.clip(np.asarray(s, np.float64), edges[0], edges[-1])
        k = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, len(pieces) - 1)
        return (below[k] + gauss_legendre(rate, edges[k], s)) / total

    return cdf


# ------------------------------------------------------------------------------------------
# 1. Closed form against quadrature
# ------------------------------------------------------------------------------------------
GAMMAS = (0.0, 0.39 * ANGSTROM, 4 * ANGSTROM)
SIGMAS = (1 * DYN_PER_CM, 100 * DYN_PER_CM)


def gap_grid(gamma, sigma):
    """0, 3 nm, 19.5 nm, λ, λ + 2.5 widths (right piece only), and 1 nm beyond s_c."""
    width = math.sqrt(KT / sigma)
    return (0.0, 3 * NANOMETRE, 19.5 * NANOMETRE, REST, REST + 2.5 * width,
            cutoff(gamma, sigma) + 1 * NANOMETRE)


CLOSED_FORM_CASES = [(gap, gamma, sigma) for sigma in SIGMAS for gamma in GAMMAS
                     for gap in gap_grid(gamma, sigma)]


@pytest.mark.parametrize(("gap", "gamma", "sigma"), CLOSED_FORM_CASES)
def test_closed_form_integral_matches_quadrature_float64(gap, gamma, sigma):
    """formation_rate_integral = 2π a_tip ∫_ε^{s_c} k_f ds (NumPy float64).

    Tolerance 1e-6 relative, far above float64 rounding; measured ≤ 1.4e-14 (rounding of the
    ndtr differences). Beyond s_c both are exactly 0."""
    reference = quadrature_integral(gap, gamma, sigma)
    closed = formation.formation_rate_integral(gap, TIP_RADIUS, ON_RATE, gamma, sigma, REST, KT)
    if reference == 0.0:
        assert closed == 0.0
    else:
        assert closed == pytest.approx(reference, rel=1e-6)


def test_closed_form_integral_matches_quadrature_float32_jax():
    """The same closed form traced by JAX in float32, on the whole grid at once.

    The reference is the float64 quadrature at the float32-rounded inputs, so only the float32
    arithmetic is measured: ndtr of float32 arguments and the difference of two CDFs carry a
    few ulps (6e-8 each); measured ≤ 3.8e-6 where the piece is a thin tail above λ, ≤ 5e-7
    elsewhere. Tolerance 1e-5."""
    rounded = [tuple(float(np.float32(v)) for v in case) for case in CLOSED_FORM_CASES]
    gaps, gammas, sigmas = (jnp.asarray(column, jnp.float32) for column in zip(*rounded,
                                                                              strict=True))
    closed = jax.jit(jax.vmap(
        lambda gap, gamma, sigma: formation.formation_rate_integral(
            gap, jnp.float32(TIP_RADIUS), jnp.float32(ON_RATE), gamma, sigma,
            jnp.float32(REST), jnp.float32(KT))
    ))(gaps, gammas, sigmas)
    assert closed.dtype == jnp.float32
    closed = np.asarray(closed, np.float64)
    for value, (gap, gamma, sigma) in zip(closed, rounded, strict=True):
        reference = quadrature_integral(gap, gamma, sigma)
        if reference == 0.0:
            assert value == 0.0
        else:
            assert value == pytest.approx(reference, rel=1e-5), (gap, gamma, sigma)


# ------------------------------------------------------------------------------------------
# 2. The fast path against the literal per-molecule algorithm
# ------------------------------------------------------------------------------------------
DT = 1e-7  # s, the classic algorithm's step: k_f dt ≤ 6e-5 here, so the second-order term
#            (k_f dt)²/2 of 1 − exp(−k_f dt) is ≤ 3e-5 of the count, far below its SE.
MOLECULES = 50  # molecules on the disk per trial (the count is ∝ molecules × trials only)


def sphere_separation(radius_squared, gap):
    """Exact s(r) = ε + a_tip − sqrt(a_tip² − r²), in the cancellation-free form."""
    return gap + radius_squared / (TIP_RADIUS + np.sqrt(TIP_RADIUS**2 - radius_squared))


def disk_radius_squared(gap, gamma):
    """r_c² of the exact-sphere disk s(r) ≤ s_c: (s_c − ε)(2 a_tip − (s_c − ε))."""
    height = cutoff(gamma) - gap
    return height * (2 * TIP_RADIUS - height)


def per_molecule_thinned(rng, molecule_steps, gap, gamma, dt=DT):
    """The classic per-molecule algorithm (Hammer & Apte 1992) over `molecule_steps` tests.

    Each of M molecules per step sits uniformly on the flat wall inside the disk r ≤ r_c, where
    the bump-tip sphere is within s_c of the wall, and forms a bond when its own uniform u
    satisfies u < p(s) = 1 − exp(−k_f(s(r)) dt). Geometry: the exact sphere s(r) (not the
    fast path's paraboloid), because it is the true geometry and the one
    `anchor_from_separation` claims to reproduce; the fast path's paraboloid area element then
    differs by (s − ε)/a_tip ≤ 4e-3, which the count comparison allows for.

    Done literally this needs 1e11–1e12 uniforms. It is thinned exactly: p(s) ≤ p_max = 1 −
    exp(−k_max dt) with k_max = k_f0 e^(σγ²/2kT) the global peak of k_f, so only molecules with
    u < p_max can form; their number is Binomial(tests, p_max), their u is uniform on
    [0, p_max) and independent of their position, which is drawn only for them. Then
    P(form) = p_max · p(s)/p_max = p(s), the literal algorithm's law (also checked directly by
    `test_thinned_per_molecule_equals_literal`). Trials are pooled: they are independent.

    Returns (s, r, x) of the formed bonds, and their count.
    """
    peak = ON_RATE * math.exp(SIGMA * gamma**2 / (2 * KT))
    peak_probability = -math.expm1(-peak * dt)
    candidates = rng.binomial(molecule_steps, peak_probability)
    radius_squared = rng.random(candidates) * disk_radius_squared(gap, gamma)
    uniform = rng.random(candidates) * peak_probability
    angle = 2 * math.pi * rng.random(candidates)
    separation = sphere_separation(radius_squared, gap)
    formed = uniform < -np.expm1(-on_rate(separation, gamma) * dt)
    radius = np.sqrt(radius_squared[formed])
    return separation[formed], radius, radius * np.cos(angle[formed]), int(formed.sum())


def per_molecule_literal(rng, molecules, trials, gap, gamma, dt):
    """The same algorithm with no thinning: every molecule of every trial gets a position and
    its own uniform (vectorized over a (trials, molecules) array)."""
    radius_squared = rng.random((trials, molecules)) * disk_radius_squared(gap, gamma)
    separation = sphere_separation(radius_squared, gap)
    formed = rng.random((trials, molecules)) < -np.expm1(-on_rate(separation, gamma) * dt)
    return separation[formed], int(formed.sum())


def fast_path_rate(gap, gamma, molecules=MOLECULES):
    """Bonds/s of the fast path for M molecules in the disk: ρ = M / A_c, no bond yet."""
    integral = formation.formation_rate_integral(gap, TIP_RADIUS, ON_RATE, gamma, SIGMA, REST,
                                                 KT)
    area = formation.contact_disk_area(gap, TIP_RADIUS, cutoff(gamma))
    return formation.formation_rate(molecules / area, 0, integral, area)


def fast_path_positions(uniforms, gap, gamma):
    """(s, r, x) of new bonds from the fast path fed with uniforms (piece, position, angle);
    NumPy or JAX, whichever `uniforms` is (JAX: constants cast to the uniforms' dtype)."""
    xp = jnp if isinstance(uniforms, jax.Array) else np
    cast = (lambda v: jnp.asarray(v, uniforms.dtype)) if xp is jnp else float  # noqa: E731
    separation = formation.sample_separation(uniforms[0], uniforms[1], gap, gamma, cast(SIGMA),
                                             cast(REST), cast(KT))
    x, y = formation.anchor_from_separation(separation, gap, cast(TIP_RADIUS), uniforms[2])
    return separation, xp.sqrt(x**2 + y**2), x


def sphere_expected_ratio(gap, gamma):
    """Expected per-molecule count on the exact sphere over the fast path's, by quadrature.

    Per molecule, the exact disk has area A_sph = π r_c² and area element 2π (a_tip − (s − ε))
    ds; the fast path, ρ = M / A_c with A_c = 2π a_tip (s_c − ε) and element 2π a_tip ds. The
    ratio is (A_c / A_sph) · ∫k_f (1 − (s−ε)/a_tip) ds / ∫k_f ds (k_f dt ≪ 1, see DT)."""
    area_paraboloid = 2 * math.pi * TIP_RADIUS * (cutoff(gamma) - gap)
    area_sphere = math.pi * disk_radius_squared(gap, gamma)
    tilted = quadrature_integral(gap, gamma, weight=lambda s: 1 - (s - gap) / TIP_RADIUS)
    return area_paraboloid / area_sphere * tilted / quadrature_integral(gap, gamma)


def compare_positions(mc, fast, label):
    """Two-sample KS and means within SE for every coordinate; chi-square on s histograms."""
    for name, a, b in zip(("s", "r", "x"), mc, fast, strict=True):
        ks = stats.ks_2samp(a, b)
        assert ks.pvalue > ALPHA, (label, name, ks)
        se = math.sqrt(a.var() / len(a) + b.var() / len(b))
        assert abs(a.mean() - b.mean()) <= Z_MAX * se, (label, name, a.mean(), b.mean(), se)
    # 20 bins of equal pooled count: expected counts ≥ 500, so the chi-square law holds
    edges = np.quantile(np.concatenate([mc[0], fast[0]]), np.linspace(0, 1, 21))
    edges[0], edges[-1] = -np.inf, np.inf
    table = np.stack([np.histogram(mc[0], edges)[0], np.histogram(fast[0], edges)[0]])
    chi2 = stats.chi2_contingency(table)
    assert chi2.pvalue > ALPHA, (label, chi2)


MC_GAPS = (3 * NANOMETRE, 15 * NANOMETRE, 19.9 * NANOMETRE)
MC_GAMMAS = (0.39 * ANGSTROM, 4 * ANGSTROM)
MC_CASES = [(gap, gamma) for gamma in MC_GAMMAS for gap in MC_GAPS]


def check_against_per_molecule(gap, gamma, events, seed):
    """Counts and positions of the per-molecule algorithm vs the fast path (~`events` bonds)."""
    rng = np.random.default_rng(seed)
    rate = fast_path_rate(gap, gamma)
    # trials sized from the fast rate so that ~`events` bonds form; the expectation below is
    # the fast path's own prediction for exactly this many molecule-steps
    trials = math.ceil(events / (rate * DT))
    expected = rate * DT * trials
    s, r, x, count = per_molecule_thinned(rng, MOLECULES * trials, gap, gamma)

    # (a) counts. Poisson SE sqrt(expected) (Binomial with p ≤ 6e-5: variance = mean to 6e-5).
    # The fast path's paraboloid differs from the exact sphere by the factor g, computed by
    # quadrature, which the module bounds by (s_c − ε)/a_tip; the count may differ by that
    # bound beyond 4.5 SE, and agrees with g·expected within 4.5 SE.
    ratio = sphere_expected_ratio(gap, gamma)
    bound = (cutoff(gamma) - gap) / TIP_RADIUS
    assert abs(ratio - 1) <= bound
    se = math.sqrt(expected)
    assert abs(count - expected) <= Z_MAX * se + bound * expected, (count, expected)
    assert abs(count - ratio * expected) <= Z_MAX * math.sqrt(ratio * expected)

    # (b) positions, fast path in NumPy float64 and in JAX float32 (jax.random uniforms)
    uniforms = rng.random((3, count))
    compare_positions((s, r, x), fast_path_positions(uniforms, gap, gamma), ("float64", gap))
    keys = jax.random.split(jax.random.key(seed), 3)
    uniforms32 = jnp.stack([jax.random.uniform(k, (count,), jnp.float32) for k in keys])
    fast32 = jax.jit(fast_path_positions)(uniforms32, jnp.float32(gap), jnp.float32(gamma))
    assert all(v.dtype == jnp.float32 for v in fast32)
    compare_positions((s, r, x), tuple(np.asarray(v, np.float64) for v in fast32),
                      ("float32", gap))
    return count, expected, ratio


@pytest.mark.parametrize("case", range(len(MC_CASES)))
def test_fast_path_matches_per_molecule_algorithm(case):
    """50,000 formations per case (SE 0.45% on the count); the slow test repeats with 500,000.

    Measured (seeds 10–15): count / fast-path prediction − 1 from −0.43% to −0.06% (each within
    1.0 SE), −0.24% ± 0.18% pooled over the six cases; KS p-values ≥ 0.18 (float64 path)."""
    check_against_per_molecule(*MC_CASES[case], 50_000, seed=10 + case)


@pytest.mark.slow
@pytest.mark.parametrize("case", range(len(MC_CASES)))
def test_fast_path_matches_per_molecule_algorithm_large(case):
    """500,000 formations per case (SE 0.14% on the count).

    Measured (seeds 20–25): count / prediction − 1 from −0.14% to +0.04% (each within 1.0 SE),
    −0.04% ± 0.06% pooled (3e6 formations); KS p-values ≥ 0.13 (float64 path)."""
    check_against_per_molecule(*MC_CASES[case], 500_000, seed=20 + case)


def test_thinned_per_molecule_equals_literal():
    """The thinning of `per_molecule_thinned` is exact: against the unthinned algorithm run
    with its own uniform per molecule (5e6 molecule tests at dt = 1e-4 s, where k_f dt ≤ 0.06;
    ~15,000 formations each), the counts agree within 4.5 SE of their difference (Poisson,
    sqrt(N1 + N2)) and the separations pass a two-sample KS test. Measured: 15,396 vs 15,348
    (0.27 SE), KS p = 0.38."""
    gap, gamma, dt = 3 * NANOMETRE, 4 * ANGSTROM, 1e-4
    rng = np.random.default_rng(3)
    literal_s, literal_count = per_molecule_literal(rng, MOLECULES, 100_000, gap, gamma, dt)
    thinned_s, _, _, thinned_count = per_molecule_thinned(rng, MOLECULES * 100_000, gap,
                                                          gamma, dt)
    assert literal_count > 10_000  # the comparison has power (SE of the ratio ≤ 1.5%)
    assert abs(literal_count - thinned_count) <= Z_MAX * math.sqrt(literal_count
                                                                  + thinned_count)
    assert stats.ks_2samp(literal_s, thinned_s).pvalue > ALPHA


def test_anchor_radius_is_the_exact_sphere_radius():
    """anchor_from_separation inverts the exact sphere s(r) = ε + a_tip − sqrt(a_tip² − r²).

    Deterministic. float64: r to 1e-12 relative (rounding of a square root of a product) and
    the polar angle 2πu to 1e-12. float32: against the float64 formula evaluated at the same
    float32 inputs (the rounding of s to float32 itself moves r by up to 5e-5 relative at
    r = 5 nm, a property of the input, not of the function), to 1e-6 relative: h = s − ε and
    r = sqrt(h (2 a_tip − h)) each add a few ulps (6e-8)."""
    gap = 3 * NANOMETRE
    radius = np.linspace(0.0, 0.45, 91)
    separation = sphere_separation(radius**2, gap)
    angle_uniform = np.linspace(0, 1, 91, endpoint=False)
    x, y = formation.anchor_from_separation(separation, gap, TIP_RADIUS, angle_uniform)
    np.testing.assert_allclose(np.hypot(x, y), radius, rtol=1e-12, atol=1e-15)
    turned = np.mod(np.arctan2(y, x), 2 * np.pi)[1:] / (2 * np.pi)
    np.testing.assert_allclose(turned, angle_uniform[1:], rtol=0, atol=1e-12)

    s32, gap32, tip32 = (np.float32(v) for v in (separation, gap, TIP_RADIUS))
    x32, y32 = formation.anchor_from_separation(jnp.asarray(s32), jnp.asarray(gap32),
                                                jnp.asarray(tip32), jnp.asarray(angle_uniform,
                                                                                jnp.float32))
    assert x32.dtype == jnp.float32
    height = s32.astype(np.float64) - np.float64(gap32)
    exact = np.sqrt(height * (2 * np.float64(tip32) - height))
    np.testing.assert_allclose(np.hypot(np.asarray(x32, np.float64), np.asarray(y32, np.float64)),
                               exact, rtol=1e-6, atol=0)


# ------------------------------------------------------------------------------------------
# 3. Sampler edge cases
# ------------------------------------------------------------------------------------------
EDGE_CASES = [
    # (gap, γ): the right piece alone, its lower bound 3 and 4.5 widths above its centre (tail)
    (REST + 0.39 * ANGSTROM + 3 * WIDTH, 0.39 * ANGSTROM),
    (REST + 0.39 * ANGSTROM + 4.5 * WIDTH, 0.39 * ANGSTROM),
    # both pieces, the left one [ε, λ] above its centre λ − γ (the mirrored inversion)
    (REST - 2 * ANGSTROM, 4 * ANGSTROM),
    # both pieces at the default-like gap: the left piece 85 widths long, its tail at ε
    (3 * NANOMETRE, 0.0),
]


def sample_both_precisions(gap, gamma, count, seed):
    """Sampled separations in NumPy float64 and JAX float32 from independent uniforms."""
    rng = np.random.default_rng(seed)
    s64 = formation.sample_separation(rng.random(count), rng.random(count), gap, gamma, SIGMA,
                                      REST, KT)
    k1, k2 = jax.random.split(jax.random.key(seed))
    s32 = jax.jit(formation.sample_separation)(
        jax.random.uniform(k1, (count,), jnp.float32),
        jax.random.uniform(k2, (count,), jnp.float32),
        jnp.float32(gap), jnp.float32(gamma), jnp.float32(SIGMA), jnp.float32(REST),
        jnp.float32(KT))
    assert s32.dtype == jnp.float32
    return s64, np.asarray(s32, np.float64)


@pytest.mark.parametrize(("gap", "gamma"), EDGE_CASES)
def test_sampler_follows_truncated_law(gap, gamma):
    """Samples lie in [ε, s_c] and follow s ∝ k_f(s) on [ε, s_c] (one-sample KS against the
    quadrature CDF, 20,000 samples: detects a CDF error of 0.016; p > ALPHA).

    Bounds: float64 exactly; float32 within 2 ulps of s_c and ε (2 × 1.9e-9 µm), the rounding
    of the bounds themselves."""
    top = cutoff(gamma)
    cdf = reference_cdf(gap, gamma)
    for s, slack in zip(sample_both_precisions(gap, gamma, 20_000, seed=4), (0.0, 4e-9),
                        strict=True):
        assert np.all(np.isfinite(s))
        assert s.min() >= gap - slack and s.max() <= top + slack
        assert stats.kstest(s, cdf).pvalue > ALPHA


def test_sampler_tail_matches_truncated_normal():
    """Tail regime, ε = λ + γ + 3 widths: the law is the normal of centre λ + γ and width w
    truncated to [ε, s_c] (scipy.stats.truncnorm, a second independent reference); KS p > ALPHA,
    and the mean within 4.5 SE of the truncated normal's mean."""
    gamma = 0.39 * ANGSTROM
    gap = REST + gamma + 3 * WIDTH
    law = stats.truncnorm(3.0, formation.CUTOFF_WIDTHS, loc=REST + gamma, scale=WIDTH)
    for s in sample_both_precisions(gap, gamma, 20_000, seed=5):
        assert stats.kstest(s, law.cdf).pvalue > ALPHA
        assert abs(s.mean() - law.mean()) <= Z_MAX * law.std() / math.sqrt(len(s))


def beyond_cutoff_outputs(gap, gamma, uniforms):
    """(area, rate integral, rate at ρ = 10/µm², samples) at ε = max(gap, s_c) (any backend)."""
    xp = jnp if isinstance(uniforms, jax.Array) else np
    g, a, k0, gm, sg, lam, kt = (xp.asarray(v, uniforms.dtype)
                                 for v in (gap, TIP_RADIUS, ON_RATE, gamma, SIGMA, REST, KT))
    top = formation.cutoff_separation(lam, gm, sg, kt)
    g = xp.maximum(g, top)  # rounding of s_c (float32, or pow vs sqrt) must not put ε below it
    area = formation.contact_disk_area(g, a, top)
    integral = formation.formation_rate_integral(g, a, k0, gm, sg, lam, kt)
    rate = formation.formation_rate(xp.asarray(10.0, uniforms.dtype), 0, integral, area)
    samples = formation.sample_separation(uniforms, uniforms, g, gm, sg, lam, kt)
    return area, integral, rate, samples, g


@pytest.mark.parametrize("beyond", [0.0, 0.1 * NANOMETRE, 5 * NANOMETRE])
def test_no_formation_at_or_beyond_cutoff(beyond):
    """ε ≥ s_c: the disk is empty, so area, rate integral and rate are exactly 0 (no tiny
    positive leak), in NumPy float64 and JAX float32; the sampler still returns a finite
    separation (it is evaluated every step, used only if an event fires), namely ε."""
    gamma = 0.39 * ANGSTROM
    gap = cutoff(gamma) + beyond
    uniforms = np.array([0.0, 0.5, 0.999])
    for outputs in (beyond_cutoff_outputs(gap, gamma, uniforms),
                    jax.jit(beyond_cutoff_outputs)(gap, gamma, jnp.asarray(uniforms,
                                                                           jnp.float32))):
        area, integral, rate, samples, g = (np.asarray(v) for v in outputs)
        assert area == 0.0 and integral == 0.0 and rate == 0.0
        assert np.all(np.isfinite(samples))
        np.testing.assert_array_equal(samples, g)


def test_float32_sampler_far_in_the_tails():
    """float32 with extreme uniforms (0, 2^-24, 1e-7, 1/2, the largest float32 below 1) over
    gaps from 0 to just below s_c, γ ∈ {0, 0.39, 4} Å and σ ∈ {1, 100} dyn/cm: every sample is
    finite and within [ε, s_c] (2 ulps of slack for the rounding of the bounds), and agrees
    with the float64 sample for the same (float32) uniforms and inputs within 2 ulps of s
    (4e-9 µm = 2e-5 widths at 100 dyn/cm): float32 keeps its last bits even where the inverted
    probability is 1e-7 of a piece. Measured worst 1.5e-9 µm."""
    extremes = np.array([0.0, 2.0**-24, 1e-7, 0.5, 1 - 2.0**-24], np.float32)
    piece, position = (a.ravel() for a in np.meshgrid(extremes, extremes))
    sample32 = jax.jit(formation.sample_separation)
    worst = 0.0  # µm
    for sigma in SIGMAS:
        width = math.sqrt(KT / sigma)
        for gamma in GAMMAS:
            top = cutoff(gamma, sigma)
            for gap in (0.0, 3 * NANOMETRE, REST - gamma - 0.5 * width, REST,
                        REST + gamma + 4.9 * width, top - 0.01 * width):
                s32 = np.asarray(sample32(
                    jnp.asarray(piece), jnp.asarray(position), *(jnp.float32(v) for v in (
                        gap, gamma, sigma, REST, KT))), np.float64)
                s64 = formation.sample_separation(
                    piece.astype(np.float64), position.astype(np.float64),
                    *(float(np.float32(v)) for v in (gap, gamma, sigma, REST, KT)))
                assert np.all(np.isfinite(s32))
                assert s32.min() >= gap - 4e-9 and s32.max() <= top + 4e-9
                worst = max(worst, np.max(np.abs(s32 - s64)))
    assert worst <= 4e-9


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_quantile_derivative_is_the_inverse_functions(dtype):
    """The sampler's normal quantile keeps `ndtri`'s values and has the inverse function's
    derivative dx/dp = 1/φ(x) (φ the standard normal density, scipy in float64), to 1e-5
    relative in float32 (ndtri's own error and the rounding of exp) and 1e-12 in float64,
    from p = 1e-18 to 1 − 1e-7. Deeper in the tail (p = 1e-30, x = −11.5) the derivative is
    the documented cap sqrt(2π) e^40; at p = 0 (x = −∞, where the sampler's clip takes over)
    it is finite, so a zero cotangent stays 0 (no 0 × ∞ = NaN)."""
    from jax.scipy.special import ndtri

    with jax.enable_x64(dtype == jnp.float64):
        probabilities = np.concatenate([10.0 ** -np.arange(18.0, 0.0, -1.0),
                                        np.linspace(0.05, 0.95, 19), [1 - 1e-5, 1 - 1e-7]])
        p = jnp.asarray(probabilities, dtype)
        quantile = formation._normal_quantile
        np.testing.assert_array_equal(np.asarray(jax.jit(quantile)(p)),
                                      np.asarray(jax.jit(ndtri)(p)))
        derivative = np.asarray(jax.vmap(jax.grad(quantile))(p), np.float64)
        p64 = np.asarray(p, np.float64)
        expected = 1.0 / stats.norm.pdf(stats.norm.ppf(p64))
        np.testing.assert_allclose(derivative, expected,
                                   rtol=1e-5 if dtype == jnp.float32 else 1e-12)
        cap = math.sqrt(2 * math.pi) * math.exp(formation.QUANTILE_DERIVATIVE_MAX_EXPONENT)
        deep = float(jax.grad(quantile)(jnp.asarray(1e-30, dtype)))
        assert deep == pytest.approx(cap, rel=1e-5)
        clipped = jax.grad(lambda q: jnp.maximum(quantile(q), -1.0))(jnp.asarray(0.0, dtype))
        assert float(clipped) == 0.0
        assert float(jax.grad(quantile)(jnp.asarray(0.0, dtype))) == pytest.approx(cap, rel=1e-5)


# ------------------------------------------------------------------------------------------
# 4. Depletion by bound molecules
# ------------------------------------------------------------------------------------------
def test_formation_rate_depletes_linearly_and_clips_at_zero():
    """rate(n) = (ρ − n / A_c) ∫k_f dA: it starts at ρ ∫k_f dA, falls by ∫k_f dA / A_c per
    bound molecule (each removes one molecule of the disk's mean rate), reaches 0 when all
    ρ A_c molecules are bound and is exactly 0 beyond (clipped, never negative). float64 to
    1e-12 (rounding), float32 to 1e-6 relative of the zero-bond rate (ulps of the product)."""
    gap, gamma, density = 3 * NANOMETRE, 0.39 * ANGSTROM, 10.0
    integral = formation.formation_rate_integral(gap, TIP_RADIUS, ON_RATE, gamma, SIGMA, REST,
                                                 KT)
    area = formation.contact_disk_area(gap, TIP_RADIUS, cutoff(gamma))
    assert area == pytest.approx(2 * math.pi * TIP_RADIUS * (cutoff(gamma) - gap), rel=1e-14)
    molecules = density * area  # 36.7 molecules in the disk
    bound = np.arange(0, 60)
    expected = np.maximum(integral * (density - bound / area), 0.0)
    for xp_cast, rtol in ((np.float64, 1e-12), (jnp.float32, 1e-6)):
        rate = np.asarray(formation.formation_rate(
            xp_cast(density), jnp.asarray(bound) if xp_cast is jnp.float32 else bound,
            xp_cast(integral), xp_cast(area)), np.float64)
        np.testing.assert_allclose(rate, expected, rtol=0, atol=rtol * density * integral)
        assert np.all(rate >= 0.0)
        assert np.all(rate[bound > molecules] == 0.0)
    slope = np.diff(formation.formation_rate(density, bound, integral, area)[bound < molecules])
    np.testing.assert_allclose(slope, -integral / area, rtol=1e-9)
    assert formation.formation_rate(density, 0, integral, area) == pytest.approx(
        density * integral, rel=1e-15)


def test_more_formation_candidates_per_step_change_nothing():
    """Formations in a step are a prefix of the pre-drawn events: a candidate fires only if
    every earlier one did (jaxad.step._formation_events). So allowing more candidates per step
    than ever fire must leave every seed's run unchanged: events, bonds and velocity identical.
    (A step that let a later, shorter Exp(1) gap fire after an earlier one did not would form
    extra bonds as the allowance grows.)"""
    import numpy as np

    from jaxad.scene import example_scene_path, load_scene
    from jaxad.simulate import simulate

    scene = load_scene(example_scene_path("selectin_rolling")).replace(duration_s=0.05)
    seeds = np.arange(4)
    base = simulate(scene, seeds=seeds)
    wider = simulate(scene.with_static(max_formations_per_step=8), seeds=seeds)
    np.testing.assert_array_equal(wider.velocity_ratio, base.velocity_ratio)
    np.testing.assert_array_equal(wider.formations["selectin"], base.formations["selectin"])


@pytest.mark.parametrize("events", [3, 18, 64, 65, 200])
def test_slot_values_by_rank_select_and_gather_agree(events):
    """`_by_rank` picks, per slot, the value of the event of the slot's rank (the last event's
    beyond it) by a chain of selects up to `SELECTED_BY_RANK_UP_TO` events and by a gather
    beyond: both equal NumPy's indexing exactly, either side of the switch."""
    from jaxad.formation_phase import SELECTED_BY_RANK_UP_TO, _by_rank

    generator = np.random.default_rng(events)
    per_event = generator.normal(size=events).astype(np.float32)
    rank = generator.integers(-3, events + 5, size=128).astype(np.int32)
    expected = per_event[np.clip(rank, 0, events - 1)]
    chosen = np.asarray(_by_rank(jnp.asarray(per_event), jnp.asarray(rank)))
    np.testing.assert_array_equal(chosen[rank >= 0], expected[rank >= 0])
    if events <= SELECTED_BY_RANK_UP_TO:  # the unrolled decisions pass a tuple of scalars
        as_tuple = tuple(jnp.asarray(value) for value in per_event)
        np.testing.assert_array_equal(np.asarray(_by_rank(as_tuple, jnp.asarray(rank))), chosen)
    assert (events > SELECTED_BY_RANK_UP_TO) == (events >= 65)
