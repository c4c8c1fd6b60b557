"""Progress of a long run on stderr, for `jaxad.simulate` (a host-side utility, no JAX).

What it prints, and why:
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


class Pacing:
    """The pace of a run, measured from its first report, and when the next line is due.

    The first report may include XLA's compilation (seconds to a minute), so the pace counts
    only the steps and seconds after it. The pace is the median of the seconds per step of the
    last `RECENT_INTERVALS` intervals between reports, so that one interval stretched by a
    pause (a suspended process, `kill -STOP`, a laptop's sleep) does not inflate the estimate
    for the rest of the run, and a change of machine load shows within that many reports.
    A line is due at most every `interval_s` (s). Shared by `Progress` (over a whole run) and
    `jaxad.sweep`'s line within a chunk.
    """

    def __init__(self, interval_s):
        self.interval_s = interval_s
        self.previous = None  # (clock s, steps done) at the last report that made steps
        self.recent = collections.deque(maxlen=RECENT_INTERVALS)  # s per step, per interval
        self.last_shown = None  # clock (s) of the last line written

    def report(self, now, done_steps):
        """Record a report at clock `now` (s) with `done_steps` done; True if it is the first,
        which only sets the pace's origin."""
        if self.previous is None:
            self.previous = (now, done_steps)
            return True
        previous_time, previous_steps = self.previous
        if done_steps > previous_steps and now > previous_time:
            self.recent.append((now - previous_time) / (done_steps - previous_steps))
            self.previous = (now, done_steps)
        return False

    def due(self, now):
        """True if `interval_s` has passed since the last line; counts the line as written."""
        if self.last_shown is not None and now - self.last_shown < self.interval_s:
            return False
        self.last_shown = now
        return True

    def seconds_per_step(self):
        """Wall seconds per step (the median over recent intervals); None until steps were made
        after the first report."""
        return statistics.median(self.recent) if self.recent else None


class Progress:
    """Reports the steps done of `total_steps` (each `dt_s` long) for `cells` cells.

    `update(done_steps)` after each chunk, `close()` at the end. With `enabled` false it prints
    nothing. `stream` defaults to stderr and `clock` to `time.perf_counter` (both replaceable
    for tests).
    """

    def __init__(self, total_steps, dt_s, cells, enabled, stream=None, clock=time.perf_counter):
        self.total, self.dt, self.cells, self.enabled = total_steps, dt_s, cells, enabled
        self.stream = sys.stderr if stream is None else stream
        self.clock = clock
        self.terminal = _is_terminal(self.stream)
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
            if self.terminal:
                self.stream.write(f"\r{text:<100}")
            else:
                self.stream.write(text + "\n")
            self.stream.flush()
            self.shown = True

    def _compiling(self):
        if self.pacing.previous is None:  # no chunk has returned yet
            self._write(f"[jaxad] compiling and running the first chunk, "
                        f"{self.cells} cell(s)…")

    def _cancel_timer(self):
        if self.timer is not None:
            self.timer.cancel()
            self.timer = None

    def update(self, done_steps):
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

    def close(self):
        self._cancel_timer()
        if self.shown and self.terminal:
            with self.lock:
                self.stream.write("\n")
                self.stream.flush()


class Callback:
    """Passes each `update(done_steps)` on to `report(done_steps, total_steps)`, for a caller
    that shows progress its own way (`jaxad.sweep`'s line over chunks)."""

    def __init__(self, report, total_steps):
        self.report, self.total = report, total_steps

    def update(self, done_steps):
        self.report(done_steps, self.total)

    def close(self):
        pass
