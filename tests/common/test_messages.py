"""Round trips and validation of every message in common/messages.py."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import messages as m

IMAGE = np.arange(8 * 6 * 3, dtype=np.uint8).reshape(6, 8, 3)

EXAMPLES: list[m.Message] = [
    m.CameraImage.from_array(3, 1_000, IMAGE, 70.0, 70.0),
    m.VehicleState(1, 2, (0.0, 1.0, 1.0), (0.1, 0.0, 0.0), (0.0, 0.0, 1.5), 0.2, m.Phase.FOLLOW),
    m.LineDetection(1, 5, 3, True, (160.0, 120.0), (161.0, 119.5), -3.0, 4, 320, 240, 0.4),
    m.LineDetection(2, 6, 4, False, None, None, None, 0, 320, 240, 0.3),
    m.Direction(1, 5, 3, m.Command.LEFT),
    m.VelocityCommand(1, 5, 3, 0.2, 0.0, 0.0, -0.4),
    m.FlightRequest(0, 9, m.Request.LAND, "end of line"),
    m.MonitorStats(7, {"camera": 30.0}, {"camera": 30.0}, 1.0, 0.02, 3.0, 14.0, "follow", {"cmd_vel": 2}),
]


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda msg: type(msg).__name__)
def test_round_trip(message: m.Message) -> None:
    decoded = type(message).decode(message.encode())
    assert decoded.to_wire() == message.to_wire()
    assert msgpack.unpackb(message.encode())["v"] == m.SCHEMA_VERSION


def test_image_array_round_trip() -> None:
    decoded = m.CameraImage.decode(EXAMPLES[0].encode())
    assert np.array_equal(decoded.to_array(), IMAGE)


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda msg: type(msg).__name__)
@pytest.mark.parametrize("version", [2, 0, -1, True, 1.0, "1", None, [1]])
def test_wrong_version_rejected(message: m.Message, version: object) -> None:
    wire = message.to_wire()
    wire["v"] = version  # True and 1.0 equal 1 in Python: they must still be refused
    with pytest.raises(m.MessageError, match="schema version"):
        type(message).decode(msgpack.packb(wire))


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda msg: type(msg).__name__)
def test_missing_field_rejected(message: m.Message) -> None:
    wire = message.to_wire()
    wire.pop(next(iter(type(message).CHECKS)))
    with pytest.raises(m.MessageError, match="missing"):
        type(message).decode(msgpack.packb(wire))


def test_image_size_must_match_data() -> None:
    wire = EXAMPLES[0].to_wire()
    wire["width"] = 9
    with pytest.raises(m.MessageError, match="expected 9\\*6\\*3"):
        m.CameraImage.decode(msgpack.packb(wire))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_numbers_rejected(bad: float) -> None:
    wire = EXAMPLES[1].to_wire()
    wire["position"] = [0.0, bad, 1.0]
    with pytest.raises(m.MessageError, match="not finite"):
        m.VehicleState.decode(msgpack.packb(wire))


def test_wrong_types_rejected() -> None:
    wire = EXAMPLES[5].to_wire()
    wire["vx"] = "fast"
    with pytest.raises(m.MessageError, match="expected number"):
        m.VelocityCommand.decode(msgpack.packb(wire))
    wire = EXAMPLES[4].to_wire()
    wire["command"] = "sideways"
    with pytest.raises(m.MessageError, match="unknown value"):
        m.Direction.decode(msgpack.packb(wire))
    wire = EXAMPLES[4].to_wire()
    wire["seq"] = True
    with pytest.raises(m.MessageError, match="expected int"):
        m.Direction.decode(msgpack.packb(wire))


def test_command_magnitude_limits() -> None:
    with pytest.raises(m.MessageError, match="vx"):
        m.VelocityCommand(1, 1, 1, 50.0, 0.0, 0.0, 0.0)
    with pytest.raises(m.MessageError, match="yaw_rate"):
        m.VelocityCommand(1, 1, 1, 0.0, 0.0, 0.0, 30.0)


def test_constructor_validates_too() -> None:
    with pytest.raises(m.MessageError):
        m.VehicleState(1, 2, (0.0, 1.0), (0.1, 0.0, 0.0), (0.0, 0.0, 1.5), 0.2, m.Phase.FOLLOW)  # type: ignore[arg-type]


@settings(max_examples=300, deadline=None)
@given(payload=st.binary(max_size=300), kind=st.sampled_from(m.ALL_MESSAGES))
def test_any_bytes_decode_or_raise_message_error(payload: bytes, kind: type[m.Message]) -> None:
    try:
        message = kind.decode(payload)
    except m.MessageError:
        return
    assert_valid(message, kind)


def assert_valid(message: m.Message, kind: type[m.Message]) -> None:
    """A decoded message is of the asked type and whole: it encodes and decodes back to itself."""
    assert isinstance(message, kind)
    assert kind.decode(message.encode()).to_wire() == message.to_wire()


@settings(max_examples=400, deadline=None)
@given(message=st.sampled_from(EXAMPLES), data=st.data())
def test_damaged_valid_messages_decode_or_raise_message_error(message: m.Message, data: st.DataObject) -> None:
    """Valid payloads cut short, with bytes flipped or bytes appended: a valid message or MessageError."""
    payload = bytearray(message.encode())
    how = data.draw(st.sampled_from(["truncate", "flip", "append"]))
    if how == "truncate":
        payload = payload[:data.draw(st.integers(0, len(payload) - 1))]
    elif how == "flip":
        for _ in range(data.draw(st.integers(1, 4))):
            index = data.draw(st.integers(0, len(payload) - 1))
            payload[index] ^= data.draw(st.integers(1, 255))
    else:
        payload += data.draw(st.binary(min_size=1, max_size=16))
    try:
        decoded = type(message).decode(bytes(payload))
    except m.MessageError:
        return
    assert_valid(decoded, type(message))


_wire_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=8) | st.binary(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=12,
)


@settings(max_examples=300, deadline=None)
@given(kind=st.sampled_from(m.ALL_MESSAGES), data=st.data())
def test_any_msgpack_map_decodes_or_raises_message_error(kind: type[m.Message], data: st.DataObject) -> None:
    wire = {name: data.draw(_wire_values, label=name) for name in kind.CHECKS}
    wire["v"] = m.SCHEMA_VERSION
    try:
        message = kind.decode(msgpack.packb(wire, use_bin_type=True))
    except m.MessageError:
        return
    assert_valid(message, kind)
