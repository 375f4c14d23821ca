"""Zenoh's transmit threads under ``SCHED_BATCH``, for a service whose loop blocks as soon as it has published.

Zenoh sends from threads of its own, the workers of its transmit runtime (named ``tx-0``, ``tx-1``, ...): a ``put``
queues the message and wakes one of them. On a core that other busy work shares, that wake-up preempts the loop in
the middle of its ``put``, the other work then takes its turn on the core, and the message, not yet handed over,
waits with the loop: beside one busy process per core, the navigator's ``put`` of a command took 0.2 ms at the
median and 2.7 ms in the slowest 2 % of frames, and the command left only after it returned (BENCHMARKS.md, issue
12). Under ``SCHED_BATCH`` (the same weight and share; only no wake-up preemption) the woken thread waits until the
loop blocks on its inbox, which the detector and the navigator do right after their puts.

That suits the flight software only: camera_sim goes on computing the next frame after it publishes one, and its
frame would wait behind that work. Linux only (elsewhere :meth:`TransmitBatcher.apply` does nothing), and no
privilege is needed: any process may move its own threads from ``SCHED_OTHER`` to ``SCHED_BATCH``.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path

log = logging.getLogger(__name__)

TRANSMIT_THREAD_PREFIX = "tx-"  # zenoh's transmit runtime names its workers tx-0, tx-1, ...
TASKS_DIR = Path("/proc/self/task")


def transmit_threads(names: Mapping[int, str]) -> list[int]:
    """The thread ids, of ``{thread id: thread name}``, that are Zenoh transmit threads, in order."""
    return sorted(tid for tid, name in names.items() if name.startswith(TRANSMIT_THREAD_PREFIX))


def thread_names(tasks_dir: Path = TASKS_DIR) -> dict[int, str]:
    """``{thread id: name}`` of this process's threads (empty where /proc is not there)."""
    names: dict[int, str] = {}
    try:
        entries = list(tasks_dir.iterdir())
    except OSError:
        return names
    for entry in entries:
        try:
            names[int(entry.name)] = (entry / "comm").read_text().strip()
        except (OSError, ValueError):
            continue  # the thread ended while we looked
    return names


class TransmitBatcher:
    """Puts each Zenoh transmit thread of this process under ``SCHED_BATCH``, once; call :meth:`apply` after the
    session has connected and again wherever new transmit threads may have started (it skips those it has done)."""

    def __init__(self) -> None:
        self.batched: set[int] = set()
        self._supported = hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_BATCH")

    def apply(self) -> int:
        """Moves the transmit threads not yet moved; returns how many it moved now."""
        if not self._supported:
            return 0
        moved = 0
        for tid in transmit_threads(thread_names()):
            if tid in self.batched:
                continue
            self.batched.add(tid)  # tried once: a thread that refuses (or has gone) is not asked again
            try:
                os.sched_setscheduler(tid, os.SCHED_BATCH, os.sched_param(0))
            except OSError as exc:
                log.debug("Zenoh transmit thread %d: SCHED_BATCH refused (%s)", tid, exc)
                continue
            moved += 1
        return moved
