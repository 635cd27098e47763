"""A small progress line for long offline work, shown only when stderr is a terminal."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``update(done)`` redraws ``label: 42% (done/total unit)`` at most ten times a second.

    Silent when the stream is not a terminal (scripts, CI, pipes) or ``enabled`` is false.
    """

    def __init__(
        self,
        label: str,
        total: int | None,
        *,
        unit: str = "samples",
        stream: TextIO | None = None,
        enabled: bool | None = None,
    ) -> None:
        self._stream = stream if stream is not None else sys.stderr
        self._enabled = self._stream.isatty() if enabled is None else enabled
        self._label = label
        self._total = total
        self._unit = unit
        self._last = 0.0
        self._done = 0

    def update(self, done: int) -> None:
        self._done = done
        if not self._enabled:
            return
        now = time.monotonic()
        if now - self._last < 0.1:
            return
        self._last = now
        self._draw()

    def _draw(self) -> None:
        if self._total:
            total = max(self._total, self._done)  # a resampled input's total is about right
            frac = self._done / total
            width = 30
            bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
            text = f"{self._label} [{bar}] {frac:4.0%} ({self._done}/{total} {self._unit})"
        else:
            text = f"{self._label} {self._done} {self._unit}"
        self._stream.write("\r" + text)
        self._stream.flush()

    def close(self, done: int | None = None) -> None:
        """The last line, with ``done`` when given (the count at the end, not the last one
        drawn); once: the lines after it start on their own line."""
        if done is not None:
            self._done = done
        if self._enabled:
            self._enabled = False
            self._draw()
            self._stream.write("\n")
            self._stream.flush()
