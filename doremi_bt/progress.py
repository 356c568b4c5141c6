"""A progress bar with an ETA, on stderr, redrawn in place on a terminal and every 5% otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO

BAR_WIDTH = 30


def _clock(seconds: float) -> str:
    seconds = round(seconds)
    return f"{seconds // 3600:d}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class Progress:
    def __init__(
        self, total: int, skipped: int = 0, enabled: bool = True, stream: TextIO | None = None
    ) -> None:
        self.total = total
        self.skipped = skipped
        self.done = 0
        self.failed = 0
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.start = time.perf_counter()
        self.interactive = self.stream.isatty()
        self._last_percent = -5
        if enabled and skipped:
            print(f"resuming: {skipped} episodes already recorded, {total} to run", file=self.stream)

    def line(self) -> str:
        elapsed = time.perf_counter() - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        filled = int(BAR_WIDTH * self.done / self.total) if self.total else BAR_WIDTH
        eta = _clock(left) if rate > 0 else "?"
        crashed = f", {self.failed} crashed" if self.failed else ""
        return (
            f"[{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {self.done}/{self.total}{crashed} "
            f"{rate:.1f} ep/s elapsed {_clock(elapsed)} ETA {eta}"
        )

    def advance(self, failed: bool = False) -> None:
        self.done += 1
        self.failed += failed
        if not self.enabled:
            return
        percent = int(100 * self.done / self.total) if self.total else 100
        if self.interactive:
            print("\r" + self.line(), end="", file=self.stream, flush=True)
        elif percent >= self._last_percent + 5 or self.done == self.total:
            self._last_percent = percent
            print(self.line(), file=self.stream, flush=True)

    def close(self) -> None:
        if self.enabled and self.interactive:
            print(file=self.stream)
