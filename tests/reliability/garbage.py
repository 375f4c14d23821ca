"""Malformed payloads for every topic: each one must be refused by every decoder (or, for replays, by every
consumer's sequence guard).

Kinds, cycled per topic: random bytes; msgpack that is not a map; a wrong schema version; a missing field; a field
of the wrong type; NaN or infinity in a number; a topic-specific bad value (images of zero size, over 4096 px, with
the wrong data length or encoding, or big payloads of the wrong shape; commands over the limits; unknown
enumeration values); and replays of real messages seen earlier in the flight (not for ``request``, which has two
publishers and no guard, nor ``stats``, which has no seq: those get random bytes instead).
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from typing import Any

import msgpack
import numpy as np

from common import messages as m
from common import topics

KINDS = ("random_bytes", "not_a_map", "wrong_version", "missing_field", "wrong_type", "not_finite", "bad_value",
         "replay")
NOT_REPLAYABLE = {topics.REQUEST.name, topics.STATS.name}

TEMPLATES: dict[str, m.Message] = {
    topics.CAMERA_IMAGE.name: m.CameraImage.from_array(5, 1_000, np.zeros((12, 16, 3), np.uint8), 70.0, 70.0),
    topics.STATE.name: m.VehicleState(5, 1_000, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0,
                                      m.Phase.FOLLOW),
    topics.LINE.name: m.LineDetection(5, 5, 1_000, True, (160.0, 120.0), (160.0, 120.0), 0.0, 4, 320, 240, 1.0),
    topics.DIRECTION.name: m.Direction(5, 5, 1_000, m.Command.FORWARD),
    topics.CMD_VEL.name: m.VelocityCommand(5, 5, 1_000, 0.2, 0.0, 0.0, 0.0),
    topics.REQUEST.name: m.FlightRequest(5, 1_000, m.Request.LAND, "garbage"),
    topics.STATS.name: m.MonitorStats(1_000, {"camera": 30.0}, {"camera": 30.0}, 1.0, 0.0, 0.0, 0.0, "follow"),
}
WRONG_TYPES: tuple[Any, ...] = ("text", 3, -4, 2.5, True, None, [1, 2], {"a": 1}, b"\x00\x01")


def _pack(wire: Any) -> bytes:
    return msgpack.packb(wire, use_bin_type=True)


def _wrong_type_for(value: Any, rng: random.Random) -> Any:
    """A value of another type than ``value`` (bool counts apart from int; int and float are both numbers)."""
    def same_kind(candidate: Any) -> bool:
        if isinstance(value, bool) or isinstance(candidate, bool):
            return type(value) is type(candidate)
        numbers = (int, float)
        if isinstance(value, numbers) and isinstance(candidate, numbers):
            return True
        return type(value) is type(candidate) or (isinstance(value, (list, tuple))
                                                  and isinstance(candidate, (list, tuple)))
    choices = [c for c in WRONG_TYPES if not same_kind(c) and not (value is None and c is None)]
    if value is None:  # an optional field: anything but None and its own type; a bare number is wrong for a pair
        choices = ["text", True, {"a": 1}, b"\x00"]
    return rng.choice(choices)


def _bad_value(topic: str, wire: dict[str, Any], rng: random.Random) -> bytes:
    if topic == topics.CAMERA_IMAGE.name:
        case = rng.randrange(6)
        if case == 0:
            wire.update(width=0, height=0, data=b"")  # zero-sized
        elif case == 1:
            wire.update(width=5000, height=5000, data=b"\x00" * 300)  # over 4096 px a side
        elif case == 2:
            wire["data"] = wire["data"][:-1]  # one byte short of width * height * 3
        elif case == 3:
            wire["encoding"] = "rgb8"
        elif case == 4:
            wire["hfov_deg"] = 0.0
        else:  # a big payload (2 MB) one row longer than its sides say
            wire.update(width=800, height=800, data=bytes(rng.getrandbits(8) for _ in range(48)) * 40_050)
    elif topic == topics.CMD_VEL.name:
        wire[rng.choice(["vx", "vy", "vz"])] = rng.choice([-1, 1]) * rng.uniform(5.01, 1e6)
        if rng.random() < 0.5:
            wire.update(vx=0.1, vy=0.0, vz=0.0, yaw_rate=rng.choice([-1, 1]) * rng.uniform(3.01, 100.0))
    elif topic == topics.STATE.name:
        wire[rng.choice(["phase", "position"])] = rng.choice(["flying", "FOLLOW", [0.0, 0.0], [0.0] * 4])
    elif topic == topics.LINE.name:
        wire[rng.choice(["seq", "width", "segments"])] = -rng.randrange(1, 2**31)
    elif topic == topics.DIRECTION.name:
        wire["command"] = rng.choice(["up", "FORWARD", "", "land"])
    elif topic == topics.REQUEST.name:
        wire["request"] = rng.choice(["explode", "LAND", "", "takeoff"])
    else:  # stats
        wire["rates_hz"] = rng.choice([{"camera": "fast"}, [30.0], {"camera": float("nan")}])
    return _pack(wire)


class Garbage:
    """Makes malformed payloads; ``replay_source(topic)`` gives real payloads seen earlier, oldest first."""

    def __init__(self, seed: int, replay_source: Callable[[str], Sequence[bytes]]) -> None:
        self.rng = random.Random(seed)
        self.replay_source = replay_source
        self._turn: dict[str, int] = {}

    def next(self, topic: str) -> tuple[str, bytes]:
        """(kind, payload) of the next malformed message for ``topic``."""
        turn = self._turn.get(topic, 0)
        self._turn[topic] = turn + 1
        kind = KINDS[turn % len(KINDS)]
        if kind == "replay" and topic in NOT_REPLAYABLE:
            kind = "random_bytes"
        if kind == "replay":
            old = self.replay_source(topic)
            if old:
                return kind, old[self.rng.randrange(len(old))]
            kind = "random_bytes"  # nothing seen yet to replay
        return kind, self._make(kind, topic)

    def _make(self, kind: str, topic: str) -> bytes:
        rng = self.rng
        wire = TEMPLATES[topic].to_wire()
        fields = [name for name in wire if name != "v"]
        if kind == "random_bytes":
            return bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 300)))
        if kind == "not_a_map":
            return _pack(rng.choice([42, -1, "camera", None, [1, 2, 3], [wire], b"\x93\x01", 3.5, True]))
        if kind == "wrong_version":
            wire["v"] = rng.choice([0, 3, 99, -1, "1", None, True, 1.0, [1]])
            if rng.random() < 0.2:
                del wire["v"]
            return _pack(wire)
        if kind == "missing_field":  # a field a payload must have (one optional on the wire would still decode)
            del wire[rng.choice([name for name in fields if name not in TEMPLATES[topic].OPTIONAL_ON_WIRE])]
            return _pack(wire)
        if kind == "wrong_type":
            name = rng.choice(fields)
            value = _wrong_type_for(wire[name], rng)
            optional = TEMPLATES[topic].CHECKS[name].__name__ == "optional_check"  # None is a valid value there
            wire[name] = "text" if value is None and optional else value
            return _pack(wire)
        if kind == "not_finite":
            bad = rng.choice([float("nan"), float("inf"), float("-inf")])
            floats = [n for n in fields if isinstance(wire[n], float)]
            vectors = [n for n in fields if isinstance(wire[n], list) and wire[n] and isinstance(wire[n][0], float)]
            if floats and (not vectors or rng.random() < 0.5):
                wire[rng.choice(floats)] = bad
            elif vectors:
                name = rng.choice(vectors)
                wire[name][rng.randrange(len(wire[name]))] = bad
            else:  # no number that could be NaN (Direction, FlightRequest): an integer out of range instead
                wire["stamp_ns"] = rng.choice([-1, -(2**40)])
            return _pack(wire)
        return _bad_value(topic, wire, rng)
