"""Progress on stderr (a host-side utility, no JAX): of a long run over its steps (`Progress`,
for `jaxad.simulate`), and of a sweep over its chunks (`SweepProgress`, for `jaxad.sweep`),
both paced by `Pacing` and written as one `Line`.

What a run's progress prints, and why:
- nothing for runs that end within `PROGRESS_AFTER_S` of wall time (most tests, small batches);
- "compiling…" if the first chunk has not returned after `PROGRESS_AFTER_S`: the first chunk
  includes XLA's compilation (seconds to a minute), which says nothing about the run's speed;
- the estimate of the time left only from the second chunk on, measured from the end of the
  first (so compilation never inflates it);
- on a terminal, one line rewritten in place (`\\r`) at most every `TERMINAL_INTERVAL_S`; to a
  file or a pipe (a log), plain lines at most every `LOG_INTERVAL_S`, so a long run's log stays
  a few lines long; the last line (100%) is always printed once anything was.
"""

import collections
import statistics
import sys
import threading
import time
from collections.abc import Callable, Iterable
from typing import TextIO

PROGRESS_AFTER_S = 2.0
"""Wall time (s) after which a run starts reporting progress."""
TERMINAL_INTERVAL_S = 0.5
"""Least time (s) between two updates of the progress line on a terminal."""
LOG_INTERVAL_S = 15.0
"""Least time (s) between two progress lines when stderr is a file or a pipe."""
RECENT_INTERVALS = 32
"""Intervals between reports (blocks of steps) whose median gives a run's pace."""


def _is_terminal(stream):
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


class Line:
    """One line of progress on `stream`: on a terminal (`terminal`) rewritten in place (`\\r`,
    padded to `width` characters), otherwise (a log) one plain line per `write`."""

    def __init__(self, stream: TextIO, terminal: bool, width: int) -> None:
        self.stream, self.terminal, self.width = stream, terminal, width

    def write(self, text: str, last: bool = False) -> None:
        """Show `text`; `last`: end the line on a terminal (`end`)."""
        if self.terminal:
            self.stream.write(f"\r{text:<{self.width}}" + ("\n" if last else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def end(self) -> None:
        """End a terminal's rewritten line (a log's lines end as they are written)."""
        if self.terminal:
            self.stream.write("\n")
            self.stream.flush()


class Pacing:
    """The pace of a run, measured from its first report, and when the next line is due.

    The first report may include XLA's compilation (seconds to a minute), so the pace counts
    only the steps and seconds after it. The pace is the median of the seconds per step of the
    last `RECENT_INTERVALS` intervals between reports, so that one interval stretched by a
    pause (a suspended process, `kill -STOP`, a laptop's sleep) does not inflate the estimate
    for the rest of the run, and a change of machine load shows within that many reports.
    A line is due at most every `interval_s` (s). Shared by `Progress` (over a whole run) and
    `SweepProgress.within_chunk` (a sweep's running chunk).
    """

    def __init__(self, interval_s: float) -> None:
        self.interval_s = interval_s
        self.previous = None  # (clock s, steps done) at the last report that made steps
        self.recent = collections.deque(maxlen=RECENT_INTERVALS)  # s per step, per interval
        self.last_shown = None  # clock (s) of the last line written

    def report(self, now: float, done_steps: int) -> bool:
        """Record a report at clock `now` (s) with `done_steps` done.

        Returns: True if it is the first, which only sets the pace's origin."""
        if self.previous is None:
            self.previous = (now, done_steps)
            return True
        previous_time, previous_steps = self.previous
        if done_steps > previous_steps and now > previous_time:
            self.recent.append((now - previous_time) / (done_steps - previous_steps))
            self.previous = (now, done_steps)
        return False

    def due(self, now: float) -> bool:
        """Whether `interval_s` has passed since the last line at clock `now` (s); a True counts
        the line as written."""
        if self.last_shown is not None and now - self.last_shown < self.interval_s:
            return False
        self.last_shown = now
        return True

    def seconds_per_step(self) -> float | None:
        """Wall seconds per step (the median over recent intervals); None until steps were made
        after the first report."""
        return statistics.median(self.recent) if self.recent else None


class Progress:
    """Reports the steps done of `total_steps` (each `dt_s` long) for `cells` cells.

    `update(done_steps)` after each chunk, `close()` at the end. With `enabled` false it prints
    nothing. `stream` defaults to stderr and `clock` to `time.perf_counter` (both replaceable
    for tests).
    """

    def __init__(self, total_steps: int, dt_s: float, cells: int, enabled: bool,
                 stream: TextIO | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.total, self.dt, self.cells, self.enabled = total_steps, dt_s, cells, enabled
        self.stream = sys.stderr if stream is None else stream
        self.clock = clock
        self.terminal = _is_terminal(self.stream)
        self.line = Line(self.stream, self.terminal, width=100)
        self.started = clock()
        self.pacing = Pacing(TERMINAL_INTERVAL_S if self.terminal else LOG_INTERVAL_S)
        self.shown = False
        self.lock = threading.Lock()
        self.timer = None
        if enabled:
            self.timer = threading.Timer(PROGRESS_AFTER_S, self._compiling)
            self.timer.daemon = True
            self.timer.start()

    def _write(self, text):
        with self.lock:
            self.line.write(text)
            self.shown = True

    def _compiling(self):
        if self.pacing.previous is None:  # no chunk has returned yet
            self._write(f"[jaxad] compiling and running the first chunk, "
                        f"{self.cells} cell(s)…")

    def _cancel_timer(self):
        if self.timer is not None:
            self.timer.cancel()
            self.timer = None

    def update(self, done_steps: int) -> None:
        """Report `done_steps` of `total_steps` done (after each chunk)."""
        now = self.clock()
        if self.pacing.report(now, done_steps):
            self._cancel_timer()
        elapsed = now - self.started
        finished = done_steps >= self.total
        if not self.enabled or (elapsed < PROGRESS_AFTER_S and not (finished and self.shown)):
            return
        if not self.pacing.due(now) and not finished:
            return
        fraction = done_steps / self.total
        text = (f"[jaxad] {100 * fraction:5.1f}%  {done_steps * self.dt:.3g}/"
                f"{self.total * self.dt:.3g} s simulated, {self.cells} cell(s), "
                f"{elapsed:.0f} s elapsed")
        if finished:
            text += ", done"
        else:
            text += ", " + self._time_left(done_steps)
        self._write(text)

    def _time_left(self, done_steps):
        seconds_per_step = self.pacing.seconds_per_step()
        if seconds_per_step is None:
            return "estimating time left (the first chunk included compilation)"
        return f"~{(self.total - done_steps) * seconds_per_step:.0f} s left"

    def close(self) -> None:
        """End the progress line (at the run's end)."""
        self._cancel_timer()
        if self.shown:
            with self.lock:
                self.line.end()


class Callback:
    """Passes each `update(done_steps)` on to `report(done_steps, total_steps)`, for a caller
    that shows progress its own way (`SweepProgress.within_chunk`)."""

    def __init__(self, report: Callable[[int, int], None], total_steps: int) -> None:
        self.report, self.total = report, total_steps

    def update(self, done_steps: int) -> None:
        """Pass `done_steps` on to the callback."""
        self.report(done_steps, self.total)

    def close(self) -> None:
        """Nothing to end: the callback shows what it likes."""


WITHIN_CHUNK_LOG_INTERVAL_S = 60.0
"""Least time (s) between two lines of a running chunk's progress in a log (a file or a pipe);
on a terminal the line is rewritten at most every `TERMINAL_INTERVAL_S`."""


COMPILE_ESTIMATE_S = 15.0
"""Seconds to compile one capacity bucket's chunk program, in the time left until a compile
has been measured in this process: about 15 s for two species on this project's 2-core CPU
(the sweeps page's "capacity buckets"); after that, the median of those measured."""


class SweepProgress:
    """Progress over chunks on `stream`: one updating line on a terminal, plain lines
    otherwise. A line when a chunk starts (saying whether it compiles first) and one when it
    ends. Chunks and cells are counted against the whole plan, the chunks finished before this
    run included (`done_chunks`, `done_cells`: a resumed store), so that a resumed run's last
    chunk reads "2/2", not "1/1".

    The time left is the work left (`jaxad.sweep.plan.chunk_work`) at the seconds per unit of
    work measured without compile time, the median over the finished chunks (so that one chunk
    stretched by a suspended process does not inflate it; `Pacing` does the same within a
    chunk), plus the compiling still to come: one compile per capacity bucket not yet run in
    this process (`buckets`: the bucket of each chunk left, in the order they run), at the
    median compile time measured so far, or `COMPILE_ESTIMATE_S` before any. While a chunk
    runs, `within_chunk` reports its share of steps done (a chunk of a large sweep may run for
    an hour). `clock`: `time.perf_counter` (replaceable for tests)."""

    def __init__(self, total_chunks: int, total_cells: int, total_work: float, stream: TextIO,
                 enabled: bool, clock: Callable[[], float] = time.perf_counter,
                 done_chunks: int = 0, done_cells: int = 0, buckets: Iterable[int] = ()
                 ) -> None:
        self.total_chunks, self.total_cells, self.total_work = (total_chunks, total_cells,
                                                                total_work)
        self.stream, self.enabled, self.clock = stream, enabled, clock
        self.terminal = enabled and _is_terminal(stream)
        self.line = Line(stream, self.terminal, width=110)
        self.start = clock()
        self.chunks, self.cells, self.work = done_chunks, done_cells, 0
        self.compile_seconds = 0.0
        self.seconds_per_work = []  # one per finished chunk, compile time excluded
        self.uncompiled = set(buckets)  # buckets whose program this process has not compiled
        self.compiles = []  # measured compile seconds of a bucket's first chunk here
        self.compiling = None  # the bucket the running chunk compiles, if it does

    def _write(self, line, last=False):
        self.line.write(line, last)

    def compile_estimate_s(self) -> float:
        """Seconds one bucket's compile is expected to take (see the class docstring)."""
        return statistics.median(self.compiles) if self.compiles else COMPILE_ESTIMATE_S

    def _compiling_left_s(self):
        """Seconds of compiling still to come after the running chunk's."""
        return len(self.uncompiled - {self.compiling}) * self.compile_estimate_s()

    def chunk_started(self, cells: int, bucket: int | None = None) -> None:
        """Before a chunk of `cells` cells of capacity bucket `bucket` runs here."""
        self.compiling = bucket if bucket is not None and bucket in self.uncompiled else None
        if not self.enabled:
            return
        what = (f"compiling its program (~{self.compile_estimate_s():.0f} s), then running"
                if self.compiling is not None else "running")
        self._write(f"[jaxad sweep] chunk {self.chunks + 1}/{self.total_chunks} ({cells} "
                    f"cells): {what}; {self.clock() - self.start:.0f} s elapsed")

    def chunk_done(self, info: dict, work: float, bucket: int | None = None) -> None:
        """After a chunk whose `jaxad.sweep.run_stored_chunk` record is `info`, of cost `work`
        and capacity bucket `bucket`."""
        self.chunks += 1
        self.cells += info["cells"]
        self.work += work
        self.compile_seconds += info["compile_time_s"]
        if bucket is not None and bucket in self.uncompiled:
            self.uncompiled.discard(bucket)
            self.compiles.append(info["compile_time_s"])
        self.compiling = None
        run_here = work * (1.0 - info.get("resumed_share", 0.0))  # a resumed chunk's rest
        self.seconds_per_work.append(
            max(info["wall_time_s"] - info["compile_time_s"], 0.0) / max(run_here, 1e-12))
        if not self.enabled:
            return
        elapsed = self.clock() - self.start
        left = ((self.total_work - self.work) * statistics.median(self.seconds_per_work)
                + self._compiling_left_s())
        self._write(f"[jaxad sweep] chunk {self.chunks}/{self.total_chunks} "
                    f"({self.cells}/{self.total_cells} cells), {elapsed:.0f} s elapsed "
                    f"({self.compile_seconds:.0f} s compiling), ~{left:.0f} s left",
                    last=self.chunks == self.total_chunks)

    def within_chunk(self, work: float) -> Callable[[int, int], None]:
        """A `jaxad.simulate` progress callback `(done_steps, total_steps)` for the next chunk
        to finish, of cost `work`. Its first report only starts the clock (the first block of
        steps may include compiling); later ones print the chunk's share of steps done and the
        sweep's time left: this chunk's at its own pace, the rest at the finished chunks'
        seconds per unit of work (this chunk's while none has finished), and the compiling
        still to come."""
        pacing = Pacing(TERMINAL_INTERVAL_S if self.terminal else WITHIN_CHUNK_LOG_INTERVAL_S)

        def report(done_steps, total_steps):
            now = self.clock()
            if pacing.report(now, done_steps) or done_steps >= total_steps:
                return
            seconds_per_step = pacing.seconds_per_step()
            if seconds_per_step is None or not pacing.due(now):
                return
            seconds_per_work = (statistics.median(self.seconds_per_work)
                                if self.seconds_per_work else seconds_per_step * total_steps / work)
            left = ((total_steps - done_steps) * seconds_per_step
                    + (self.total_work - self.work - work) * seconds_per_work
                    + self._compiling_left_s())
            self._write(f"[jaxad sweep] chunk {self.chunks + 1}/{self.total_chunks}: "
                        f"{100 * done_steps / total_steps:.0f}% of its steps, "
                        f"{now - self.start:.0f} s elapsed, ~{left:.0f} s left")

        return report
