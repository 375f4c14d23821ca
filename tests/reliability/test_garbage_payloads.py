"""The flood's malformed payloads (garbage.py) are refused by their decoders, every kind on every topic; replays
are the one kind that decodes, and the consumers' sequence guards refuse those instead."""

from __future__ import annotations

import collections

from common import topics
from common.freshness import SequenceGuard
from common.messages import MessageError

from .garbage import KINDS, NOT_REPLAYABLE, TEMPLATES, Garbage


def test_every_malformed_payload_is_refused_and_every_replay_is_stale() -> None:
    recent = {name: [message.encode()] for name, message in TEMPLATES.items()}
    garbage = Garbage(seed=5, replay_source=lambda name: recent[name])
    kinds = collections.Counter()
    guard = SequenceGuard()
    for topic in topics.TOPICS:
        guard.stale_reason(topic, 10)  # the consumer has already seen seq 10; the templates carry seq 5
        for _ in range(len(KINDS) * 30):
            kind, payload = garbage.next(topic.name)
            kinds[topic.name, kind] += 1
            try:
                message = topic.message.decode(payload)
            except MessageError:
                assert kind != "replay", f"a replay of {topic.name} did not decode"
                continue
            assert kind == "replay", f"{kind} payload for {topic.name} decoded as {message}"
            assert guard.stale_reason(topic, message.seq) is not None
    for topic in topics.TOPICS:
        expected = set(KINDS) - ({"replay"} if topic.name in NOT_REPLAYABLE else set())
        assert {kind for (name, kind) in kinds if name == topic.name} == expected
