"""Array-namespace and floating-point helpers shared by every layer (layer 1).

The physics functions are written once and run both in the jitted JAX step and in the plain
NumPy reference implementation (`jaxad.reference`): `namespace` picks `jax.numpy` when any
argument is a JAX array or tracer and NumPy otherwise (the array-API idiom).
"""

import functools
from collections.abc import Callable, Sequence
from types import ModuleType

import numpy as np
from jax.typing import ArrayLike
from jaxtyping import Bool, Float, Int, PyTree


def namespace(*arrays: object) -> ModuleType:
    """The array namespace of some arrays.

    Arguments: `arrays` any values (arrays, scalars, tracers).
    Returns: `jax.numpy` if any of `arrays` is a JAX array (or tracer), else `numpy`."""
    for array in arrays:
        if type(array).__module__.startswith("jax"):
            import jax.numpy as jnp

            return jnp
    return np


def safe_sqrt(x: ArrayLike) -> ArrayLike:
    """sqrt(x) for x > 0 and 0 for x ≤ 0, with a finite derivative everywhere (0 at x ≤ 0).

    Double where (the JAX FAQ's pattern): where x ≤ 0 the root is taken of 1, not of 0, so
    sqrt's infinite derivative at 0 never meets a zero cotangent as 0 × ∞ = NaN, e.g. in a
    masked slot or a discarded `where` branch (docs/results/gradients.md, "The NaN gradient"). Its
    values are those of sqrt(max(x, 0)), so forward results do not change.

    Arguments: `x` an array of any shape and unit.
    Returns: the root, in the square root of `x`'s unit, in `x`'s namespace."""
    xp = namespace(x)
    positive = x > 0.0
    return xp.where(positive, xp.sqrt(xp.where(positive, x, 1.0)), 0.0)


def materialized(tree: PyTree) -> PyTree:
    """The arrays of `tree`, unchanged in value, each computed once into memory (JAX only).

    XLA's CPU backend fuses elementwise producers into every consumer, so a per-cell value that
    several per-slot kernels read is recomputed in each of them, and with its small odd shapes
    ((cells, 2) Gaussian pieces, (cells, K) formation candidates) LLVM does not vectorize the
    recomputation (docs/results/performance.md). `lax.optimization_barrier` does not stop this
    on CPU, where it is removed before fusion. A reduction is a kernel's root, written once:
    here a sum of x and a zero, x + 0 = x exactly (XLA does not fold it, since −0 + 0 = +0: the
    sign of a zero is the one thing that changes, besides subnormals, which XLA's CPU arithmetic
    flushes to 0 anyway).

    Arguments: `tree` a pytree of JAX arrays.
    Returns: a pytree of the same structure and values (non-float leaves are passed through)."""
    import jax
    import jax.numpy as jnp

    def once(x):
        if not jnp.issubdtype(x.dtype, jnp.floating):
            return x
        return jnp.sum(jnp.stack([x, jnp.zeros_like(x)], axis=-1), axis=-1)

    return jax.tree_util.tree_map(once, tree)


def named_phase(function: Callable) -> Callable:
    """`function` run under a `jax.named_scope` of its name (leading underscores dropped), so
    that profiles attribute the compiled step's kernels to its phases
    (benchmarks/step_profile.py); the computation is unchanged. Returns the wrapped function."""
    import jax

    @functools.wraps(function)
    def scoped(*arguments, **keywords):
        with jax.named_scope(function.__name__.lstrip("_")):
            return function(*arguments, **keywords)
    return scoped


def kahan_add(total: ArrayLike, compensation: ArrayLike, increment: ArrayLike
              ) -> tuple[ArrayLike, ArrayLike]:
    """One step of Kahan compensated summation (Kahan 1965).

    The rounding error of each addition is carried in
    `compensation` and fed back into the next one, so the error of a sum of n terms is O(ε)
    instead of O(nε). jaxad uses it for integrated bond hazards and travelled distance, which
    add increments of 1e-6 of the running sum for 1e6 steps (docs/design/algorithms.md, items 2 and
    5). XLA does not reassociate floating-point additions, so the compensation survives jit
    (tests/test_kinetics.py checks it).

    Arguments: `total` the running sum, `compensation` its carried rounding error, `increment`
    the term to add (one unit, broadcastable shapes).
    Returns: the new `(total, compensation)`.
    """
    corrected = increment - compensation
    new_total = total + corrected
    new_compensation = (new_total - total) - corrected
    return new_total, new_compensation


def sums_over_last_axis(arrays: Sequence[ArrayLike]) -> tuple[ArrayLike, ...]:
    """The sums over the last axis of several arrays of one shape, as a tuple.

    Under JAX it is one variadic `lax.reduce`, which XLA compiles into a single pass that
    computes every sum, with the arrays' elementwise producers fused in; separate `sum`s would
    each be a kernel that reads its inputs again (the 6×6 bond stiffness needs 37 sums over the
    slots: docs/results/performance.md). Its derivative is declared (`_variadic_sums`): a sum is
    linear, so the tangents are summed the same way. NumPy sums each array.

    Arguments: `arrays` arrays of one shape (…, n) and one namespace.
    Returns: their sums over the last axis, a tuple of (…) arrays in the same order."""
    xp = namespace(*arrays)
    if xp is np:
        return tuple(np.sum(array, axis=-1) for array in arrays)
    return _variadic_sums()(tuple(arrays))


@functools.cache
def _variadic_sums():
    """The variadic reduction with a declared JVP (built on first use; jax is imported lazily).

    JAX differentiates a general `lax.reduce` through a pairwise tree of the reducer over the
    axis, log₂(slots) levels of kernels for each of the 37 sums, and transposes that too
    (docs/results/gradients.md, "What keeps the gradient cheap"). Declared
    linear, the tangents are plain sums, and their transposes broadcasts."""
    import jax
    import jax.numpy as jnp

    def add(left, right):
        return tuple(a + b for a, b in zip(left, right, strict=True))

    @jax.custom_jvp
    def sums(arrays):
        zeros = tuple(jnp.zeros((), array.dtype) for array in arrays)
        return tuple(jax.lax.reduce(arrays, zeros, add, (arrays[0].ndim - 1,)))

    @sums.defjvp
    def sums_jvp(primals, tangents):
        (arrays,), (tangent_arrays,) = primals, tangents
        return sums(arrays), tuple(jnp.sum(tangent, axis=-1) for tangent in tangent_arrays)

    return sums


RUNNING_COUNT_PRODUCT_UP_TO = 128
"""Up to this many entries `running_count` multiplies by a triangular matrix (C² work, C²
memory); beyond, it uses `cumsum`."""


def running_count(mask: Bool[ArrayLike, "*batch n"]) -> Int[ArrayLike, "*batch n"]:
    """Inclusive running count of true entries along the last axis, exact.

    For up to `RUNNING_COUNT_PRODUCT_UP_TO` entries it is a product with an upper-triangular
    matrix of ones in float32 (exact below 2²⁴), which XLA's CPU backend runs faster than
    `cumsum`'s reduce-window (docs/results/performance.md); longer axes use `cumsum`.

    Arguments: `mask` a boolean array (…, n).
    Returns: the int32 count (…, n) of true entries up to and including each one."""
    xp = namespace(mask)
    size = mask.shape[-1]
    if size > RUNNING_COUNT_PRODUCT_UP_TO:
        return xp.cumsum(mask, axis=-1).astype(xp.int32)
    upper = xp.triu(xp.ones((size, size), xp.float32))
    return xp.matmul(mask.astype(xp.float32), upper).astype(xp.int32)


def solve_symmetric_positive_definite(matrix: Float[ArrayLike, "*batch n n"],
                                      rhs: Float[ArrayLike, "*batch n"]
                                      ) -> Float[ArrayLike, "*batch n"]:
    """Solve A x = b for a small symmetric positive-definite A (n ≤ ~8) by unrolled Cholesky.

    The rows and columns are first scaled by 1/sqrt(diag A) (Jacobi scaling), which makes the
    factorisation insensitive to the mixed units of generalized coordinates (µm and radians) and
    keeps float32 accurate when a stiff bond term dominates. Unrolled at trace time, so under
    `vmap` it is a handful of fused elementwise operations per cell rather than a batched LAPACK
    call. Works on NumPy and JAX arrays.

    Under JAX the solve is a `jax.lax.custom_linear_solve`: its derivative is that of the
    linear system (∂x = A⁻¹(∂b − ∂A x), and the transpose solves with the same factor, A being
    symmetric), not the derivative of each unrolled factorisation step, which is several times
    dearer (docs/results/gradients.md). The forward values are the same operations either way.

    Arguments: `matrix` A (…, n, n), symmetric positive definite; `rhs` b (…, n).
    Returns: x (…, n), in the unit of b over A's."""
    xp = namespace(matrix, rhs)
    factor, scale = _scaled_cholesky(matrix, xp)
    if xp is np:
        return _substitute(factor, scale, rhs, xp)
    import jax

    return jax.lax.custom_linear_solve(
        lambda x: xp.sum(matrix * x[..., None, :], axis=-1), rhs,
        lambda _, b: _substitute(factor, scale, b, xp), symmetric=True)


def _scaled_cholesky(matrix, xp):
    """The lower Cholesky factor of D A D, D = diag(1/sqrt(diag A)), as nested lists of
    (...,) arrays, and the scale D's diagonal (..., n)."""
    size = matrix.shape[-1]
    scale = 1.0 / xp.sqrt(xp.diagonal(matrix, axis1=-2, axis2=-1))
    scaled = matrix * scale[..., :, None] * scale[..., None, :]
    factor = [[None] * size for _ in range(size)]
    for column in range(size):
        diagonal = scaled[..., column, column]
        for k in range(column):
            diagonal = diagonal - factor[column][k] ** 2
        diagonal = xp.sqrt(xp.maximum(diagonal, 1e-30))
        factor[column][column] = diagonal
        for row in range(column + 1, size):
            value = scaled[..., row, column]
            for k in range(column):
                value = value - factor[row][k] * factor[column][k]
            factor[row][column] = value / diagonal
    return factor, scale


def whitened_columns(matrix: Float[ArrayLike, "*batch n n"],
                     columns: Sequence[Float[ArrayLike, "*batch n"]]
                     ) -> list[list[ArrayLike]]:
    """W = L⁻¹ D B for a small symmetric positive-definite A = D⁻¹ L Lᵀ D⁻¹ (Jacobi-scaled
    Cholesky as in `solve_symmetric_positive_definite`). Then Bᵀ A⁻¹ C = Wᵀ V for
    V = L⁻¹ D C, symmetric by construction for B = C. Forward substitution only, unrolled over
    scalars (no batched small matrix products, which XLA's CPU backend runs far slower under
    `vmap`); works on NumPy and JAX arrays.

    Arguments: `matrix` A (…, n, n); `columns` the columns of B, each a (…, n) vector.
    Returns: the list of W's columns, each a list of n (…) arrays."""
    factor, scale = _scaled_cholesky(matrix, namespace(matrix))
    return [_forward_substitute(factor, [scale[..., row] * column[row]
                                         for row in range(len(factor))])
            for column in columns]


def _forward_substitute(factor, values):
    """y = L⁻¹ v for `_scaled_cholesky`'s lower factor L and v as a list of n scalars."""
    forward = []
    for row, value in enumerate(values):
        for k in range(row):
            value = value - factor[row][k] * forward[k]
        forward.append(value / factor[row][row])
    return forward


def _substitute(factor, scale, rhs, xp):
    """x = D (L Lᵀ)⁻¹ D b by forward and back substitution with `_scaled_cholesky`'s factor."""
    size = len(factor)
    scaled_rhs = rhs * scale
    forward = _forward_substitute(factor, [scaled_rhs[..., row] for row in range(size)])
    solution = [None] * size
    for row in reversed(range(size)):
        value = forward[row]
        for k in range(row + 1, size):
            value = value - factor[k][row] * solution[k]
        solution[row] = value / factor[row][row]
    return xp.stack(solution, axis=-1) * scale
