"""A terminal progress bar that appears only for runs longer than about two seconds."""

from __future__ import annotations

import time


class Progress:
    """Progress of ``total`` steps on ``stream`` (stderr), shown after ``delay`` seconds.

    Drawn only when enabled and the stream is a terminal, so logs and CI stay clean.
    """

    def __init__(self, total, enabled=True, stream=None, label="", delay=2.0, every=0.25):
        self.total = max(1, int(total))
        self.stream = stream
        self.enabled = bool(enabled and stream is not None and getattr(stream, "isatty", lambda: False)())
        self.label = label
        self.start = time.perf_counter()
        self.delay, self.every = delay, every
        self.last = 0.0
        self.drawn = False
        self.extra = ""

    def update(self, done, extra=""):
        if not self.enabled:
            return
        now = time.perf_counter()
        elapsed = now - self.start
        if elapsed < self.delay or now - self.last < self.every:
            return
        self.last = now
        self.extra = extra or self.extra
        frac = min(1.0, done / self.total)
        eta = elapsed * (1 - frac) / frac if frac > 0 else 0.0
        bar = "#" * int(30 * frac)
        self.stream.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}% "
                          f"{elapsed:6.1f}s elapsed, {eta:6.1f}s left {self.extra}")
        self.stream.flush()
        self.drawn = True

    def close(self):
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
