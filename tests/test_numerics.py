"""The step's fused helpers equal their plain definitions (jaxad.numerics;
docs/results/performance.md)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxad.numerics import (
    RUNNING_COUNT_PRODUCT_UP_TO,
    materialized,
    running_count,
    solve_symmetric_positive_definite,
    sums_over_last_axis,
)


@pytest.mark.parametrize("slots", [1, 7, 64, RUNNING_COUNT_PRODUCT_UP_TO,
                                   RUNNING_COUNT_PRODUCT_UP_TO + 1, 1000])
def test_running_count_equals_cumsum_exactly(slots):
    """Both branches (triangular product up to 128 slots, cumsum beyond) give the exact integer
    prefix counts of `cumsum`, batched under vmap and in NumPy."""
    mask = np.random.default_rng(slots).random((5, slots)) < 0.4
    expected = np.cumsum(mask, axis=-1)
    batched = jax.jit(jax.vmap(running_count))(jnp.asarray(mask))
    assert batched.dtype == jnp.int32
    np.testing.assert_array_equal(np.asarray(batched), expected)
    np.testing.assert_array_equal(running_count(mask), expected)


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_materialized_changes_no_value_and_no_derivative(dtype):
    """`materialized` (x + 0 through a reduction, so that XLA computes x once) returns every
    float exactly, the extremes, infinities and NaN included, batched and jitted; a −0 becomes
    +0, which compares equal, and a subnormal flushes to 0, as in any arithmetic XLA's CPU
    backend runs (it flushes denormals: 1e-45 × 2 = 0 there too). Integer and boolean leaves
    pass through untouched, and the derivative is the identity's."""
    with jax.enable_x64(dtype == jnp.float64):
        info = jnp.finfo(dtype)
        values = jnp.asarray([0.0, -0.0, 1.0, -2.5, info.tiny, info.smallest_subnormal,
                              info.max, -info.max, jnp.inf, -jnp.inf, jnp.nan], dtype)
        tree = {"x": jnp.stack([values, values[::-1]]), "count": jnp.arange(2),
                "mask": jnp.asarray([True, False])}
        out = jax.jit(jax.vmap(materialized))(tree)
        assert out["x"].dtype == dtype
        flushed = jnp.where(jnp.abs(tree["x"]) < info.tiny, 0.0, tree["x"])
        np.testing.assert_array_equal(np.asarray(out["x"]), np.asarray(flushed))
        assert out["count"].dtype == tree["count"].dtype
        np.testing.assert_array_equal(np.asarray(out["count"]), np.arange(2))
        np.testing.assert_array_equal(np.asarray(out["mask"]), [True, False])
        finite = values[jnp.isfinite(values)]
        gradient = jax.grad(lambda x: jnp.sum(jnp.sin(materialized(x))))(finite)
        np.testing.assert_array_equal(np.asarray(gradient), np.asarray(jnp.cos(finite)))


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_sums_over_last_axis_equal_separate_sums(dtype):
    """One variadic reduction gives each array's sum over its last axis: to the summation
    order's rounding (a few ulp of the sum of magnitudes), in float32 and float64, and its
    gradient is that of the separate sums (ones)."""
    with jax.enable_x64(dtype == jnp.float64):
        rng = np.random.default_rng(1)
        arrays = [jnp.asarray(rng.normal(size=(3, 64)), dtype) for _ in range(4)]
        sums = jax.jit(sums_over_last_axis)(arrays)
        epsilon = float(jnp.finfo(dtype).eps)
        for array, total in zip(arrays, sums, strict=True):
            scale = float(jnp.sum(jnp.abs(array)))
            np.testing.assert_allclose(np.asarray(total), np.sum(np.asarray(array), -1),
                                       rtol=0, atol=64 * epsilon * scale)
        gradient = jax.grad(lambda x: sum(jnp.sum(s) for s in sums_over_last_axis([x, 2 * x])))
        np.testing.assert_array_equal(np.asarray(gradient(arrays[0])), 3.0)
        numpy_sums = sums_over_last_axis([np.asarray(a) for a in arrays])
        for array, total in zip(arrays, numpy_sums, strict=True):
            np.testing.assert_allclose(total, np.sum(np.asarray(array), -1), rtol=1e-12)


def _mixed_unit_system(rng, cells):
    """(A, b): symmetric positive-definite 6×6 systems with the step's mixed scales (µm rows
    against radian rows differing by 1e3, as resistance − dt K does), and right-hand sides."""
    factors = rng.normal(size=(cells, 6, 6))
    scales = np.array([1.0, 1.0, 30.0, 1e3, 1e3, 1e3])
    matrix = (factors @ np.swapaxes(factors, -1, -2) + 6 * np.eye(6)) * scales[:, None] * scales
    return matrix, rng.normal(size=(cells, 6)) * scales


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_solve_and_its_derivatives_are_the_linear_systems(dtype):
    """The unrolled Cholesky solves A x = b, and its declared derivative is the linear system's:
    ∂x = A⁻¹(∂b − ∂A x) in forward mode, and in reverse mode ∂L/∂b = A⁻ᵀ x̄, ∂L/∂A = −(∂L/∂b) xᵀ
    (A symmetric), against NumPy's LAPACK solve in float64. Tolerance: the conditioning after
    Jacobi scaling is ~10, so 1e3 ε relative in float32 and 1e-10 in float64."""
    with jax.enable_x64(dtype == jnp.float64):
        rng = np.random.default_rng(7)
        matrix, rhs = _mixed_unit_system(rng, 4)
        tangent_matrix = rng.normal(size=matrix.shape)
        tangent_matrix = (tangent_matrix + np.swapaxes(tangent_matrix, -1, -2)) * np.abs(matrix)
        tangent_rhs, cotangent = rng.normal(size=rhs.shape), rng.normal(size=rhs.shape)
        def numpy_solve(right):
            return np.linalg.solve(matrix, right[..., None])[..., 0]

        solution = numpy_solve(rhs)
        expected_tangent = numpy_solve(tangent_rhs - (tangent_matrix @ solution[..., None])[..., 0])
        expected_rhs_cotangent = numpy_solve(cotangent)
        expected_matrix_cotangent = -expected_rhs_cotangent[..., :, None] * solution[..., None, :]

        cast = lambda array: jnp.asarray(array, dtype)  # noqa: E731
        solve = jax.vmap(solve_symmetric_positive_definite)
        value, tangent = jax.jit(lambda *a: jax.jvp(solve, a[:2], a[2:]))(
            cast(matrix), cast(rhs), cast(tangent_matrix), cast(tangent_rhs))
        _, pullback = jax.vjp(solve, cast(matrix), cast(rhs))
        matrix_cotangent, rhs_cotangent = pullback(cast(cotangent))
        rtol = 1e3 * float(jnp.finfo(dtype).eps) if dtype == jnp.float32 else 1e-10

        def close(actual, expected):
            scale = np.max(np.abs(expected), axis=tuple(range(1, expected.ndim)), keepdims=True)
            error = np.abs(np.asarray(actual) - expected)
            np.testing.assert_array_less(error, np.broadcast_to(rtol * scale, error.shape))

        close(value, solution)
        close(solve_symmetric_positive_definite(matrix, rhs), solution)  # the NumPy path
        close(tangent, expected_tangent)
        close(rhs_cotangent, expected_rhs_cotangent)
        close(matrix_cotangent, expected_matrix_cotangent)
