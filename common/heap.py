"""Giving the C heap's free memory back to the operating system now and then (glibc only; a no-op elsewhere).

The services pass 230 KB camera frames through several threads (Zenoh's and their own). glibc serves buffers of that
size from its heaps once it has seen them freed, and keeps the freed pages: a backlog during a load spike raises the
resident set for good. Measured on the monitor at 30 frames/s with the machine loaded: +3.2 MB in 4 min without
trimming, +0.9 MB with ``malloc_trim(0)`` every 10 s (0.4 ms a call, 6 ms at most).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import threading
from collections.abc import Callable
from types import TracebackType

log = logging.getLogger(__name__)

TRIM_INTERVAL_S = 10.0


def _load_malloc_trim() -> Callable[[int], int] | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        trim = ctypes.CDLL(name).malloc_trim
    except (OSError, AttributeError):  # not glibc (musl, macOS): nothing to trim with
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return trim


_MALLOC_TRIM = _load_malloc_trim()


def trim_free_heap() -> bool:
    """Return the heap's free pages to the OS; False where the C library cannot (then nothing happened)."""
    if _MALLOC_TRIM is None:
        return False
    _MALLOC_TRIM(0)
    return True


class HeapTrimmer:
    """A daemon thread that calls :func:`trim_free_heap` every ``interval_s`` while the context is open."""

    def __init__(self, interval_s: float = TRIM_INTERVAL_S) -> None:
        if interval_s <= 0:
            raise ValueError(f"interval_s {interval_s}: must be > 0")
        self.interval_s = interval_s
        self.trims = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="heap-trimmer", daemon=True)

    def __enter__(self) -> HeapTrimmer:
        if _MALLOC_TRIM is not None:
            self._thread.start()
        else:
            log.debug("no malloc_trim in this C library: the heap is not trimmed")
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(1.0)

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            if trim_free_heap():
                self.trims += 1
