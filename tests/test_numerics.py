"""The step's fused helpers equal their plain definitions (jaxad.numerics; docs/performance.md)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxad.numerics import RUNNING_COUNT_PRODUCT_UP_TO, running_count, sums_over_last_axis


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
