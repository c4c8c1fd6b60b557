"""Checks and shapes of a run's input: parameters broadcast to a batch, one size for every
batched leaf, seeds as integers in [0, 2³²), every simulated species present; and the rows of
a batch (`jaxad.validation` checks the values).
"""

import jax
import jax.numpy as jnp
import numpy as np

from ..validation import ParameterError, validate_parameters


def batch_parameters(parameters, cells: int):
    """`parameters` (a `jaxad.state.Parameters`) with scalar leaves broadcast to a batch of
    `cells`."""
    def broadcast(leaf):
        leaf = jnp.asarray(leaf)
        return jnp.broadcast_to(leaf, (cells,) + leaf.shape[1:] if leaf.ndim else (cells,))
    return jax.tree_util.tree_map(broadcast, parameters)


def batch_size(parameters) -> int | None:
    """The batch size of `parameters` (None when every leaf is a scalar)."""
    sizes = {}
    for path, leaf in jax.tree_util.tree_leaves_with_path(parameters):
        if jnp.ndim(leaf) > 0:
            sizes.setdefault(jnp.shape(leaf)[0], jax.tree_util.keystr(path))
    if len(sizes) > 1:
        described = ", ".join(f"parameters{path} has {size}" for size, path in sizes.items())
        raise ParameterError("parameter leaves have different batch sizes (" + described
                             + "); allowed: one size for every batched leaf, scalars elsewhere")
    return next(iter(sizes), None)


def checked_seeds(seeds, scene, batch: int | None) -> np.ndarray:
    """`seeds` as int64, one per cell (default `scene.seed + i` for a batch of `batch`, or one
    cell); `ParameterError` for anything else."""
    if seeds is None:
        return scene.seed + np.arange(batch or 1)
    array = np.atleast_1d(np.asarray(seeds))
    if array.ndim != 1 or array.size == 0:
        raise ParameterError(f"seeds must be a non-empty list of integers, got shape "
                             f"{array.shape}")
    if not np.issubdtype(array.dtype, np.integer):
        raise ParameterError(f"seeds must be integers in [0, 2**32), got dtype {array.dtype}")
    if batch is not None and batch != len(array):
        raise ParameterError(f"seeds has {len(array)} entries but parameters a batch of "
                             f"{batch}; allowed: one seed per cell")
    if np.any(array < 0) or np.any(array >= 2**32):
        raise ParameterError(f"seeds must be integers in [0, 2**32), got {array.min()} to "
                             f"{array.max()}")
    return array.astype(np.int64)


def checked_parameters(scene, parameters):
    """`parameters` (default the scene's), validated against the scene's species."""
    if parameters is None:
        return scene.parameters()
    validate_parameters(parameters)
    missing = [name for name in scene.static.species_names if name not in parameters.species]
    if missing:
        raise ParameterError(f"parameters.species lacks {missing[0]!r}, which the scene "
                             f"simulates; allowed: a SpeciesParameters for each of "
                             f"{', '.join(scene.static.species_names) or 'no species'}")
    return parameters


@jax.jit
def device_rows(tree, index):
    """The rows `index` of every leaf of a device-side `tree`, on the device (one compiled
    gather, not one dispatch per leaf)."""
    return jax.tree_util.tree_map(lambda leaf: leaf[index], tree)


def host_rows(tree, rows):
    """The rows `rows` of every leaf of `tree`, as NumPy arrays on the host."""
    return jax.tree_util.tree_map(lambda leaf: np.asarray(leaf)[rows], tree)


def as_batch(scene, parameters, cells: int):
    """`parameters` in the scene's float type, scalar leaves broadcast to `cells`."""
    return batch_parameters(jax.tree_util.tree_map(
        lambda leaf: jnp.asarray(leaf, scene.static.dtype), parameters), cells)
