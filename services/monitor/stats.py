"""The monitor's pure core: run-end logic, per-frame joining of detection/direction/command, and metrics.

No Zenoh, no files, no clock: every time is passed in (wall times as ``int`` nanoseconds of the monitor's monotonic
clock, sim times as the messages' ``stamp_ns``).
"""

from __future__ import annotations

import array
import collections
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.messages import Direction, LineDetection, Phase, VelocityCommand
from services.monitor.rates import NS_PER_S

AIRBORNE_PHASES = frozenset({Phase.TAKEOFF, Phase.FOLLOW, Phase.HOVER, Phase.LANDING})
TERMINAL_PHASES = frozenset({Phase.LANDED, Phase.CRASHED})


# ---------------------------------------------------------------------------------------------------------------
# Summaries


@dataclass(frozen=True)
class Summary:
    """Statistics of one series; every field is None when the series is empty."""

    count: int
    mean: float | None = None
    rms: float | None = None
    p95: float | None = None
    p99: float | None = None
    median: float | None = None
    min: float | None = None
    max: float | None = None


class FloatSeries:
    """A growing series of floats stored as packed doubles: 8 bytes a value, where a list of Python floats takes 32.

    The monitor keeps a few values per camera frame for the end-of-run percentiles; over a long flight (108,000
    frames an hour) the list form was most of its memory growth.
    """

    def __init__(self) -> None:
        self._values = array.array("d")

    def append(self, value: float) -> None:
        self._values.append(value)

    def __len__(self) -> int:
        return len(self._values)

    def to_numpy(self) -> np.ndarray:
        """The values as a float64 array (a copy: the series may keep growing)."""
        return np.array(self._values, dtype=float)


def summarize(values: Sequence[float] | np.ndarray | FloatSeries) -> Summary:
    """Mean, RMS, median, 95th and 99th percentile (linear interpolation), min and max of ``values``."""
    data = values.to_numpy() if isinstance(values, FloatSeries) else np.asarray(values, dtype=float)
    if data.size == 0:
        return Summary(0)
    return Summary(
        count=int(data.size),
        mean=float(np.mean(data)),
        rms=float(math.sqrt(np.mean(np.square(data)))),
        p95=float(np.percentile(data, 95)),
        p99=float(np.percentile(data, 99)),
        median=float(np.median(data)),
        min=float(np.min(data)),
        max=float(np.max(data)),
    )


# ---------------------------------------------------------------------------------------------------------------
# End of the run


class EndReason:
    """Why a run ended (the ``end_reason`` of metrics.json)."""

    LANDED = "landed"  # the simulator reported LANDED
    CRASHED = "crashed"  # the simulator reported CRASHED
    NO_LANDING = "no landing"  # the monitor asked to land and nothing landed within land_grace_s
    STOPPED = "stopped"  # the monitor was stopped (SIGTERM, Ctrl-C) before the flight ended


class RunEnd:
    """Decides when to ask for a landing and when the run is over.

    A closed route asks to land once progress reaches ``laps`` times its length ("laps done"); ``timeout_s`` of wall
    time asks to land whatever the progress ("timeout"). The run ends at the first LANDED or CRASHED state that
    follows an airborne one (a LANDED state left over from an earlier flight does not end a run that has not started),
    or ``land_grace_s`` after the monitor's own land request if nothing landed.

    Completed means: the flight ended LANDED, and progress reached ``laps`` x length on a closed route, or
    length - ``end_tolerance_m`` on an open one.
    """

    def __init__(self, route_length_m: float, closed: bool, laps: int = 1, end_tolerance_m: float = 0.5,
                 timeout_s: float | None = None, land_grace_s: float = 30.0) -> None:
        self.closed = closed
        self.laps = laps if closed else 1
        self.target_m = route_length_m * self.laps
        self.done_m = self.target_m if closed else max(0.0, route_length_m - end_tolerance_m)
        self.timeout_s = timeout_s
        self.land_grace_s = land_grace_s
        self.progress_max_m = 0.0
        self.airborne_seen = False
        self.crashed = False
        self.end_reason: str | None = None
        self.land_request_reason: str | None = None
        self._land_requested_wall_s: float | None = None

    @property
    def ended(self) -> bool:
        return self.end_reason is not None

    @property
    def reached_end(self) -> bool:
        return self.progress_max_m >= self.done_m

    @property
    def completed(self) -> bool:
        return self.end_reason == EndReason.LANDED and self.reached_end

    @property
    def completion_pct(self) -> float:
        return progress_pct(self.progress_max_m, self.target_m)

    def on_state(self, phase: Phase, progress_m: float, wall_s: float) -> str | None:
        """Feed one state; returns a land-request reason the one time one is due."""
        if self.ended:
            return None
        self.progress_max_m = max(self.progress_max_m, float(progress_m))
        if phase in AIRBORNE_PHASES:
            self.airborne_seen = True
        elif phase in TERMINAL_PHASES and self.airborne_seen:
            self.crashed = phase is Phase.CRASHED
            self.end_reason = EndReason.CRASHED if self.crashed else EndReason.LANDED
            return None
        if self.closed and self.progress_max_m >= self.target_m and phase in AIRBORNE_PHASES:
            return self._request("laps done", wall_s)
        return None

    def on_clock(self, wall_s: float) -> str | None:
        """Feed the wall time since the monitor started; returns "timeout" the one time the timeout asks to land."""
        if self.ended:
            return None
        if self._land_requested_wall_s is not None and wall_s - self._land_requested_wall_s >= self.land_grace_s:
            self.end_reason = EndReason.NO_LANDING
            return None
        if self.timeout_s is not None and wall_s >= self.timeout_s:
            return self._request("timeout", wall_s)
        return None

    def stop(self) -> None:
        """The monitor is stopping: a run that has not ended ends as STOPPED (not completed)."""
        if not self.ended:
            self.end_reason = EndReason.STOPPED

    def _request(self, reason: str, wall_s: float) -> str | None:
        if self.land_request_reason is not None:
            return None
        self.land_request_reason = reason
        self._land_requested_wall_s = wall_s
        return reason


# ---------------------------------------------------------------------------------------------------------------
# Joining what each service said about one camera frame


@dataclass
class FrameRecord:
    """What the monitor saw for one camera frame: its arrival, the detection, the direction and the first command.

    Wall times are the monitor's arrival times (ns); None where that message never came.
    """

    frame_seq: int
    created_wall_ns: int
    camera_wall_ns: int | None = None
    line: LineDetection | None = None
    line_wall_ns: int | None = None
    direction: Direction | None = None
    cmd: VelocityCommand | None = None
    cmd_wall_ns: int | None = None
    # The first command came after a newer camera frame had arrived than the clock's frames in flight allow: any
    # newer one in realtime, one two newer in lockstep (which sends N+1 before N is answered).
    cmd_late: bool = False
    lockstep: bool = False  # the frame said so (CameraImage.lockstep)
    cut_off: bool = False  # still waiting for answers when the run ended: what is missing was not necessarily lost

    @property
    def complete(self) -> bool:
        return None not in (self.camera_wall_ns, self.line, self.direction, self.cmd)

    @property
    def cmd_latency_ms(self) -> float | None:
        """Wall ms from the frame's arrival to its first cmd_vel's arrival (both at the monitor)."""
        if self.camera_wall_ns is None or self.cmd_wall_ns is None:
            return None
        return (self.cmd_wall_ns - self.camera_wall_ns) / 1e6

    @property
    def line_latency_ms(self) -> float | None:
        """Wall ms from the frame's arrival to its LineDetection's arrival (both at the monitor)."""
        if self.camera_wall_ns is None or self.line_wall_ns is None:
            return None
        return (self.line_wall_ns - self.camera_wall_ns) / 1e6


class FrameLog:
    """Joins camera frames, detections, directions and commands by frame_seq, and hands back finished records.

    A record is finished when all four have arrived, or ``max_age_s`` of wall time after its first message (the
    detector skips frames it had no time for; the navigator repeats commands). Records come out in frame order.
    Later messages about a finished frame (the navigator's repetitions of its last command) are ignored.
    """

    def __init__(self, max_age_s: float = 1.0, max_pending: int = 1000) -> None:
        self.max_age_ns = round(max_age_s * NS_PER_S)
        self.max_pending = max_pending
        self._pending: dict[int, FrameRecord] = {}
        self._finished: collections.deque[int] = collections.deque(maxlen=4096)
        self._finished_set: set[int] = set()
        self.newest_frame_seq: int | None = None

    def _record(self, frame_seq: int, wall_ns: int) -> FrameRecord | None:
        if frame_seq in self._finished_set:
            return None
        record = self._pending.get(frame_seq)
        if record is None:
            record = self._pending[frame_seq] = FrameRecord(frame_seq, wall_ns)
        return record

    def add_frame(self, frame_seq: int, wall_ns: int, lockstep: bool = False) -> None:
        record = self._record(frame_seq, wall_ns)
        if record is not None and record.camera_wall_ns is None:
            record.camera_wall_ns, record.lockstep = wall_ns, lockstep
        self.newest_frame_seq = frame_seq if self.newest_frame_seq is None else max(self.newest_frame_seq, frame_seq)

    def add_line(self, line: LineDetection, wall_ns: int) -> None:
        record = self._record(line.frame_seq, wall_ns)
        if record is not None and record.line is None:
            record.line, record.line_wall_ns = line, wall_ns

    def add_direction(self, direction: Direction, wall_ns: int) -> None:
        record = self._record(direction.frame_seq, wall_ns)
        if record is not None and record.direction is None:
            record.direction = direction

    def add_cmd(self, cmd: VelocityCommand, wall_ns: int) -> None:
        record = self._record(cmd.frame_seq, wall_ns)
        if record is not None and record.cmd is None:
            record.cmd, record.cmd_wall_ns = cmd, wall_ns
            in_flight = 2 if record.lockstep else 1
            record.cmd_late = self.newest_frame_seq is not None and self.newest_frame_seq >= cmd.frame_seq + in_flight

    def pop_finished(self, now_wall_ns: int) -> list[FrameRecord]:
        """Records finished by ``now_wall_ns``, oldest frame first (a younger one waits behind an unfinished one)."""
        out = []
        while self._pending:
            frame_seq = min(self._pending)
            record = self._pending[frame_seq]
            too_many = len(self._pending) > self.max_pending
            if not (record.complete or now_wall_ns - record.created_wall_ns >= self.max_age_ns or too_many):
                break
            out.append(self._finish(frame_seq))
        return out

    def pop_all(self, now_wall_ns: int) -> list[FrameRecord]:
        """Every pending record, finished or not, in frame order (at the end of the run).

        Incomplete records younger than ``max_age_s`` are marked ``cut_off``.
        """
        records = [self._finish(frame_seq) for frame_seq in sorted(self._pending)]
        for record in records:
            record.cut_off = not record.complete and now_wall_ns - record.created_wall_ns < self.max_age_ns
        return records

    def _finish(self, frame_seq: int) -> FrameRecord:
        if len(self._finished) == self._finished.maxlen:
            self._finished_set.discard(self._finished[0])
        self._finished.append(frame_seq)
        self._finished_set.add(frame_seq)
        return self._pending.pop(frame_seq)


# ---------------------------------------------------------------------------------------------------------------
# Metrics of a flight


@dataclass
class FlightStats:
    """Accumulates everything metrics.json reports about one flight.

    Cross-track error and altitude count only states in the FOLLOW phase; camera rates only the 1 s samples taken
    while the phase was FOLLOW; lost-line events only found -> not-found transitions while following.
    """

    target_altitude_m: float = 1.0
    states: int = 0
    first_stamp_ns: int | None = None
    first_follow_ns: int | None = None
    last_stamp_ns: int | None = None
    end_stamp_ns: int | None = None
    first_state_wall_ns: int | None = None
    end_wall_ns: int | None = None
    xte_follow_m: FloatSeries = field(default_factory=FloatSeries)
    alt_follow_m: FloatSeries = field(default_factory=FloatSeries)
    lost_line_events: int = 0
    camera_frames: int = 0
    camera_frames_missed: int = 0
    frames_without_line: int = 0
    frames_without_cmd: int = 0
    cmd_late_frames: int = 0
    cmd_latency_ms: FloatSeries = field(default_factory=FloatSeries)
    line_latency_ms: FloatSeries = field(default_factory=FloatSeries)
    rate_samples_hz: dict[str, list[float]] = field(default_factory=lambda: collections.defaultdict(list))
    sim_rate_samples_hz: dict[str, list[float]] = field(default_factory=lambda: collections.defaultdict(list))
    last_xy_m: tuple[float, float] | None = None  # the newest state's horizontal position (world frame)
    end_xy_m: tuple[float, float] | None = None  # where the flight ended: landed, crashed, or the last state
    _last_found: bool | None = field(default=None, init=False, repr=False)
    _last_camera_seq: int | None = field(default=None, init=False, repr=False)

    def add_state(self, stamp_ns: int, phase: Phase, altitude_m: float, xte_m: float, wall_ns: int,
                  xy_m: tuple[float, float] | None = None) -> None:
        self.states += 1
        if xy_m is not None:
            self.last_xy_m = (float(xy_m[0]), float(xy_m[1]))
        if self.first_stamp_ns is None:
            self.first_stamp_ns, self.first_state_wall_ns = stamp_ns, wall_ns
        self.last_stamp_ns = stamp_ns
        if phase is Phase.FOLLOW:
            if self.first_follow_ns is None:
                self.first_follow_ns = stamp_ns
            self.xte_follow_m.append(xte_m)
            self.alt_follow_m.append(altitude_m)

    def end(self, stamp_ns: int | None, wall_ns: int) -> None:
        """The flight ended at sim time ``stamp_ns`` (None: no state yet) and wall time ``wall_ns``."""
        self.end_stamp_ns = stamp_ns
        self.end_wall_ns = wall_ns
        self.end_xy_m = self.last_xy_m

    def add_camera_frame(self, seq: int) -> None:
        self.camera_frames += 1
        if self._last_camera_seq is not None and seq > self._last_camera_seq + 1:
            self.camera_frames_missed += seq - self._last_camera_seq - 1
        self._last_camera_seq = seq if self._last_camera_seq is None else max(seq, self._last_camera_seq)

    def add_line(self, found: bool, following: bool) -> None:
        if following and self._last_found and not found:
            self.lost_line_events += 1
        self._last_found = found

    def add_rate_sample(self, following: bool, rates_hz: dict[str, float], sim_rates_hz: dict[str, float]) -> None:
        if not following:
            return
        for name, value in rates_hz.items():
            self.rate_samples_hz[name].append(value)
        for name, value in sim_rates_hz.items():
            self.sim_rate_samples_hz[name].append(value)

    def add_frame_record(self, record: FrameRecord) -> None:
        if record.camera_wall_ns is None or record.cut_off:
            # The monitor missed the frame itself, or the run ended before the answers could arrive: nothing to
            # say about the loop's answer to it.
            return
        if record.line is None:
            self.frames_without_line += 1
        if record.cmd is None:
            self.frames_without_cmd += 1
        if record.cmd_late:
            self.cmd_late_frames += 1
        if record.cmd_latency_ms is not None:
            self.cmd_latency_ms.append(record.cmd_latency_ms)
        if record.line_latency_ms is not None:
            self.line_latency_ms.append(record.line_latency_ms)

    def metrics(self) -> dict[str, Any]:
        """The measured part of metrics.json (see docs/monitor.md for each key's definition)."""
        end_ns = self.end_stamp_ns if self.end_stamp_ns is not None else self.last_stamp_ns
        xte = summarize(self.xte_follow_m)
        alt = summarize(self.alt_follow_m)
        alt_err = summarize(self.alt_follow_m.to_numpy() - self.target_altitude_m)
        camera = summarize(self.rate_samples_hz.get("camera", []))
        camera_sim = summarize(self.sim_rate_samples_hz.get("camera", []))
        cmd_latency = summarize(self.cmd_latency_ms)
        line_latency = summarize(self.line_latency_ms)
        sim_time_s = _seconds(self.first_stamp_ns, end_ns)
        wall_time_s = _seconds(self.first_state_wall_ns, self.end_wall_ns)
        return {
            "end_xy_m": list(self.end_xy_m) if self.end_xy_m is not None else None,
            "flight_time_s": _seconds(self.first_follow_ns, end_ns),
            "sim_time_s": sim_time_s,
            "wall_time_s": wall_time_s,
            "realtime_factor": sim_time_s / wall_time_s if sim_time_s is not None and wall_time_s else None,
            "states": self.states,
            "follow_states": xte.count,
            "xte_rms_m": xte.rms,
            "xte_p95_m": xte.p95,
            "xte_max_m": xte.max,
            "xte_mean_m": xte.mean,
            "alt_mean_m": alt.mean,
            "alt_min_m": alt.min,
            "alt_max_m": alt.max,
            "alt_err_rms_m": alt_err.rms,
            "camera_fps_mean": camera.mean,
            "camera_fps_min": camera.min,
            "camera_fps_max": camera.max,
            "camera_sim_fps_mean": camera_sim.mean,
            "camera_sim_fps_min": camera_sim.min,
            "camera_sim_fps_max": camera_sim.max,
            "rates_mean_hz": {name: float(np.mean(v)) for name, v in self.rate_samples_hz.items() if v},
            "sim_rates_mean_hz": {name: float(np.mean(v)) for name, v in self.sim_rate_samples_hz.items() if v},
            "lost_line_events": self.lost_line_events,
            "camera_frames": self.camera_frames,
            "camera_frames_missed": self.camera_frames_missed,
            "frames_without_line": self.frames_without_line,
            "frames_without_cmd": self.frames_without_cmd,
            "cmd_late_frames": self.cmd_late_frames,
            "latency_frame_to_cmd_ms_median": cmd_latency.median,
            "latency_frame_to_cmd_ms_p99": cmd_latency.p99,
            "latency_frame_to_line_ms_median": line_latency.median,
            "latency_frame_to_line_ms_p99": line_latency.p99,
        }


def _seconds(start_ns: int | None, end_ns: int | None) -> float | None:
    if start_ns is None or end_ns is None:
        return None
    return (end_ns - start_ns) / NS_PER_S


def end_point_error_m(route_end_xy_m: Sequence[float], closed: bool,
                      end_xy_m: Sequence[float] | None) -> float | None:
    """Horizontal distance (m) from where the flight ended to the end of an open route; None for a closed route
    (it has no end) or a flight with no position."""
    if closed or end_xy_m is None:
        return None
    return float(math.hypot(end_xy_m[0] - route_end_xy_m[0], end_xy_m[1] - route_end_xy_m[1]))


def progress_pct(progress_m: float, target_m: float) -> float:
    """Progress as a percentage of the run's target distance, 0..100."""
    return max(0.0, min(100.0, 100.0 * progress_m / target_m)) if target_m > 0 else 0.0



# ---------------------------------------------------------------------------------------------------------------
# A fleet: several vehicles followed by one monitor

FLEET_FORMAT = "mavline-fleet-metrics/1"


def fleet_metrics(world: str, per_vehicle: dict[str, dict[str, Any]], monitor_wall_time_s: float) -> dict[str, Any]:
    """The fleet's metrics.json: every vehicle's own metrics (the single-vehicle format) and the totals.

    Rates add up across vehicles (each vehicle's mean over its own FOLLOW samples); ``completed`` needs every vehicle
    completed, ``crashed`` any vehicle crashed.
    """
    def total(key: str) -> float | None:
        values = [m.get(key) for m in per_vehicle.values()]
        return None if any(v is None for v in values) or not values else float(sum(values))

    def rate_total(topic: str) -> float | None:
        values = [m.get("rates_mean_hz", {}).get(topic) for m in per_vehicle.values()]
        return None if any(v is None for v in values) or not values else float(sum(values))

    factors = [m.get("realtime_factor") for m in per_vehicle.values()]
    return {
        "format": FLEET_FORMAT,
        "world": world,
        "vehicle_ids": list(per_vehicle),
        "vehicle_count": len(per_vehicle),
        "completed": bool(per_vehicle) and all(m.get("completed") for m in per_vehicle.values()),
        "completed_count": sum(1 for m in per_vehicle.values() if m.get("completed")),
        "crashed": any(m.get("crashed") for m in per_vehicle.values()),
        "monitor_wall_time_s": monitor_wall_time_s,
        "totals": {
            "camera_frames": total("camera_frames"),
            "camera_fps_mean": total("camera_fps_mean"),
            "line_hz_mean": rate_total("line"),
            "cmd_vel_hz_mean": rate_total("cmd_vel"),
            "realtime_factor_min": min((f for f in factors if f is not None), default=None),
        },
        "vehicles": per_vehicle,
    }


# ---------------------------------------------------------------------------------------------------------------
# A dry run: real footage from the camera service, the detector and navigator answering it, no vehicle


class DryRunEnd(RunEnd):
    """When a dry run ends: the camera service went away (the end of its file or folder, or it stopped),
    ``timeout_s`` of wall time passed since the first frame (a live source: the services' start-up does not count),
    or the monitor was stopped. There is no vehicle to ask to land, no route and no state. Completed: it ended with
    the camera or the timeout, after frames came."""

    CAMERA_STOPPED = "camera stopped"
    TIMEOUT = "timeout"

    def __init__(self, timeout_s: float | None = None) -> None:
        super().__init__(route_length_m=0.0, closed=False, timeout_s=timeout_s)
        self.first_frame_wall_s: float | None = None

    @property
    def frames_seen(self) -> bool:
        return self.first_frame_wall_s is not None

    def on_frame(self, wall_s: float) -> None:
        """A camera frame came at ``wall_s`` (the monitor's clock)."""
        if self.first_frame_wall_s is None:
            self.first_frame_wall_s = wall_s

    def on_state(self, phase: Phase, progress_m: float, wall_s: float) -> str | None:
        return None  # nothing publishes a state in a dry run; one that comes anyway does not end it

    def on_clock(self, wall_s: float) -> str | None:
        first = self.first_frame_wall_s
        if not self.ended and self.timeout_s is not None and first is not None and wall_s - first >= self.timeout_s:
            self.end_reason = self.TIMEOUT
        return None

    def on_camera_gone(self) -> None:
        if not self.ended and self.frames_seen:
            self.end_reason = self.CAMERA_STOPPED

    @property
    def completed(self) -> bool:
        return self.frames_seen and self.end_reason in (self.CAMERA_STOPPED, self.TIMEOUT)

    @property
    def completion_pct(self) -> float:
        return 100.0 if self.completed else 0.0


# The keys of FlightStats.metrics() that mean something without a vehicle (no state: no altitude, xte, sim time).
DRY_RUN_FLIGHT_KEYS = ("camera_fps_mean", "camera_fps_min", "camera_fps_max", "camera_sim_fps_mean", "rates_mean_hz",
                       "sim_rates_mean_hz", "camera_frames", "camera_frames_missed", "frames_without_line",
                       "frames_without_cmd", "cmd_late_frames", "latency_frame_to_cmd_ms_median",
                       "latency_frame_to_cmd_ms_p99", "latency_frame_to_line_ms_median", "latency_frame_to_line_ms_p99")


@dataclass
class FootageStats:
    """What a dry run's metrics.json says about the footage and the answers to it: frame times (ns of footage, as
    the camera stamped them), detections and the first command of each frame."""

    first_stamp_ns: int | None = None
    last_stamp_ns: int | None = None
    first_wall_ns: int | None = None
    last_wall_ns: int | None = None
    lines: int = 0
    found: int = 0
    commands: int = 0
    directions: collections.Counter = field(default_factory=collections.Counter)
    vx_mps: FloatSeries = field(default_factory=FloatSeries)
    vy_mps: FloatSeries = field(default_factory=FloatSeries)
    yaw_rate_rps: FloatSeries = field(default_factory=FloatSeries)

    def add_frame(self, stamp_ns: int, wall_ns: int) -> None:
        if self.first_stamp_ns is None:
            self.first_stamp_ns, self.first_wall_ns = stamp_ns, wall_ns
        self.last_stamp_ns = stamp_ns if self.last_stamp_ns is None else max(self.last_stamp_ns, stamp_ns)
        self.last_wall_ns = wall_ns

    def add_record(self, record: FrameRecord) -> None:
        if record.line is not None:
            self.lines += 1
            self.found += record.line.found
        if record.direction is not None:
            self.directions[record.direction.command.value] += 1
        if record.cmd is not None:
            self.commands += 1
            self.vx_mps.append(record.cmd.vx)
            self.vy_mps.append(record.cmd.vy)
            self.yaw_rate_rps.append(record.cmd.yaw_rate)

    def metrics(self) -> dict[str, Any]:
        vx, vy, yaw = summarize(self.vx_mps), summarize(self.vy_mps), summarize(self.yaw_rate_rps)
        footage_s = _seconds(self.first_stamp_ns, self.last_stamp_ns)
        wall_s = _seconds(self.first_wall_ns, self.last_wall_ns)
        return {
            "footage_time_s": footage_s,
            "frames_wall_time_s": wall_s,
            "footage_per_wall_s": footage_s / wall_s if footage_s is not None and wall_s else None,
            "frames_answered": self.lines,
            "frames_found": self.found,
            "found_pct": 100.0 * self.found / self.lines if self.lines else None,
            "frames_commanded": self.commands,
            "directions": dict(sorted(self.directions.items())),
            "cmd_vx_mean_mps": vx.mean,
            "cmd_vy_mean_mps": vy.mean,
            "cmd_yaw_rate_mean_rps": yaw.mean,
            "cmd_yaw_rate_max_abs_rps": max(abs(yaw.min), abs(yaw.max)) if yaw.count else None,
        }
