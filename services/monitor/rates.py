"""Sliding-window message rates, in any clock given as integer nanoseconds (pure: no Zenoh, no clock of its own).

The monitor runs one meter per topic on its own wall clock (arrival times) and one on simulation time (the messages'
``stamp_ns``), so a slow loop in lockstep (fewer frames per wall second, still 30 per sim second) is told apart from
frames being dropped (fewer per sim second too).
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable

NS_PER_S = 1_000_000_000


class RateMeter:
    """Events per second over the window (now - window, now] of one clock.

    Events may arrive out of order (stamps of different frames interleave); they are kept sorted. The rate is the
    count in the window divided by the window's length: a stream that stops reads 0 one window later.
    """

    def __init__(self, window_s: float = 1.0) -> None:
        if window_s <= 0:
            raise ValueError(f"window_s {window_s}: must be > 0")
        self.window_ns = round(window_s * NS_PER_S)
        self._times_ns: list[int] = []

    def add(self, t_ns: int) -> None:
        bisect.insort(self._times_ns, t_ns)

    def rate_hz(self, now_ns: int) -> float:
        """Events per second in (now - window, now]; also forgets events that fell out of the window."""
        start = bisect.bisect_right(self._times_ns, now_ns - self.window_ns)
        del self._times_ns[:start]
        count = bisect.bisect_right(self._times_ns, now_ns)
        return count * NS_PER_S / self.window_ns


class TopicRates:
    """A wall-clock and a sim-clock :class:`RateMeter` for each named topic."""

    def __init__(self, names: Iterable[str], window_s: float = 1.0) -> None:
        self.names = tuple(names)
        self._wall = {name: RateMeter(window_s) for name in self.names}
        self._sim = {name: RateMeter(window_s) for name in self.names}

    def add(self, name: str, wall_ns: int, stamp_ns: int) -> None:
        """One message of topic ``name`` arrived at wall time ``wall_ns`` carrying sim time ``stamp_ns``."""
        self._wall[name].add(wall_ns)
        self._sim[name].add(stamp_ns)

    def snapshot(self, wall_now_ns: int, sim_now_ns: int) -> tuple[dict[str, float], dict[str, float]]:
        """({topic: Hz of wall time}, {topic: Hz of sim time}) over the windows ending at the two clocks' now."""
        wall = {name: meter.rate_hz(wall_now_ns) for name, meter in self._wall.items()}
        sim = {name: meter.rate_hz(sim_now_ns) for name, meter in self._sim.items()}
        return wall, sim
