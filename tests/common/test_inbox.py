"""common.node.Inbox with stand-in samples (no Zenoh): FIFO streams, latest-only streams, and the newest few kept."""

from __future__ import annotations

from dataclasses import dataclass

from common.node import Inbox


@dataclass
class Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass
class Sample:
    """What the inbox reads of a Zenoh sample: its key, its payload and (here none) its source info."""

    key_expr: str
    payload: Payload
    source_info: None = None


def sample(text: str) -> Sample:
    return Sample("mav/mav0/camera/image", Payload(text.encode()))


def taken(inbox: Inbox) -> list[tuple[str, bytes]]:
    out = []
    while (received := inbox.get(timeout_s=0.0)) is not None:
        out.append((received.name, received.payload))
    return out


def test_queued_streams_come_first_then_the_newest_of_a_latest_only_stream() -> None:
    inbox = Inbox()
    for text in ("f0", "f1", "f2"):
        inbox.put("frames", sample(text), latest_only=True)
    inbox.put("alive", sample("a0"), latest_only=False)
    inbox.put("alive", sample("a1"), latest_only=False)
    assert inbox.newer_waiting("frames") and not inbox.newer_waiting("alive")
    assert taken(inbox) == [("alive", b"a0"), ("alive", b"a1"), ("frames", b"f2")]
    assert not inbox.newer_waiting("frames")


def test_keep_two_holds_the_two_newest_oldest_first() -> None:
    inbox = Inbox()
    for text in ("f0", "f1", "f2"):
        inbox.put("frames", sample(text), latest_only=True, keep=2)
    received = inbox.get(timeout_s=0.0)
    assert received is not None and received.payload == b"f1"
    assert inbox.newer_waiting("frames"), "f2 is still held"
    inbox.put("frames", sample("f3"), latest_only=True, keep=2)
    assert taken(inbox) == [("frames", b"f2"), ("frames", b"f3")]
    assert not inbox.newer_waiting("frames")
    assert inbox.get(timeout_s=0.01) is None


def test_a_full_queue_drops_its_oldest_and_counts_it_by_name() -> None:
    inbox = Inbox(fifo_limit=3)
    for name, text in (("state", "s0"), ("line", "l0"), ("state", "s1"), ("state", "s2"), ("cmd", "c0")):
        inbox.put(name, sample(text), latest_only=False)
    assert inbox.queued() == 3
    assert inbox.overflowed == {"state": 1, "line": 1}
    assert taken(inbox) == [("state", b"s1"), ("state", b"s2"), ("cmd", b"c0")]


def test_a_larger_limit_keeps_what_is_queued_and_stops_the_drops() -> None:
    inbox = Inbox(fifo_limit=2)
    inbox.put("state", sample("s0"), latest_only=False)
    inbox.set_fifo_limit(4)
    for text in ("s1", "s2", "s3"):
        inbox.put("state", sample(text), latest_only=False)
    assert not inbox.overflowed
    assert [payload for _, payload in taken(inbox)] == [b"s0", b"s1", b"s2", b"s3"]
