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
    # Schema v2: the capture pose of a frame, the floor path and a branch choice of a detection.
    m.CameraImage.from_array(4, 2_000, IMAGE, 70.0, 70.0, pose_xyz_m=(1.0, -2.0, 0.98),
                             pose_rpy_rad=(0.01, -0.2, 1.5), velocity_mps=(0.5, 0.1, 0.0),
                             mount_offset_m=(0.0, 0.0, -0.05)),
    m.LineDetection(3, 7, 5, True, (160.0, 120.0), (161.0, 119.5), -3.0, 4, 320, 240, 0.4,
                    path=((0.0, 0.01), (0.05, 0.012), (0.1, 0.02)), path_end="junction",
                    path_state=(0.01, 0.05, -0.3), odom_pose=(1.0, 2.0, 0.5), velocity_mps=(0.5, 0.0),
                    branch_choice="left", branch_point=(0.1, 0.02), branch_count=2),
]
V1_EXAMPLES = EXAMPLES[:8]


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda msg: type(msg).__name__)
def test_round_trip(message: m.Message) -> None:
    decoded = type(message).decode(message.encode())
    assert decoded.to_wire() == message.to_wire()
    assert msgpack.unpackb(message.encode())["v"] == m.SCHEMA_VERSION


def test_image_array_round_trip() -> None:
    decoded = m.CameraImage.decode(EXAMPLES[0].encode())
    assert np.array_equal(decoded.to_array(), IMAGE)


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda msg: type(msg).__name__)
@pytest.mark.parametrize("version", [3, 0, -1, True, 1.0, "1", None, [1], 2.0])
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


@pytest.mark.parametrize("message", V1_EXAMPLES, ids=lambda msg: type(msg).__name__)
def test_version_1_payloads_still_decode(message: m.Message) -> None:
    """A v1 payload (no v2 fields, "v": 1) decodes: a LineDetection without a path, a CameraImage without a pose."""
    wire = message.to_wire()
    for name in type(message).ADDED_IN_V2:
        del wire[name]
    wire["v"] = 1
    decoded = type(message).decode(msgpack.packb(wire))
    assert decoded.to_wire() == message.to_wire()  # the v2 fields come out as their defaults
    for name in type(message).ADDED_IN_V2:
        assert getattr(decoded, name) == getattr(type(message), "__dataclass_fields__")[name].default


def test_version_1_line_has_no_path_and_image_no_pose() -> None:
    line = m.LineDetection.decode(msgpack.packb({**{k: v for k, v in EXAMPLES[2].to_wire().items()
                                                     if k not in m.LineDetection.ADDED_IN_V2}, "v": 1}))
    assert line.path is None and line.path_end is None and line.branch_choice is None
    image = m.CameraImage.decode(msgpack.packb({**{k: v for k, v in EXAMPLES[0].to_wire().items()
                                                    if k not in m.CameraImage.ADDED_IN_V2}, "v": 1}))
    assert image.pose_xyz_m is None and image.pose_rpy_rad is None


@pytest.mark.parametrize("kind", [m.CameraImage, m.LineDetection])
def test_version_2_needs_its_own_fields(kind: type[m.Message]) -> None:
    message = next(e for e in EXAMPLES[8:] if isinstance(e, kind))
    for name in kind.ADDED_IN_V2:
        wire = message.to_wire()
        del wire[name]
        with pytest.raises(m.MessageError, match="missing"):
            kind.decode(msgpack.packb(wire))


def test_v2_fields_are_checked() -> None:
    wire = EXAMPLES[9].to_wire()
    for field, bad, problem in [("path", [[0.0, 1.0], [2.0]], "expected a list of 2"),
                                ("path", [[0.0, 0.0]] * (m.MAX_PATH_POINTS + 1), "at most"),
                                ("path_end", "maybe", "not one of"), ("branch_choice", "back", "not one of"),
                                ("path_state", [0.0, math.nan, 0.0], "not finite")]:
        with pytest.raises(m.MessageError, match=problem):
            m.LineDetection.decode(msgpack.packb({**wire, field: bad}))
    with pytest.raises(m.MessageError, match="both or neither"):
        m.LineDetection.decode(msgpack.packb({**wire, "path_end": None}))
    with pytest.raises(m.MessageError, match="both or neither"):
        m.CameraImage.decode(msgpack.packb({**EXAMPLES[8].to_wire(), "pose_rpy_rad": None}))


def test_a_frame_is_not_a_lockstep_one_unless_it_says_so() -> None:
    """``lockstep`` may be left out (a payload from before it, or from a real camera): it reads as False; when
    there, it is checked like any field."""
    lockstep = m.CameraImage.from_array(5, 3_000, IMAGE, 70.0, 70.0, lockstep=True)
    assert m.CameraImage.decode(lockstep.encode()).lockstep is True
    wire = lockstep.to_wire()
    del wire["lockstep"]
    assert m.CameraImage.decode(msgpack.packb(wire)).lockstep is False
    with pytest.raises(m.MessageError, match="lockstep"):
        m.CameraImage.decode(msgpack.packb({**wire, "lockstep": 1}))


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
