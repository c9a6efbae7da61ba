"""The progress line of a running co-simulation."""

from __future__ import annotations

import sys
import time as _time
from typing import TextIO


class Progress:
    """Simulated time, % and real-time factor on stderr.

    On a terminal one line is redrawn (at most 10 times a second); otherwise a line is
    printed every ``period`` seconds of wall time, so logs stay short. ``redraw``
    chooses between the two instead of the stream's ``isatty``.
    """

    def __init__(self, label: str, start: float, step: float, stream: TextIO | None = None,
                 period: float = 10.0, redraw: bool | None = None) -> None:
        self.label = label
        self.start = start
        self.step = step
        self.stream = stream if stream is not None else sys.stderr
        # redraw=True: the stream ends on a terminal through a parent that forwards it.
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if redraw is None \
            else redraw
        self.period = period
        self.t0 = _time.perf_counter()
        self.last = self.t0
        self.drawn = False

    def line(self, k: int, n: int) -> str:
        """The progress text after ``k`` of ``n`` steps."""
        wall = _time.perf_counter() - self.t0
        sim = k * self.step
        rtf = sim / wall if wall > 0 else float("inf")
        width = 30
        filled = int(width * k / n) if n else width
        bar = "#" * filled + "." * (width - filled)
        return (f"{self.label} [{bar}] t = {self.start + sim:.3f} s {100.0 * k / n:5.1f}% "
                f"{rtf:.2f}x real time")

    def __call__(self, k: int, n: int) -> None:
        now = _time.perf_counter()
        if self.tty:
            if now - self.last >= 0.1 or k == n:
                self.stream.write("\r" + self.line(k, n))
                self.stream.flush()
                self.drawn = True
                self.last = now
        elif now - self.last >= self.period:
            self.stream.write(self.line(k, n) + "\n")
            self.last = now

    def close(self) -> None:
        """End the redrawn line, if one was drawn."""
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
