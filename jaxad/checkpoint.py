"""Checkpoints inside a long run, so that an interrupted run resumes where it stopped (a
host-side utility of layer 5, no JAX).

A sweep's chunk can run for hours on a laptop-class CPU (docs/results/studies.md, E9).
Finished chunks are kept by `jaxad.sweep`'s store; this keeps the work inside one.
`jaxad.simulate` runs in blocks of `chunk_steps` steps; after a block, at most every
`interval_s` of wall time, it hands `Checkpoint.save` everything the rest of the run depends on:
the cells' state (bonds, position, formation clocks, so also every random number still to be
drawn, which depends only on seed and event count), the host-side sums so far, the sizes grown
so far and the steps done. A rerun of the same cells loads it and goes on from that block, so it
ends with the result an uninterrupted run gives (tests/test_checkpoint.py).

The file records a fingerprint of what the run is (starting sizes, seeds, parameters, step
count, jaxad version). One that does not match, or cannot be read, is set aside with a
message and the run starts from the beginning: a checkpoint never changes a result, it only
saves time. Files are written atomically (temporary file, fsync, rename), so kill -9 mid-write
leaves the previous checkpoint. The format is a Python pickle: load only checkpoints you wrote.
"""

import dataclasses
import hashlib
import json
import os
import pickle
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

import numpy as np

CHECKPOINT_INTERVAL_S = 300.0
"""Least wall time (s) between two checkpoints of a run, and before its first: a run shorter
than this never writes one. Writing costs a copy of the cells' state to the host (its
pre-drawn events left out; docs/results/studies.md, E9, for a size), small against 5 minutes
of stepping."""


def replace_atomically(path: str | Path, write: Callable[[Path], object]) -> None:
    """Write `path` through `write(temporary path)`, fsync, then rename over `path`.

    Arguments: `path` the file to replace; `write` called with the temporary file's path, it
    writes the content there."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(temporary)
        with open(temporary, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    finally:  # Ctrl-C or an error mid-write leaves no temporary file behind
        temporary.unlink(missing_ok=True)


def fingerprint(*parts: object) -> str:
    """SHA-256 (hex) of `parts`, the same in every process: NumPy arrays by dtype, shape and
    bytes, the rest by `canonical_json`."""
    digest = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            digest.update(f"{part.dtype}{part.shape}".encode())
            digest.update(np.ascontiguousarray(part).tobytes())
        else:
            digest.update(canonical_json(part).encode())
        digest.update(b"\0")
    return digest.hexdigest()


def canonical_json(value: object) -> str:
    """`value` as JSON text that is the same in every process: keys sorted, no spaces, every
    dataclass as {"__type__": its class name, field: value, ...}, every set as a sorted list (a
    set's order changes with Python's hash seed), anything else JSON lacks by `str`. The sweep
    store's hashes and records are made of it (`jaxad.sweep.store`)."""
    return json.dumps(_plain(value), sort_keys=True, separators=(",", ":"), default=str)


def _plain(value):
    """`value` with dataclasses spelled out field by field and sets sorted (`canonical_json`)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {"__type__": type(value).__name__,
                **{field.name: _plain(getattr(value, field.name))
                   for field in dataclasses.fields(value)}}
    if isinstance(value, (set, frozenset)):
        return sorted((_plain(item) for item in value), key=canonical_json)
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    return value


class Checkpoint:
    """The checkpoint file `path` of one run, written at most every `interval_s` (s; default
    `CHECKPOINT_INTERVAL_S`) of wall time after its creation (on `clock`,
    `time.perf_counter`). `stream`: where resuming, or setting a checkpoint aside, is reported
    (stderr)."""

    def __init__(self, path: str | Path, interval_s: float | None = None,
                 clock: Callable[[], float] = time.perf_counter,
                 stream: TextIO | None = None) -> None:
        self.path, self.clock = Path(path), clock
        self.interval_s = CHECKPOINT_INTERVAL_S if interval_s is None else interval_s
        self.stream = sys.stderr if stream is None else stream
        self.last_saved = clock()
        self.resumed_share = 0.0
        """Share of the run's steps already done when it resumed from this file (`load`
        returned a payload); 0 where it started from the beginning."""

    def load(self, identity: str) -> object | None:
        """The saved payload if the file exists and was written for `identity` (a
        `fingerprint`); otherwise None, with a stale or unreadable file renamed aside."""
        try:
            with open(self.path, "rb") as handle:
                saved = pickle.load(handle)
            if saved["identity"] == identity:
                return saved["payload"]
            reason = "it was written for another run (sizes, seeds, parameters or version)"
        except FileNotFoundError:
            return None
        except (OSError, pickle.UnpicklingError, EOFError, KeyError, TypeError,
                AttributeError, ValueError) as error:
            reason = f"it cannot be read ({type(error).__name__}: {error})"
        aside = self.path.with_name(self.path.name + ".stale")
        os.replace(self.path, aside)
        self.say(f"checkpoint {self.path} not used, {reason}; moved to {aside.name}, "
                 f"starting from the beginning")
        return None

    def say(self, text: str) -> None:
        """One line about the checkpoint on `stream`."""
        self.stream.write(f"[jaxad] {text}\n")
        self.stream.flush()

    def due(self) -> bool:
        """Whether `interval_s` has passed since the start or the last save."""
        return self.clock() - self.last_saved >= self.interval_s

    def save(self, identity: str, payload: object) -> None:
        """Write `payload` (picklable: NumPy arrays, dicts, frozen dataclasses) for `identity`."""
        self.path.parent.mkdir(parents=True, exist_ok=True)

        def write(temporary):
            with open(temporary, "wb") as handle:
                pickle.dump({"identity": identity, "payload": payload}, handle,
                            protocol=pickle.HIGHEST_PROTOCOL)

        replace_atomically(self.path, write)
        self.last_saved = self.clock()

    def discard(self) -> None:
        """Remove the file once the run it belongs to has ended and its result is kept."""
        self.path.unlink(missing_ok=True)
