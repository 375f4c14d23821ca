"""The navigator's control law: the detector's direction (and line estimate) for one frame -> a velocity set-point.

Pure: no Zenoh, no clock. Time comes only from the messages' ``stamp_ns`` (simulation time), so a test can replay a
flight frame by frame.

Output velocities are in the yaw-aligned body frame of :class:`common.messages.VelocityCommand`: ``vx_mps`` forward,
``vy_mps`` left, ``yaw_rate_rps`` + = left (counter-clockwise). Altitude is always held (vz = 0).

Modes (see :class:`Mode`): FOLLOW while the line is in view; SEARCH while it is lost (hover and yaw slowly toward
the side it was last seen, land after ``search_timeout_s``); END_SEARCH once the detector reports the end of the
line (hover and search; FORWARD resumes, and ``end_search_s`` spent searching asks to land); LANDING after a land
request (hover until the simulator takes over).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from common.messages import Command, Direction, LineDetection
from services.navigator.path_tracking import TrackingParams, track
from services.navigator.settings import NavigatorSettings, Policy

NS_PER_S = 1_000_000_000
# A stamp this far behind the previous one means the simulator restarted: start a new flight.
RESTART_BACKSTEP_NS = 1 * NS_PER_S
RESUME_PATH_M = 0.3  # path policy: over the end, a path that does not end and gets this far resumes following
FLOWN_TRACK_M = 3.0  # path policy: the way just flown that is kept (odometry), to tell a way on from the way back
FLOWN_STEP_M = 0.02
WAY_BACK_M = 0.05  # a resume path whose points 0.3-0.8 m on lie this near the way just flown leads back along it


class Mode(enum.StrEnum):
    """What the controller is doing."""

    FOLLOW = "follow"  # line in view: fly forward or turn toward it
    SEARCH = "search"  # line lost: hover, yaw slowly toward where it was last seen
    END_SEARCH = "end_search"  # end of the line reported: hover and search before landing
    LANDING = "landing"  # landing requested: hover, ignore the detector


@dataclass(frozen=True)
class Output:
    """One set-point (yaw-aligned body frame) and what led to it.

    land_reason is set only on the one update that decides to land; the shell turns it into a FlightRequest.
    """

    vx_mps: float
    vy_mps: float
    yaw_rate_rps: float
    mode: Mode
    land_reason: str | None = None


def _path_reach(path: tuple[tuple[float, float], ...]) -> float:
    """How far from the vehicle (the floor frame's origin) the path gets (m)."""
    points = np.asarray(path, dtype=float)
    return float(np.max(np.linalg.norm(points, axis=1))) if len(points) else 0.0


def _distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """(N,) distance of each point to an (M, 2) polyline (M >= 2)."""
    start, vec = polyline[:-1], np.diff(polyline, axis=0)
    lengths2 = np.maximum(np.einsum("ij,ij->i", vec, vec), 1e-12)
    result = np.empty(len(points))
    for k, point in enumerate(points):
        t = np.clip(np.einsum("ij,ij->i", point - start, vec) / lengths2, 0.0, 1.0)
        result[k] = float(np.min(np.linalg.norm(start + t[:, None] * vec - point, axis=1)))
    return result


def centroid_offset(line: LineDetection) -> float | None:
    """Horizontal offset of the line's centroid from the image centre, -1 (left edge) .. +1 (right edge).

    Uses the filtered centroid, else the raw one; None when the detection holds neither.
    """
    centroid = line.filtered if line.filtered is not None else line.raw
    if centroid is None or line.width <= 0:
        return None
    half_width_px = line.width / 2.0
    return max(-1.0, min(1.0, (centroid[0] - half_width_px) / half_width_px))


class Controller:
    """Maps each frame's Direction (+ optional LineDetection) to an :class:`Output`.

    Call :meth:`update` once per Direction, in arrival order. Stamps that go backwards by less than a second are
    treated as no time passing; by more, as a new flight (:meth:`reset`).
    """

    def __init__(self, settings: NavigatorSettings) -> None:
        self.settings = settings
        self._policy = settings.policy_kind
        self._end_search_ns = round(settings.end_search_s * NS_PER_S)
        self._search_timeout_ns = round(settings.search_timeout_s * NS_PER_S)
        self._line_max_age_ns = round(settings.line_max_age_s * NS_PER_S)
        self._speed_mps = settings.effective_speed_mps
        self._tracking = TrackingParams(
            max_speed_mps=self._speed_mps, lateral_accel_mps2=settings.path_lateral_accel_mps2,
            brake_accel_mps2=settings.path_brake_accel_mps2, lateral_gain_ps=settings.path_lateral_gain_ps,
            lag_s=settings.path_lag_s, latency_s=settings.path_latency_s, yaw_gain_ps=settings.path_yaw_gain_ps,
            yaw_lookahead_m=settings.path_yaw_lookahead_m, max_yaw_rate_rps=settings.path_max_yaw_rate_rps,
            end_tolerance_m=settings.path_end_tolerance_m)
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next update starts a new flight."""
        self._last_stamp_ns: int | None = None
        self._mode = Mode.FOLLOW
        # +1: the line was last seen on the left, -1: on the right, 0: not known yet.
        self._last_side = 0
        self._lost_since_ns: int | None = None
        self._end_active = False
        # Time spent searching since the end was reported, and time spent following since then: flickering
        # FORWARD/END near the end of the line must not restart the end search forever.
        self._end_search_elapsed_ns = 0
        self._follow_after_end_ns = 0
        self._last_velocity = np.zeros(2)  # path policy: the last commanded (vx, vy), when no odometry says better
        self._end_point: tuple[float, float] | None = None  # path policy: the route's end, odometry frame
        self._flown: list[tuple[float, float]] = []  # path policy: the way just flown (odometry), oldest first

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def last_side(self) -> int:
        """+1 if the line was last seen on the left, -1 on the right, 0 if not known."""
        return self._last_side

    def update(self, direction: Direction, line: LineDetection | None = None) -> Output:
        """The set-point answering ``direction``; ``line`` is the latest line estimate, if any (any frame)."""
        now_ns = direction.stamp_ns
        if self._last_stamp_ns is not None and now_ns < self._last_stamp_ns - RESTART_BACKSTEP_NS:
            self.reset()
        dt_ns = 0 if self._last_stamp_ns is None else max(0, now_ns - self._last_stamp_ns)
        self._last_stamp_ns = max(now_ns, self._last_stamp_ns or 0)
        previous_mode = self._mode

        if previous_mode is Mode.LANDING:
            return self._emit(0.0, 0.0, 0.0, Mode.LANDING)

        fresh_line = line if line is not None and abs(now_ns - line.stamp_ns) <= self._line_max_age_ns else None
        if self._policy is Policy.PATH:
            return self._path_update(direction, fresh_line, now_ns, dt_ns)
        command = direction.command
        self._remember_side(command, fresh_line)

        if self._end_active:
            # The interval since the last update was flown in the previous mode, so it counts toward that mode.
            if previous_mode is Mode.END_SEARCH:
                self._end_search_elapsed_ns += dt_ns
            else:
                self._follow_after_end_ns += dt_ns
                if self._follow_after_end_ns >= self._end_search_ns:
                    self._end_active = False  # the line went on after all: the end report was a false alarm
        if self._end_active:
            if self._end_search_elapsed_ns >= self._end_search_ns:
                return self._land(f"end of the line: no line to follow after {self.settings.end_search_s:g} s")
            if command is Command.FORWARD:
                return self._follow(command, fresh_line)
            if command in (Command.LEFT, Command.RIGHT):
                # The line is in view but not ahead: turn toward it on the spot, still counting as searching.
                return self._turn(command, Mode.END_SEARCH)
            return self._search(Mode.END_SEARCH)

        if command is Command.END:
            self._end_active = True
            self._end_search_elapsed_ns = 0
            self._follow_after_end_ns = 0
            self._lost_since_ns = None
            return self._search(Mode.END_SEARCH)
        if command is Command.SEARCH:
            if self._lost_since_ns is None:
                self._lost_since_ns = now_ns
            if now_ns - self._lost_since_ns >= self._search_timeout_ns:
                return self._land(f"line lost for {self.settings.search_timeout_s:g} s")
            return self._search(Mode.SEARCH)
        self._lost_since_ns = None
        return self._follow(command, fresh_line)

    # -- modes -----------------------------------------------------------------------------------------------
    def _follow(self, command: Command, line: LineDetection | None) -> Output:
        settings = self.settings
        if self._policy is Policy.PROPORTIONAL and line is not None and line.found:
            offset = centroid_offset(line)
            if offset is not None:
                angle_rad = math.radians(line.angle_deg or 0.0)
                max_yaw = settings.prop_max_yaw_rate_rps
                # Line to the right (offset > 0) or leaning right (angle > 0): turn right, i.e. negative yaw rate.
                yaw_rate = -(settings.prop_offset_gain_rps * offset + settings.prop_angle_gain * angle_rad)
                yaw_rate = max(-max_yaw, min(max_yaw, yaw_rate))
                vx = self._speed_mps * (1.0 - settings.prop_slowdown * abs(yaw_rate) / max_yaw)
                vy = -settings.prop_lateral_gain_mps * offset  # slide toward the line (y is left)
                return self._emit(vx, vy, yaw_rate, Mode.FOLLOW)
        # The paper's policy, and the proportional policy's fallback when no usable line estimate came with it.
        if command is Command.FORWARD:
            return self._emit(self._speed_mps, 0.0, 0.0, Mode.FOLLOW)
        return self._turn(command, Mode.FOLLOW)

    # -- the path policy ---------------------------------------------------------------------------------------
    def _path_update(self, direction: Direction, line: LineDetection | None, now_ns: int, dt_ns: int) -> Output:
        """Track the floor path of the frame's LineDetection; over the end of the route hover, search, land."""
        if self._end_active and line is not None and line.path and line.path_end != "end" \
                and _path_reach(line.path) > RESUME_PATH_M and not self._leads_back(line):
            self._end_active = False  # the line goes on after all (a gap taken for the end): follow it again
        if not self._end_active:
            self._remember_flown(line)
        if self._end_active:
            self._end_search_elapsed_ns += dt_ns
            if self._end_search_elapsed_ns >= self._end_search_ns:
                return self._land(f"end of the line: no line to follow after {self.settings.end_search_s:g} s")
            vx, vy = self._hold_end(line)
            sign = -1.0 if self._last_side < 0 else 1.0
            return self._emit(vx, vy, sign * self.settings.search_yaw_rate_rps, Mode.END_SEARCH)
        if line is not None and line.path:
            self._lost_since_ns = None
            path = np.array(line.path, dtype=float)
            velocity = np.array(line.velocity_mps) if line.velocity_mps is not None else self._last_velocity
            result = track(path, line.path_end == "end", velocity, self._tracking)
            ahead = path[min(len(path) - 1, 6)]
            if abs(ahead[1]) > 0.05:
                self._last_side = 1 if ahead[1] > 0 else -1
            if result.at_end:
                self._end_active = True
                self._end_search_elapsed_ns = 0
                self._end_point = self._to_odometry(line, path[-1])
                return self._emit(0.0, 0.0, 0.0, Mode.END_SEARCH)
            self._last_velocity = np.array([result.vx_mps, result.vy_mps])
            return self._emit(result.vx_mps, result.vy_mps, result.yaw_rate_rps, Mode.FOLLOW)
        # No path: stop and search as the paper does; land once it has been lost for search_timeout_s.
        self._last_velocity = np.zeros(2)
        if self._lost_since_ns is None:
            self._lost_since_ns = now_ns
        if now_ns - self._lost_since_ns >= self._search_timeout_ns:
            return self._land(f"line lost for {self.settings.search_timeout_s:g} s")
        return self._search(Mode.SEARCH)

    def _remember_flown(self, line: LineDetection | None) -> None:
        """Keep the way flown (odometry positions every FLOWN_STEP_M, the last FLOWN_TRACK_M)."""
        if line is None or line.odom_pose is None:
            return
        here = (float(line.odom_pose[0]), float(line.odom_pose[1]))
        if self._flown and math.dist(self._flown[-1], here) < FLOWN_STEP_M:
            return
        self._flown.append(here)
        del self._flown[:max(0, len(self._flown) - int(FLOWN_TRACK_M / FLOWN_STEP_M))]

    def _leads_back(self, line: LineDetection) -> bool:
        """Whether the path of ``line`` runs back over the way just flown (turning on the spot over the end of the
        route, the camera sees the line it came along: that is no way on)."""
        if line.odom_pose is None or len(self._flown) < 2 or not line.path:
            return False
        path = np.asarray(line.path, dtype=float)
        along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
        # The part of the path that makes it a way on (it reaches RESUME_PATH_M from the vehicle), measured as the
        # resume test measures it: from the vehicle. A path that starts a few centimetres off the vehicle reaches
        # 0.3 m with less than 0.3 m of its own length (zigzag-s20 flew back along its last leg so).
        away = np.linalg.norm(path, axis=1)
        probe = path[(away >= 0.5 * RESUME_PATH_M) & (along <= 0.8)]
        if len(probe) == 0:
            return False
        world = np.array([self._to_odometry(line, point) for point in probe])
        return bool(np.median(_distance_to_polyline(world, np.array(self._flown))) < WAY_BACK_M)

    @staticmethod
    def _to_odometry(line: LineDetection, point: np.ndarray) -> tuple[float, float] | None:
        if line.odom_pose is None:
            return None
        x, y, yaw = line.odom_pose
        c, s = math.cos(yaw), math.sin(yaw)
        return (x + c * point[0] - s * point[1], y + s * point[0] + c * point[1])

    def _hold_end(self, line: LineDetection | None) -> tuple[float, float]:
        """(vx, vy) that keeps the vehicle over the end of the route (odometry), or zero without odometry."""
        if self._end_point is None or line is None or line.odom_pose is None:
            return 0.0, 0.0
        x, y, yaw = line.odom_pose
        dx, dy = self._end_point[0] - x, self._end_point[1] - y
        c, s = math.cos(yaw), math.sin(yaw)
        gain, limit = self.settings.path_lateral_gain_ps, 0.3
        vx, vy = gain * (c * dx + s * dy), gain * (-s * dx + c * dy)
        norm = math.hypot(vx, vy)
        return (vx * limit / norm, vy * limit / norm) if norm > limit else (vx, vy)

    def _turn(self, command: Command, mode: Mode) -> Output:
        """Turn on the spot toward the side the detector named (LEFT or RIGHT)."""
        sign = 1.0 if command is Command.LEFT else -1.0
        return self._emit(0.0, 0.0, sign * self.settings.yaw_rate_rps, mode)

    def _search(self, mode: Mode) -> Output:
        # Unknown side: yaw left, an arbitrary but fixed choice.
        sign = -1.0 if self._last_side < 0 else 1.0
        return self._emit(0.0, 0.0, sign * self.settings.search_yaw_rate_rps, mode)

    def _land(self, reason: str) -> Output:
        return self._emit(0.0, 0.0, 0.0, Mode.LANDING, land_reason=reason)

    def _emit(self, vx_mps: float, vy_mps: float, yaw_rate_rps: float, mode: Mode,
              land_reason: str | None = None) -> Output:
        self._mode = mode
        return Output(vx_mps, vy_mps, yaw_rate_rps, mode, land_reason)

    def _remember_side(self, command: Command, line: LineDetection | None) -> None:
        if command is Command.LEFT:
            self._last_side = 1
        elif command is Command.RIGHT:
            self._last_side = -1
        if line is not None and line.found:
            offset = centroid_offset(line)
            if offset is not None and abs(offset) > self.settings.side_deadband:
                self._last_side = -1 if offset > 0 else 1
