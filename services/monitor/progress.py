"""A live progress line on a terminal: one line rewritten in place, nothing at all when the stream is not a terminal
(a log file or a pipe gets no carriage returns)."""

from __future__ import annotations

import sys
from typing import TextIO


def bar(fraction: float, width: int = 20) -> str:
    """``[#######-------------]`` for a fraction in 0..1 (clamped)."""
    filled = round(max(0.0, min(1.0, fraction)) * width)
    return "[" + "#" * filled + "-" * (width - filled) + "]"


class ProgressLine:
    """``label [####----] done/total text`` on ``stream``, updated in place; silent unless ``stream`` is a TTY."""

    def __init__(self, label: str, total: int, stream: TextIO | None = None) -> None:
        self.label = label
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self._shown = False

    def update(self, done: int, text: str = "") -> None:
        if not self.enabled:
            return
        fraction = done / self.total if self.total else 1.0
        self.stream.write(f"\r{self.label} {bar(fraction)} {done}/{self.total} {text}\x1b[K")
        self.stream.flush()
        self._shown = True

    def close(self) -> None:
        """End the line (so that what follows starts on a fresh one)."""
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False
