"""Progress of long work (runs, sweeps, renders) on stderr, on a terminal or in a log.

On a terminal a ``tqdm`` bar redraws in place. Elsewhere (batch jobs, ``nohup``, CI logs)
a bar's carriage returns would fill the log with one long garbled line, so a plain line is
written every ``interval`` seconds instead, plus one at the end: the log shows that the
work is alive and how far it got. The remaining time is shown only once it can be
estimated (never "ETA nan").
"""

from __future__ import annotations

import os
import sys
import time
from typing import TextIO

#: Seconds between plain lines when stderr is not a terminal (``DWKNN_PROGRESS_INTERVAL``).
DEFAULT_LOG_INTERVAL = 30.0
LINE_FORMAT = "{desc}: {n_fmt}/{total_fmt} {unit} ({percentage:.0f} %), {elapsed} elapsed, {remaining} left"


def log_interval() -> float:
    """The plain-line interval: ``DWKNN_PROGRESS_INTERVAL`` seconds if set and positive."""
    try:
        value = float(os.environ.get("DWKNN_PROGRESS_INTERVAL", DEFAULT_LOG_INTERVAL))
    except ValueError:
        return DEFAULT_LOG_INTERVAL
    return value if value > 0 else DEFAULT_LOG_INTERVAL


class Progress:
    """``progress(done, total)`` after each unit of work; ``close()`` when it ends early.

    ``enabled=False`` is silent (``--quiet``); ``None`` reports on stderr in the form that
    suits it (a bar on a terminal, lines in a log). ``unit`` names what is counted.
    """

    def __init__(self, label: str, enabled: bool | None = None, unit: str = "steps",
                 stream: TextIO | None = None, interval: float | None = None):
        self.label = label
        self.unit = unit
        self.enabled = True if enabled is None else bool(enabled)
        self.stream = stream if stream is not None else sys.stderr
        self.interactive = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval = log_interval() if interval is None else interval
        self.t0 = time.perf_counter()
        self.last_line = -float("inf")  # the first call writes a line: the work has started
        self.bar = None
        self.finished = False
        self.first: tuple[float, int] | None = None  # (time, count) of the first call

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or self.finished:
            return
        if self.interactive:
            self._bar(done, total)
        else:
            self._line(done, total)
        if done >= total:
            self.close()

    def _bar(self, done: int, total: int) -> None:
        from tqdm import tqdm

        if self.bar is None:
            self.bar = tqdm(total=total, desc=self.label, unit=self.unit.rstrip("s") or "it",
                            file=self.stream, mininterval=0.2, dynamic_ncols=True, leave=True)
        self.bar.update(done - self.bar.n)

    def _line(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if done < total and now - self.last_line < self.interval:
            return
        self.last_line = now
        self.stream.write(self.format_line(done, total, now - self.t0) + "\n")
        self.stream.flush()

    def format_line(self, done: int, total: int, elapsed: float) -> str:
        """One log line: count, percentage, elapsed and (once estimable) remaining time.

        The rate is measured from the first call on, so set-up before the first unit of
        work (a model compile, a GL context) does not inflate the estimate."""
        from tqdm import tqdm

        now = self.t0 + elapsed
        if self.first is None:
            self.first = (now, done)
        t1, d1 = self.first
        remaining = "?" if done <= d1 else \
            tqdm.format_interval((now - t1) / (done - d1) * max(total - done, 0))
        fmt = LINE_FORMAT.replace("{unit}", self.unit).replace("{remaining}", remaining)
        return tqdm.format_meter(done, total, elapsed, prefix=self.label, bar_format=fmt)

    def close(self) -> None:
        """End the bar (a no-op for log lines); later calls report nothing."""
        self.finished = True
        if self.bar is not None:
            self.bar.close()
            self.bar = None
