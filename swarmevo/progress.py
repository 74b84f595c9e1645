"""A one-line progress display on a terminal; silent otherwise."""

import sys
import time
from typing import TextIO


class Progress:
    """Call update(done) often; it redraws at most every `interval` seconds."""

    def __init__(self, total: int, label: str = "", enabled: bool | None = None,
                 stream: TextIO = sys.stderr, interval: float = 0.25) -> None:
        self.total = max(1, total)
        self.label = label
        self.stream = stream
        self.enabled = stream.isatty() if enabled is None else enabled
        self.interval = interval
        self.start = time.perf_counter()
        self._last = 0.0

    def update(self, done: int, extra: str = "", force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < self.interval:
            return
        self._last = now
        elapsed = now - self.start
        frac = min(1.0, done / self.total)
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else float("nan")
        bar = "#" * int(30 * frac)
        self.stream.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}% {done}/{self.total} "
                          f"{rate:,.0f}/s eta {eta:5.0f}s {extra}\x1b[K")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
