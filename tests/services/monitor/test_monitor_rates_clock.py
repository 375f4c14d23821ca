"""The monitor's rates while it is behind its inbox: the window ends at the last message taken, not at now."""

from __future__ import annotations

from services.monitor.rates import NS_PER_S, TopicRates
from services.monitor.shell import rates_clock

FRAME_NS = NS_PER_S // 30


def test_now_when_nothing_waits_and_the_last_arrival_when_a_backlog_does() -> None:
    assert rates_clock(10 * NS_PER_S, 7 * NS_PER_S, backlog=0) == 10 * NS_PER_S
    assert rates_clock(10 * NS_PER_S, 7 * NS_PER_S, backlog=90) == 7 * NS_PER_S
    assert rates_clock(10 * NS_PER_S, 11 * NS_PER_S, backlog=1) == 10 * NS_PER_S  # never past now


def test_a_monitor_three_seconds_behind_still_reads_30_hz() -> None:
    arrivals = [i * FRAME_NS for i in range(300)]  # 30 Hz for 10 s
    taken = [t for t in arrivals if t <= 7 * NS_PER_S]  # the monitor has worked through the first 7 s
    as_before, as_now = TopicRates(["camera"], window_s=1.0), TopicRates(["camera"], window_s=1.0)
    for t in taken:
        as_before.add("camera", t, t)
        as_now.add("camera", t, t)
    now_ns = 10 * NS_PER_S
    at_now, _ = as_before.snapshot(now_ns, now_ns)
    at_clock, _ = as_now.snapshot(rates_clock(now_ns, taken[-1], backlog=len(arrivals) - len(taken)), now_ns)
    assert at_now["camera"] == 0.0  # what the window at now held: none of the frames counted so far
    assert abs(at_clock["camera"] - 30.0) <= 1.0  # 30 or 31 frames in a 1 s window, by where it starts
