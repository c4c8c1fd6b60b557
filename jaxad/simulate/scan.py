"""The scan of a cell's steps, written once for the exact and the differentiable run
(`jaxad.simulate`, "One scan").

`scan_steps` runs `steps` steps of a cell as a `lax.scan`, cut into segments of `every` steps
with a sample recorded at each segment's end (and at the end of a last, shorter segment).
Whether the scan keeps what a gradient needs is the caller's option `adjoint`, as diffrax's
`adjoint=` is of `diffeqsolve`:

- `NoGradients()` (the exact run's chunks): a plain scan, nothing stored for a backward pass;
- `CheckpointedGradients()` (`jaxad.differentiable`): each segment, and each step inside it, is
  under `jax.checkpoint`, so the backward pass stores one cell state per segment and recomputes
  a segment's steps one at a time, storing one state per step (Griewank & Walther 2000, ch. 12;
  memory ∝ steps / segment + segment instead of ∝ steps). The pre-drawn formation events stay
  out of the scanned carry (`without_events`), so they are stored once, not once per state.
"""

import abc
import dataclasses
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from ..state import CellState


def without_events(state: CellState) -> CellState:
    """`state` with its pre-drawn formation events left out (None), the one way they are
    stripped: a checkpointed scan's carry, a checkpoint file. `jaxad.simulate.draw_events`
    redraws them from the seed and the event count; they are most of a state's bytes."""
    return dataclasses.replace(state, formation={
        name: dataclasses.replace(clock, events=None) for name, clock in state.formation.items()})


def events_of(state: CellState) -> dict:
    """The pre-drawn formation events of `state`, by species name."""
    return {name: clock.events for name, clock in state.formation.items()}


def with_events(state: CellState, events: dict) -> CellState:
    """`state` (from `without_events`) with `events` (by species name) put back."""
    return dataclasses.replace(state, formation={
        name: dataclasses.replace(clock, events=events[name])
        for name, clock in state.formation.items()})


class Adjoint(eqx.Module):
    """How `scan_steps` serves a backward pass: what it carries and what it stores."""

    @abc.abstractmethod
    def scanned(self, step: Callable, state: CellState) -> tuple:
        """(carry, scan body `(carry, None) -> (carry, None)` of one step, `restore(carry)`
        giving back a full state) of `step` from `state`."""

    @abc.abstractmethod
    def segment(self, advance: Callable) -> Callable:
        """`advance(carry) -> carry`, a segment's scan, as the backward pass should see it."""


class NoGradients(Adjoint):
    """A plain scan: the carry is the whole state, nothing is checkpointed."""

    def scanned(self, step, state):
        return state, lambda carry, _: (step(carry), None), lambda carry: carry

    def segment(self, advance):
        return advance


class CheckpointedGradients(Adjoint):
    """Each segment and each step under `jax.checkpoint`, the events outside the carry."""

    def scanned(self, step, state):
        events = events_of(state)

        @jax.checkpoint  # nested: a segment's backward stores one (eventless) state per step
        def body(carry, _):
            return without_events(step(with_events(carry, events))), None

        return without_events(state), body, lambda carry: with_events(carry, events)

    def segment(self, advance):
        return jax.checkpoint(advance)


NO_GRADIENTS = NoGradients()
"""The default `adjoint` of `scan_steps` and `jaxad.simulate.advance_chunk`."""


def scan_steps(step: Callable[[CellState], CellState], state: CellState, steps: int,
               every: int = 0, record: Callable | None = None,
               adjoint: Adjoint = NO_GRADIENTS) -> tuple:
    """Run `steps` steps of `step` from `state`.

    Arguments: `every`, the steps per segment, after each of which `record(carry)` is sampled
    (0: one segment, no samples; a last, shorter segment is sampled at its end); `adjoint`,
    `NoGradients()` or `CheckpointedGradients()` (module docstring). Under
    `CheckpointedGradients` `record` sees the state without its events.

    Returns: (the state after `steps` steps, the samples stacked along a leading axis or None).
    """
    carry, body, restore = adjoint.scanned(step, state)
    if not every:
        return restore(jax.lax.scan(body, carry, None, length=steps)[0]), None

    def sampled(length):
        segment = adjoint.segment(lambda c: jax.lax.scan(body, c, None, length=length)[0])

        def advance(c, _):
            c = segment(c)
            return c, record(c)

        return advance

    carry, samples = jax.lax.scan(sampled(every), carry, None, length=steps // every)
    if steps % every:  # the last, partial segment: one more sample at its end
        carry, last = sampled(steps % every)(carry, None)
        samples = jax.tree_util.tree_map(
            lambda s, x: jnp.concatenate([s, x[None]]), samples, last)
    return restore(carry), samples
