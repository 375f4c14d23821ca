"""Every payload that travels between mavline services, and its msgpack wire form.

World frame: ENU. x forward at the start pose, y left, z up; yaw counter-clockwise positive (radians).
Body frame for velocity commands: yaw-aligned (x forward along the heading, y left, z up).
Image frame: pixels, origin top-left, x to the right, y down.
Times: ``stamp_ns`` is simulation time in nanoseconds since the simulator started.

Each message is a frozen dataclass with ``encode() -> bytes`` and ``decode(bytes) -> message``. On the wire a
message is a msgpack map holding the fields below plus ``"v": SCHEMA_VERSION`` (2). ``decode`` also reads version 1,
whose messages lack the fields added in version 2 (``ADDED_IN_V2``, all optional). ``decode`` checks the version, every
field's type, that numbers are finite, that enumerations hold a known value and that an image's data length equals
``width * height * 3``; anything else raises :class:`MessageError`, the one error type a decoder raises.

The enumerations the messages carry (:class:`Phase`, :class:`Command`, :class:`Request`) are part of this schema and
re-exported here; they are defined in ``common/enums.py``, which imports no msgpack, so that a pure core that must
not depend on the wire format (the detector's ``direction.py``) can import them from there.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Self

import msgpack
import numpy as np

from common.enums import Command, Phase, Request  # re-exported: see the module docstring

SCHEMA_VERSION = 2
# Versions ``decode`` accepts. A version-1 payload lacks the fields each message lists in ``ADDED_IN_V2``; they
# decode as their defaults (None): a v1 LineDetection has no path, a v1 CameraImage no capture pose.
READABLE_VERSIONS = (1, 2)
ENCODING = "application/msgpack"  # Zenoh encoding string put on every sample

# Bounds that no valid message exceeds; they keep a hostile sender from making a consumer allocate gigabytes.
MAX_IMAGE_SIDE_PX = 4096
MAX_PATH_POINTS = 1024
BRANCH_CHOICES = ("left", "straight", "right")
PATH_ENDS = ("open", "end", "junction")


class MessageError(ValueError):
    """A payload that is not a valid message of the expected type."""


# ---------------------------------------------------------------------------------------------------------------
# Field checks. Each takes the raw decoded value and returns the typed value or raises MessageError.


def _int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise MessageError(f"{name}: expected int, got {type(value).__name__}")
    if not -(2**63) <= value < 2**64:
        raise MessageError(f"{name}: {value} out of range")
    return value


def _uint(value: Any, name: str) -> int:
    value = _int(value, name)
    if value < 0:
        raise MessageError(f"{name}: expected >= 0, got {value}")
    return value


def _float(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MessageError(f"{name}: expected number, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise MessageError(f"{name}: not finite ({value})")
    return value


def _bool(value: Any, name: str) -> bool:
    if not isinstance(value, bool):
        raise MessageError(f"{name}: expected bool, got {type(value).__name__}")
    return value


def _str(value: Any, name: str) -> str:
    if not isinstance(value, str):
        raise MessageError(f"{name}: expected str, got {type(value).__name__}")
    return value


def _bytes(value: Any, name: str) -> bytes:
    if not isinstance(value, (bytes, bytearray)):
        raise MessageError(f"{name}: expected bytes, got {type(value).__name__}")
    return bytes(value)


_PLAIN_NUMBERS = (float, int)  # exactly these types (not bool, not subclasses) pass the fast checks below


def _plain_floats(values: Any) -> tuple[float, ...] | None:
    """The values as floats if each is exactly a float or an int and all are finite, else None (then the slow
    check names what is wrong). A path's hundreds of numbers per message are checked without naming each one."""
    if not all(type(item) in _PLAIN_NUMBERS for item in values):
        return None
    floats = tuple(map(float, values))
    # A NaN or an infinity makes the sum NaN or infinite; so may an overflow of finite values: then the slow check.
    return floats if math.isfinite(sum(floats)) else None


def _vec(n: int):
    def check(value: Any, name: str) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise MessageError(f"{name}: expected a list of {n} numbers")
        fast = _plain_floats(value)
        if fast is not None:
            return fast
        return tuple(_float(item, f"{name}[{i}]") for i, item in enumerate(value))

    return check


def _points(value: Any, name: str) -> tuple[tuple[float, float], ...]:
    """A list of [x, y] points (at most MAX_PATH_POINTS)."""
    if not isinstance(value, (list, tuple)) or len(value) > MAX_PATH_POINTS:
        raise MessageError(f"{name}: expected a list of at most {MAX_PATH_POINTS} [x, y] points")
    if all(type(item) in (list, tuple) and len(item) == 2 for item in value):
        flat = _plain_floats([number for item in value for number in item])
        if flat is not None:
            return tuple(zip(flat[0::2], flat[1::2]))
    pair = _vec(2)
    return tuple(pair(item, f"{name}[{i}]") for i, item in enumerate(value))  # type: ignore[misc]


def _one_of(choices: tuple[str, ...]):
    def check(value: Any, name: str) -> str:
        if _str(value, name) not in choices:
            raise MessageError(f"{name}: {value!r} is not one of {', '.join(choices)}")
        return value

    return check


def _optional(check):
    def optional_check(value: Any, name: str) -> Any:
        return None if value is None else check(value, name)

    return optional_check


def _enum(enum_type: type[enum.StrEnum]):
    def check(value: Any, name: str) -> enum.StrEnum:
        try:
            return enum_type(_str(value, name))
        except ValueError:
            raise MessageError(f"{name}: unknown value {value!r}") from None

    return check


def _rates(value: Any, name: str) -> dict[str, float]:
    if not isinstance(value, dict):
        raise MessageError(f"{name}: expected a map")
    return {_str(k, f"{name} key"): _float(v, f"{name}[{k}]") for k, v in value.items()}


def _counts(value: Any, name: str) -> dict[str, int]:
    if not isinstance(value, dict):
        raise MessageError(f"{name}: expected a map")
    return {_str(k, f"{name} key"): _uint(v, f"{name}[{k}]") for k, v in value.items()}


def _wire(value: Any) -> Any:
    """A field value in msgpack-friendly form."""
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, tuple):
        # Plain numbers and strings are their own wire form (a path has hundreds of them per message).
        return [item if type(item) in _WIRE_AS_IS else _wire(item) for item in value]
    return value


_WIRE_AS_IS = (float, int, str, bool, type(None))


class Message:
    """Base of every message: msgpack encoding, decoding and validation driven by ``CHECKS``."""

    CHECKS: ClassVar[dict[str, Any]]
    ADDED_IN_V2: ClassVar[tuple[str, ...]] = ()  # optional fields a version-1 payload does not have
    # Fields that any payload may leave out (they decode as their defaults): added within a version, which needs no
    # bump, because every decoder ignores keys it does not know.
    OPTIONAL_ON_WIRE: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        # Validate on construction too, so a producer cannot publish what a consumer would reject.
        for name, check in self.CHECKS.items():
            object.__setattr__(self, name, check(_wire(getattr(self, name)), f"{type(self).__name__}.{name}"))
        self._validate()

    def _validate(self) -> None:
        """Checks that span several fields; override where needed."""

    def to_wire(self) -> dict[str, Any]:
        wire = {"v": SCHEMA_VERSION}
        for f in dataclasses.fields(self):
            wire[f.name] = _wire(getattr(self, f.name))
        return wire

    def encode(self) -> bytes:
        return msgpack.packb(self.to_wire(), use_bin_type=True)

    @classmethod
    def from_wire(cls, wire: Any) -> Self:
        if not isinstance(wire, dict):
            raise MessageError(f"{cls.__name__}: expected a map, got {type(wire).__name__}")
        version = wire.get("v")
        # Exactly the integer: True and 1.0 compare equal to 1 in Python but are not version 1 on the wire.
        if type(version) is not int or version not in READABLE_VERSIONS:
            raise MessageError(f"{cls.__name__}: schema version {version!r}, expected one of "
                               f"{', '.join(map(str, READABLE_VERSIONS))}")
        names = [name for name in cls.CHECKS if version >= 2 or name not in cls.ADDED_IN_V2]
        missing = [name for name in names if name not in wire and name not in cls.OPTIONAL_ON_WIRE]
        if missing:
            raise MessageError(f"{cls.__name__}: missing field(s) {', '.join(missing)}")
        try:
            return cls(**{name: wire[name] for name in names if name in wire})
        except MessageError:
            raise
        except (TypeError, ValueError, OverflowError) as exc:
            raise MessageError(f"{cls.__name__}: {exc}") from None

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        try:
            wire = msgpack.unpackb(payload, raw=False, strict_map_key=False)
        except Exception as exc:  # msgpack raises several unrelated types for bad input
            raise MessageError(f"{cls.__name__}: not msgpack ({type(exc).__name__})") from None
        return cls.from_wire(wire)


@dataclass(frozen=True, eq=False)
class CameraImage(Message):
    """One onboard camera frame.

    seq: frame number from 0; stamp_ns: sim time of capture; width, height: pixels; encoding: always ``bgr8``;
    data: row-major height x width x 3 bytes, BGR; hfov_deg: horizontal field of view (degrees);
    pitch_deg: camera mount pitch below the horizontal (degrees, 90 = straight down).

    Capture pose (schema v2, each None when unknown, e.g. a real camera without an autopilot link): the vehicle's
    odometry at the moment of exposure, as an autopilot gives it. pose_xyz_m: body centre [x, y, z] in the world
    (odometry) frame, z = height above the floor; pose_rpy_rad: [roll, pitch, yaw] (R = Rz(yaw) Ry(pitch) Rx(roll));
    both or neither. velocity_mps: [vx, vy, vz] in the world frame. mount_offset_m: the camera's position in the
    body frame [x forward, y left, z up] (camera_sim: [0, 0, -camera_drop_m]).

    lockstep (optional on the wire, default False): the sender waits for this frame's answer, and sends the next
    frame before that answer (camera_sim's lockstep clock): a consumer answers every such frame, in order, and never
    skips one for a newer frame, or the simulation stands still for its lockstep timeout.
    """

    seq: int
    stamp_ns: int
    width: int
    height: int
    encoding: str
    data: bytes
    hfov_deg: float
    pitch_deg: float
    pose_xyz_m: tuple[float, float, float] | None = None
    pose_rpy_rad: tuple[float, float, float] | None = None
    velocity_mps: tuple[float, float, float] | None = None
    mount_offset_m: tuple[float, float, float] | None = None
    lockstep: bool = False

    CHECKS: ClassVar[dict[str, Any]] = {
        "seq": _uint,
        "stamp_ns": _uint,
        "width": _uint,
        "height": _uint,
        "encoding": _str,
        "data": _bytes,
        "hfov_deg": _float,
        "pitch_deg": _float,
        "pose_xyz_m": _optional(_vec(3)),
        "pose_rpy_rad": _optional(_vec(3)),
        "velocity_mps": _optional(_vec(3)),
        "mount_offset_m": _optional(_vec(3)),
        "lockstep": _bool,
    }
    ADDED_IN_V2: ClassVar[tuple[str, ...]] = ("pose_xyz_m", "pose_rpy_rad", "velocity_mps", "mount_offset_m")
    OPTIONAL_ON_WIRE: ClassVar[tuple[str, ...]] = ("lockstep",)

    def _validate(self) -> None:
        if (self.pose_xyz_m is None) != (self.pose_rpy_rad is None):
            raise MessageError("CameraImage: pose_xyz_m and pose_rpy_rad come together (both or neither)")
        if self.encoding != "bgr8":
            raise MessageError(f"CameraImage.encoding: {self.encoding!r}, only 'bgr8' is supported")
        if not (0 < self.width <= MAX_IMAGE_SIDE_PX and 0 < self.height <= MAX_IMAGE_SIDE_PX):
            raise MessageError(f"CameraImage: size {self.width}x{self.height} outside 1..{MAX_IMAGE_SIDE_PX}")
        if len(self.data) != self.width * self.height * 3:
            raise MessageError(
                f"CameraImage.data: {len(self.data)} bytes, expected {self.width}*{self.height}*3 = "
                f"{self.width * self.height * 3}"
            )
        if not 0.0 < self.hfov_deg < 180.0:
            raise MessageError(f"CameraImage.hfov_deg: {self.hfov_deg} outside (0, 180)")

    @classmethod
    def from_array(cls, seq: int, stamp_ns: int, image_bgr: np.ndarray, hfov_deg: float, pitch_deg: float, *,
                   pose_xyz_m: tuple[float, float, float] | None = None,
                   pose_rpy_rad: tuple[float, float, float] | None = None,
                   velocity_mps: tuple[float, float, float] | None = None,
                   mount_offset_m: tuple[float, float, float] | None = None, lockstep: bool = False) -> Self:
        """Wrap an (H, W, 3) uint8 BGR array (with the capture pose, when known)."""
        height, width = image_bgr.shape[:2]
        return cls(seq, stamp_ns, width, height, "bgr8", np.ascontiguousarray(image_bgr, np.uint8).tobytes(),
                   hfov_deg, pitch_deg, pose_xyz_m, pose_rpy_rad, velocity_mps, mount_offset_m, lockstep)

    def to_array(self) -> np.ndarray:
        """The frame as a read-only (H, W, 3) uint8 BGR array (no copy)."""
        return np.frombuffer(self.data, np.uint8).reshape(self.height, self.width, 3)


@dataclass(frozen=True)
class VehicleState(Message):
    """Ground-truth state of the vehicle from the simulator (world frame, ENU).

    position: [x, y, z] m; velocity: [vx, vy, vz] m/s; rpy: [roll, pitch, yaw] rad; yaw_rate: rad/s (+ = left).
    """

    seq: int
    stamp_ns: int
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    rpy: tuple[float, float, float]
    yaw_rate: float
    phase: Phase

    CHECKS: ClassVar[dict[str, Any]] = {
        "seq": _uint,
        "stamp_ns": _uint,
        "position": _vec(3),
        "velocity": _vec(3),
        "rpy": _vec(3),
        "yaw_rate": _float,
        "phase": _enum(Phase),
    }


@dataclass(frozen=True)
class LineDetection(Message):
    """What the detector saw in one frame: the paper's centroid (image frame, pixels) and the path on the floor.

    frame_seq/stamp_ns: those of the camera frame; found: a line was seen or is still being predicted;
    raw: centroid [cx, cy] of this frame's Hough segments, or None; filtered: Kalman estimate [cx, cy], or None when
    lost; angle_deg: direction of the line from the image's vertical axis, + = leaning right at the top, or None;
    segments: number of Hough segments; width/height: image size; proc_ms: processing time of this frame.

    The floor path (schema v2; None when there is none, and in every v1 message), all in metres in the yaw-aligned
    body frame at capture (origin on the floor under the body centre, x forward along the heading, y left):
    path: ordered [x, y] points of the line to follow, from the point nearest under the vehicle forward, about
    0.05 m apart (what this frame saw, joined to what earlier frames saw where it is out of view); path_end: why the
    path stops: ``open`` (it runs out of what is known: out of view), ``end`` (the paint ends: the end of the
    route), ``junction`` (a branching point not decided yet); path_state: Kalman estimate [offset_m, heading_rad,
    curvature_1pm] of the path at the vehicle (lateral offset, + = path to the left; its direction from the
    heading, + = turning left; curvature, + = bending left); odom_pose: odometry [x, y, yaw] (world m, rad) at
    capture, from the frame's capture pose; velocity_mps: the vehicle's [vx, vy] at capture in this body frame;
    branch_choice: the choice made on this frame at a new branching point (left, straight or right), else None;
    branch_point: where that branching point is [x, y]; branch_count: branching points met so far.
    """

    seq: int
    frame_seq: int
    stamp_ns: int
    found: bool
    raw: tuple[float, float] | None
    filtered: tuple[float, float] | None
    angle_deg: float | None
    segments: int
    width: int
    height: int
    proc_ms: float
    path: tuple[tuple[float, float], ...] | None = None
    path_end: str | None = None
    path_state: tuple[float, float, float] | None = None
    odom_pose: tuple[float, float, float] | None = None
    velocity_mps: tuple[float, float] | None = None
    branch_choice: str | None = None
    branch_point: tuple[float, float] | None = None
    branch_count: int = 0

    CHECKS: ClassVar[dict[str, Any]] = {
        "seq": _uint,
        "frame_seq": _uint,
        "stamp_ns": _uint,
        "found": _bool,
        "raw": _optional(_vec(2)),
        "filtered": _optional(_vec(2)),
        "angle_deg": _optional(_float),
        "segments": _uint,
        "width": _uint,
        "height": _uint,
        "proc_ms": _float,
        "path": _optional(_points),
        "path_end": _optional(_one_of(PATH_ENDS)),
        "path_state": _optional(_vec(3)),
        "odom_pose": _optional(_vec(3)),
        "velocity_mps": _optional(_vec(2)),
        "branch_choice": _optional(_one_of(BRANCH_CHOICES)),
        "branch_point": _optional(_vec(2)),
        "branch_count": _uint,
    }
    ADDED_IN_V2: ClassVar[tuple[str, ...]] = ("path", "path_end", "path_state", "odom_pose", "velocity_mps",
                                              "branch_choice", "branch_point", "branch_count")

    def _validate(self) -> None:
        if (self.path is None) != (self.path_end is None):
            raise MessageError("LineDetection: path and path_end come together (both or neither)")
        if (self.branch_choice is None) != (self.branch_point is None):
            raise MessageError("LineDetection: branch_choice and branch_point come together (both or neither)")


@dataclass(frozen=True)
class Direction(Message):
    """The detector's decision for one frame."""

    seq: int
    frame_seq: int
    stamp_ns: int
    command: Command

    CHECKS: ClassVar[dict[str, Any]] = {
        "seq": _uint,
        "frame_seq": _uint,
        "stamp_ns": _uint,
        "command": _enum(Command),
    }


@dataclass(frozen=True)
class VelocityCommand(Message):
    """Velocity set-point for the vehicle, like PX4 offboard velocity mode.

    vx, vy, vz: m/s in the yaw-aligned body frame (x forward, y left, z up); vz = 0 holds the target altitude;
    yaw_rate: rad/s, + = left (counter-clockwise). frame_seq: the camera frame this command answers.
    """

    seq: int
    frame_seq: int
    stamp_ns: int
    vx: float
    vy: float
    vz: float
    yaw_rate: float

    CHECKS: ClassVar[dict[str, Any]] = {
        "seq": _uint,
        "frame_seq": _uint,
        "stamp_ns": _uint,
        "vx": _float,
        "vy": _float,
        "vz": _float,
        "yaw_rate": _float,
    }

    # Magnitudes no sane command exceeds; the simulator clamps to the vehicle's own (smaller) limits as well.
    MAX_SPEED_MPS: ClassVar[float] = 5.0
    MAX_YAW_RATE_RPS: ClassVar[float] = 3.0

    def _validate(self) -> None:
        for name in ("vx", "vy", "vz"):
            if abs(getattr(self, name)) > self.MAX_SPEED_MPS:
                raise MessageError(f"VelocityCommand.{name}: |{getattr(self, name)}| > {self.MAX_SPEED_MPS} m/s")
        if abs(self.yaw_rate) > self.MAX_YAW_RATE_RPS:
            raise MessageError(f"VelocityCommand.yaw_rate: |{self.yaw_rate}| > {self.MAX_YAW_RATE_RPS} rad/s")


@dataclass(frozen=True)
class FlightRequest(Message):
    """A request to the simulator's flight manager (e.g. land), with a human-readable reason."""

    seq: int
    stamp_ns: int
    request: Request
    reason: str

    CHECKS: ClassVar[dict[str, Any]] = {
        "seq": _uint,
        "stamp_ns": _uint,
        "request": _enum(Request),
        "reason": _str,
    }


@dataclass(frozen=True)
class MonitorStats(Message):
    """The monitor's 1 Hz summary.

    rates_hz: topic name -> messages per second of wall time over the sliding window; sim_rates_hz: the same per
    second of sim time; altitude_m: height above the floor; xte_m: cross-track error to the route (m, None before the
    first state); progress_m: distance flown along the route; progress_pct: of the whole run (laps included);
    invalid: topic name -> messages dropped by the monitor as invalid so far.
    """

    stamp_ns: int
    rates_hz: dict[str, float]
    sim_rates_hz: dict[str, float]
    altitude_m: float | None
    xte_m: float | None
    progress_m: float
    progress_pct: float
    phase: str
    invalid: dict[str, int] = field(default_factory=dict)

    CHECKS: ClassVar[dict[str, Any]] = {
        "stamp_ns": _uint,
        "rates_hz": _rates,
        "sim_rates_hz": _rates,
        "altitude_m": _optional(_float),
        "xte_m": _optional(_float),
        "progress_m": _float,
        "progress_pct": _float,
        "phase": _str,
        "invalid": _counts,
    }


ALL_MESSAGES: tuple[type[Message], ...] = (
    CameraImage,
    VehicleState,
    LineDetection,
    Direction,
    VelocityCommand,
    FlightRequest,
    MonitorStats,
)
