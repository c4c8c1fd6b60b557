"""A batch cut over devices: one equal slice per device, padded by repeating the last cell, so
that every chunk is dispatched to all devices before any result is awaited and the slices run
concurrently (`jax.devices()`; on CPU one per core, see `jaxad/__init__.py`).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..scene import StaticConfig
from ..state import CellState
from .chunk import hydrodynamic_velocity_batched, initial_state_batched
from .inputs import device_rows, host_rows

SPLIT_FROM_CELLS = 32
"""Batches of at least this many cells are cut into one slice per device."""


def split(cells: int) -> tuple[list, int]:
    """Devices to use and the (padded) cells per device.

    Small batches run on one device, padded to a power of two; large ones are cut into one
    slice per device, padded to a multiple of 8. Few distinct shapes mean few compilations
    (each costs seconds), at a padding cost below 2× for small and 8 cells per device for large
    batches.
    """
    devices = jax.devices()
    if cells < SPLIT_FROM_CELLS or len(devices) == 1:
        return devices[:1], 1 << (cells - 1).bit_length()
    per_device = -(-cells // len(devices))
    return devices, -(-per_device // 8) * 8


@dataclasses.dataclass(frozen=True)
class DeviceSlice:
    """The cells of one device: their state, `Parameters`, seeds (uint32) and V_H (µm/s), all
    on that device with a leading axis over its (padded) cells."""

    state: CellState
    parameters: object
    seeds: jax.Array
    hydrodynamic_velocity: jax.Array


@dataclasses.dataclass(frozen=True)
class DeviceBatch:
    """A batch of `cells` cells as `slices`, one `DeviceSlice` per device (`place`)."""

    cells: int
    slices: tuple[DeviceSlice, ...]

    def gather(self, parts) -> np.ndarray:
        """One array over the batch's cells from per-slice `parts` (padding dropped)."""
        return np.concatenate([np.asarray(x) for x in parts])[:self.cells]

    def gathered(self, trees):
        """`gather` of every leaf of per-slice pytrees `trees`, fetched to the host."""
        return jax.tree_util.tree_map(lambda *xs: self.gather(xs),
                                      *[jax.device_get(tree) for tree in trees])

    @property
    def states(self) -> list[CellState]:
        """Each slice's cell state."""
        return [part.state for part in self.slices]

    def with_states(self, states) -> "DeviceBatch":
        """This batch with each slice's state replaced by `states` (one per slice)."""
        return dataclasses.replace(self, slices=tuple(
            dataclasses.replace(part, state=state)
            for part, state in zip(self.slices, states, strict=True)))


def place(static: StaticConfig, parameters, seeds: np.ndarray,
          resumed_state: CellState | None = None) -> DeviceBatch:
    """The batch (`parameters` with a leading axis over `seeds`) cut over devices (`split`),
    each slice starting from `initial_state`, or from the host-side batch `resumed_state` (a
    checkpoint's) where given."""
    cells = len(seeds)
    devices, per_device = split(cells)
    padded = np.minimum(np.arange(per_device * len(devices)), cells - 1)
    slices = []
    for number, device in enumerate(devices):
        rows = padded[number * per_device:(number + 1) * per_device]
        part_parameters, part_seeds = jax.device_put(
            (device_rows(parameters, jnp.asarray(rows)), jnp.asarray(seeds[rows], jnp.uint32)),
            device)
        state = (jax.device_put(host_rows(resumed_state, rows), device)
                 if resumed_state is not None else initial_state_batched(static, part_parameters))
        slices.append(DeviceSlice(state, part_parameters, part_seeds,
                                  hydrodynamic_velocity_batched(part_parameters)))
    return DeviceBatch(cells, tuple(slices))
