"""The monitor: watches every topic of one vehicle, reports 1 Hz stats, ends the run and writes the run folder.

Subscribes (all FIFO, every message counted): ``camera`` (CameraImage), ``state`` (VehicleState), ``line``
(LineDetection), ``direction`` (Direction), ``cmd_vel`` (VelocityCommand), ``request`` (FlightRequest), ``stats``
(MonitorStats, its own, for the rate table), and the liveliness tokens ``mav/<id>/alive/*`` of all services (logged
when one appears or goes).
Publishes: ``stats`` (MonitorStats) every second of wall time; ``request`` (FlightRequest LAND) once, with reason
"laps done" when a closed route's laps are flown, or "timeout" after ``timeout_s``.

The run ends at LANDED or CRASHED (after an airborne phase), or ``land_grace_s`` after the monitor's own land
request if nothing landed; then the run folder is completed (metrics.json) and, with ``exit_on_end``, ``run``
returns 0 if the run completed, else 1. Stopped early (SIGTERM, Ctrl-C), it still writes metrics.json, with
``completed: false`` and ``end_reason: "stopped"``.

Live status: one line on stderr updated in place every second when stderr is a terminal, else a log line every
``status_interval_s``.

Evidence of the flight (docs/report.md): with ``record_mcap`` every message is recorded to ``flight.mcap`` in the run
folder as it arrives; at the end the run folder also gets ``run.json``, ``track.json``, ``frame.png``/``frame.json``
and, with ``report``, the figures and ``report.html``.

Config keys (services/monitor/settings.py, defaults in default.yaml; env MAVLINE_MONITOR_<KEY>, CLI --key):
world, laps, policy, speed_mps, out_dir, run_dir, timeout_s, end_tolerance_m, target_altitude_m, exit_on_end,
rate_window_s, land_grace_s, status_interval_s, record_mcap, record_every_nth_frame, record_compression, report;
plus the connection flags of common/config.py. See docs/monitor.md.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import sys
import time
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from common import topics
from common.config import ConfigError
from common.freshness import Presence, SequenceGuard
from common.messages import (CameraImage, Direction, FlightRequest, LineDetection, Message, MessageError, MonitorStats,
                             Phase, Request, VehicleState, VelocityCommand)
from common.node import FIFO_LIMIT, InvalidCounter, Node, Publisher, Received, service_main
from common.recording import McapRecorder
from common.track import RouteFollower, Track, load_track, resolve_world
from services.monitor.progress import bar
from services.monitor.rates import NS_PER_S, TopicRates
from services.monitor.record import RunFolder, auto_run_dir, write_json
from services.monitor.run_info import run_info, vehicle_launch
from services.monitor.settings import MonitorSettings
from services.monitor.snapshot import FrameChooser
from services.monitor.stats import (DRY_RUN_FLIGHT_KEYS, DryRunEnd, FlightStats, FootageStats, FrameLog, FrameRecord,
                                    RunEnd, end_point_error_m, fleet_metrics, progress_pct)

log = logging.getLogger(__name__)

DEFAULTS = Path(__file__).resolve().parent / "default.yaml"
TICK_NS = NS_PER_S  # stats, rates.csv and the status line: once a second of wall time
# After the flight ends, keep listening this long before writing metrics: the detections and commands of the last
# frames are still on their way (topics are not ordered with respect to each other, and on a loaded 2-core machine
# the last frames were seen to arrive more than 0.3 s after the final state).
END_SETTLE_NS = 1_000_000_000
ALIVE = "alive"
MCAP_FILE = "flight.mcap"
LAUNCH_FILE = "launch.json"
INBOX_PER_VEHICLE = FIFO_LIMIT  # a fleet's monitor queues this many messages per vehicle


class MonitorLoop:
    """The monitor's state for one run of one vehicle: routes each message to the core pieces and their results to
    the outputs.

    ``vehicle_id`` None: the node's own vehicle, and the node's sequence guard, presence and invalid counts. A fleet
    monitor (:func:`run_fleet`) runs one loop per vehicle, each with its own (two vehicles' seqs are unrelated), and
    logs each vehicle's status line with its id instead of updating a terminal line in place.
    """

    def __init__(self, node: Node, settings: MonitorSettings, track: Track | None, start_wall_ns: int,
                 vehicle_id: str | None = None) -> None:
        self.node = node
        self.vehicle_id = node.vehicle_id if vehicle_id is None else vehicle_id
        in_fleet = vehicle_id is not None
        self.sequences = SequenceGuard() if in_fleet else node.sequences
        self.presence = Presence("monitor") if in_fleet else node.presence
        self.invalid = InvalidCounter() if in_fleet else node.invalid
        self._status_prefix = f"{self.vehicle_id}: " if in_fleet else ""
        self.settings = settings
        self.track = track
        self.start_wall_ns = start_wall_ns
        self.started_utc = datetime.now(timezone.utc)
        # A dry run (settings.dry_run: real footage, no vehicle) has no track, route or state; it ends with its camera.
        self.dry_run = track is None
        self.footage = FootageStats()
        if track is None:
            self.follower = None
            self.run_end: RunEnd = DryRunEnd(settings.timeout_s)
        else:
            route = track.route
            if settings.laps > 1 and not route.closed:
                log.warning("laps=%d ignored: the route of %s is open", settings.laps, track.name)
            self.follower = RouteFollower(route)
            self.run_end = RunEnd(route.length_m, route.closed, settings.laps, settings.end_tolerance_m,
                                  settings.timeout_s, settings.land_grace_s)
        self.flight = FlightStats(target_altitude_m=settings.target_altitude_m)
        self.frames = FrameLog()
        self.rates = TopicRates([topic.name for topic in topics.TOPICS], settings.rate_window_s)
        run_dir = Path(settings.run_dir) if settings.run_dir else auto_run_dir(settings.out_dir, settings.world,
                                                                               self.started_utc)
        try:
            self.folder = RunFolder(run_dir, self.rates.names, start_wall_ns)
            self.recorder = McapRecorder(run_dir / MCAP_FILE, self.vehicle_id, track, settings.record_every_nth_frame,
                                         settings.record_compression) if settings.record_mcap else None
        except OSError as exc:
            raise ConfigError(f"run folder {run_dir}: cannot write ({exc.strerror or exc})") from None
        # The recording's times are on the wall clock's epoch; the loop's clock is monotonic: convert once.
        self._epoch_minus_wall_ns = time.time_ns() - time.monotonic_ns()
        self.frame_chooser = FrameChooser()
        self.camera: dict[str, Any] | None = None  # the camera as the first frame describes it, for run.json
        assert node.session is not None, "use Node as a context manager"
        self.stats_pub = Publisher(node.session, topics.STATS, self.vehicle_id, reliable=True)
        self.request_pub = Publisher(node.session, topics.REQUEST, self.vehicle_id, reliable=True)
        self.sim_now_ns = 0  # the newest stamp on any topic: the sim clock as far as the monitor knows
        self.last_state: VehicleState | None = None
        self.progress_m = 0.0
        self.xte_m: float | None = None
        self.land_requests: list[dict[str, Any]] = []
        self.services_seen: set[str] = set()
        self.finished = False
        self.last_metrics: dict[str, Any] = {}  # what finish() wrote to metrics.json
        self._request_seq = 0
        self._tty = sys.stderr.isatty() and not in_fleet
        self._next_status_log_ns = start_wall_ns
        if track is None:
            log.info("run folder %s; a dry run: no vehicle, the run ends with the camera's footage%s", run_dir,
                     f" or after {settings.timeout_s:g} s" if settings.timeout_s is not None else "")
        else:
            log.info("run folder %s; route %s: %.2f m, %s", run_dir, track.name, track.route.length_m,
                     f"closed, {self.run_end.laps} lap(s)" if track.route.closed else "open")

    # -- inputs -----------------------------------------------------------------------------------------------
    def on_received(self, received: Received, wall_ns: int) -> None:
        if received.name == ALIVE:
            change = self.presence.update(received.key, received.payload == b"+")
            if change is not None and change.up:
                self.sequences.forget_publisher(change.service)  # a service that comes back: seq 0 again
            self._on_alive(received.key, received.payload == b"+", wall_ns)
            return
        topic = topics.BY_NAME[received.name]
        message = self._decode_new(topic, received)  # invalid messages and replays: dropped and counted
        if message is None:
            return
        self.rates.add(topic.name, wall_ns, message.stamp_ns)
        self.sim_now_ns = max(self.sim_now_ns, message.stamp_ns)
        if self.finished:
            return  # the flight is over: keep the rates for the stats, record nothing more
        self._record(message, wall_ns)
        if isinstance(message, VehicleState):
            if not self.dry_run:
                self._on_state(message, wall_ns)
        elif isinstance(message, CameraImage):
            self.frames.add_frame(message.seq, wall_ns, message.lockstep)
            self.footage.add_frame(message.stamp_ns, wall_ns)
            if isinstance(self.run_end, DryRunEnd):
                self.run_end.on_frame(self._wall_s(wall_ns))
            self.flight.add_camera_frame(message.seq)
            self.frame_chooser.add_frame(message)
            if self.camera is None:
                self.camera = {"width": message.width, "height": message.height, "encoding": message.encoding,
                               "hfov_deg": message.hfov_deg, "pitch_deg": message.pitch_deg}
        elif isinstance(message, LineDetection):
            self.frames.add_line(message, wall_ns)
            self.flight.add_line(message.found, self.following)
            self.frame_chooser.add_line(message, self.following)
        elif isinstance(message, Direction):
            self.frames.add_direction(message, wall_ns)
        elif isinstance(message, VelocityCommand):
            self.frames.add_cmd(message, wall_ns)
        elif isinstance(message, FlightRequest):
            log.info("%sland requested: %s (sim %.2f s)", self._status_prefix, message.reason, message.stamp_ns / NS_PER_S)
            self.land_requests.append({"sim_s": message.stamp_ns / NS_PER_S, "reason": message.reason})
        for record in self.frames.pop_finished(wall_ns):
            self._on_frame_record(record)

    def _decode_new(self, topic: topics.Topic, received: Received) -> Message | None:
        """As ``Node.decode_new``, with this loop's sequence guard and invalid counts."""
        try:
            message = topic.message.decode(received.payload)
        except MessageError as exc:
            self.invalid.record(topic.name, exc)
            return None
        reason = self.sequences.stale_reason(topic, getattr(message, "seq", 0), received.source)
        if reason is not None:
            self.invalid.record(topic.name, MessageError(f"{topic.message.__name__}: {reason}"))
            return None
        return message

    def _record(self, message: Any, wall_ns: int) -> None:
        if self.recorder is None:
            return
        try:
            self.recorder.write(message, wall_ns + self._epoch_minus_wall_ns)
        except Exception as exc:  # the SDK's I/O errors have their own types; a full disk must not stop the run
            log.error("recording to %s failed (%s): recording stops, the run goes on", self.recorder.path, exc)
            self.recorder = None

    def _on_alive(self, key: str, appeared: bool, wall_ns: int) -> None:
        service = key.rsplit("/", 1)[-1]
        if appeared:
            self.services_seen.add(service)
        log.info("%s%s %s", self._status_prefix, service, "is up" if appeared else "went away")
        if isinstance(self.run_end, DryRunEnd) and service == "camera" and not appeared:
            self.run_end.on_camera_gone()  # its footage is over (or it stopped): the answers are still on their way
            if self.run_end.ended and self.flight.end_wall_ns is None:
                self.flight.end(None, wall_ns)

    def _on_state(self, state: VehicleState, wall_ns: int) -> None:
        if self.last_state is not None and state.stamp_ns < self.last_state.stamp_ns:
            # Replays are dropped before this point, so time going back means a new simulator: a new flight from the
            # start pose, whose progress must be followed from the start of the route again.
            log.warning("sim time went back from %.2f to %.2f s: camera_sim restarted, following the new flight from "
                        "the start", self.last_state.stamp_ns / NS_PER_S, state.stamp_ns / NS_PER_S)
            self.follower = RouteFollower(self.track.route)
        if self.last_state is None or state.phase != self.last_state.phase:
            log.info("%sphase %s (sim %.2f s)", self._status_prefix, state.phase, state.stamp_ns / NS_PER_S)
        self.last_state = state
        self.progress_m, self.xte_m = self.follower.update(state.position[:2])
        self.flight.add_state(state.stamp_ns, state.phase, state.position[2], self.xte_m, wall_ns,
                              (state.position[0], state.position[1]))
        self.folder.write_state(wall_ns, state, self.progress_m, self.xte_m)
        reason = self.run_end.on_state(state.phase, self.progress_m, self._wall_s(wall_ns))
        if reason is not None:
            self._request_landing(reason, state.stamp_ns)
        if self.run_end.ended and self.flight.end_wall_ns is None:
            self.flight.end(state.stamp_ns, wall_ns)

    def _on_frame_record(self, record: FrameRecord) -> None:
        self.flight.add_frame_record(record)
        self.footage.add_record(record)
        self.folder.write_line(record)

    # -- once a second ------------------------------------------------------------------------------------------
    def tick(self, wall_ns: int, rates_at_ns: int | None = None) -> None:
        """Once a second: the stats message, rates.csv and the status line; ``rates_at_ns``: the wall time the rates'
        window ends at (see :func:`rates_clock`; default ``wall_ns``)."""
        rates_hz, sim_rates_hz = self.rates.snapshot(wall_ns if rates_at_ns is None else rates_at_ns, self.sim_now_ns)
        self.stats_pub.put(MonitorStats(
            stamp_ns=self.sim_now_ns,
            rates_hz=rates_hz,
            sim_rates_hz=sim_rates_hz,
            altitude_m=self.last_state.position[2] if self.last_state is not None else None,
            xte_m=self.xte_m,
            progress_m=self.progress_m,
            progress_pct=progress_pct(self.progress_m, self.run_end.target_m),
            phase=self.phase.value if self.phase is not None else "unknown",
            invalid=dict(self.invalid.counts),
        ))
        if self.finished:
            return
        self.flight.add_rate_sample(self.following, rates_hz, sim_rates_hz)
        self.folder.write_rates(wall_ns, self.sim_now_ns if self.last_state is not None else None, rates_hz,
                                sim_rates_hz)
        reason = self.run_end.on_clock(self._wall_s(wall_ns))
        if reason is not None:
            self._request_landing(reason, self.sim_now_ns)
        if self.run_end.ended and self.flight.end_wall_ns is None:
            self.flight.end(self.flight.last_stamp_ns, wall_ns)  # gave up waiting for a landing
        for record in self.frames.pop_finished(wall_ns):
            self._on_frame_record(record)
        self._status(wall_ns, rates_hz.get(topics.CAMERA_IMAGE.name, 0.0))

    def _status(self, wall_ns: int, camera_fps: float) -> None:
        state = self.last_state
        if self.dry_run:
            line = (f"dry run: {self.flight.camera_frames} frames, {self.footage.lines} answered "
                    f"({self.footage.found} with the line), camera {camera_fps:4.1f} fps")
        elif state is None:
            line = f"waiting for {topics.STATE.key(self.vehicle_id)}"
        else:
            xte = "n/a" if self.xte_m is None else f"{self.xte_m:.3f} m"
            pct = progress_pct(self.progress_m, self.run_end.target_m)
            line = (f"{state.phase.value:<8} sim {state.stamp_ns / NS_PER_S:7.1f} s  "
                    f"progress {bar(pct / 100.0, 12) + ' ' if self._tty else ''}{pct:5.1f} %  "
                    f"alt {state.position[2]:.2f} m  xte {xte}  camera {camera_fps:4.1f} fps")
        if self._tty:
            sys.stderr.write(f"\r{line}\x1b[K")
            sys.stderr.flush()
        elif wall_ns >= self._next_status_log_ns:
            log.info("%s%s", self._status_prefix, line)
            self._next_status_log_ns = wall_ns + round(self.settings.status_interval_s * NS_PER_S)

    # -- outputs ------------------------------------------------------------------------------------------------
    def _request_landing(self, reason: str, stamp_ns: int) -> None:
        self.request_pub.put(FlightRequest(self._request_seq, stamp_ns, Request.LAND, reason))
        self._request_seq += 1
        log.info("%sasking the vehicle to land: %s", self._status_prefix, reason)

    def finish(self, wall_ns: int) -> Path:
        """Complete the run folder (called once: at the end of the flight, or when the monitor stops)."""
        self.run_end.stop()  # no-op if the flight already ended
        if self.flight.end_wall_ns is None:
            self.flight.end(self.flight.last_stamp_ns, wall_ns)
        for record in self.frames.pop_all(wall_ns):
            self._on_frame_record(record)
        metrics = self.metrics(wall_ns)
        if metrics["inbox_dropped"]:
            log.warning("%sthe monitor fell behind and its inbox dropped %d message(s) (%s): the figures and the "
                        "recording miss them", self._status_prefix, sum(metrics["inbox_dropped"].values()),
                        ", ".join(f"{name} {count}" for name, count in sorted(metrics["inbox_dropped"].items())))
        if self.recorder is not None:
            recorded = self.recorder.close({"world": metrics["world"] or "", "started_utc": metrics["started_utc"],
                                            "dry_run": "true" if self.dry_run else "false"})
            metrics["recording"] = recorded.as_metrics()
            log.info("recorded %d frames (%.3f ms each on average) in %s", recorded.frames_written,
                     recorded.write_ms_per_frame_mean or 0.0, recorded.path)
        self.last_metrics = metrics
        path = self.folder.write_metrics(metrics)
        self.folder.close()
        self.finished = True
        if self._tty:
            sys.stderr.write("\n")
        if self.dry_run:
            log.info("dry run %s (%s): %d frames, %d answered, %d with the line; metrics in %s", self.run_end.end_reason,
                     "completed" if self.run_end.completed else "not completed", self.flight.camera_frames,
                     self.footage.lines, self.footage.found, path)
        else:
            log.info("%srun %s (%s): %.1f %% of the route; metrics in %s", self._status_prefix,
                     self.run_end.end_reason, "completed" if self.run_end.completed else "not completed",
                     self.run_end.completion_pct, path)
        self._write_evidence(metrics)
        return path

    def _write_evidence(self, metrics: dict[str, Any]) -> None:
        """run.json, track.json, frame.png and the report: after metrics.json, and never a reason to fail the run."""
        try:
            self.folder.write_json("run.json", run_info(self.vehicle_id, metrics["world"], metrics["track_name"],
                                                        metrics["started_utc"], self.settings, self.camera))
            if self.track is not None:
                self.folder.copy_track(resolve_world(self.settings.world))
            if self.frame_chooser.best is not None:
                self.folder.write_frame(*self.frame_chooser.best)
        except (OSError, ValueError) as exc:
            log.error("could not write the run's description into %s: %s", self.folder.path, exc)
        if not self.settings.report:
            return
        from services.monitor.report import build_report  # matplotlib: imported only when a report is made
        try:
            result = build_report(self.folder.path)
        except Exception as exc:  # a report is evidence, not the run: log whatever went wrong, keep the exit code
            log.error("no report for %s: %s: %s", self.folder.path, type(exc).__name__, exc)
            return
        log.info("report %s (%d figures, %.1f s)", result.html_path, len(result.figure_paths), result.build_s)

    def metrics(self, wall_ns: int) -> dict[str, Any]:
        if self.track is None:
            return self.dry_run_metrics(wall_ns)
        settings, route, run_end = self.settings, self.track.route, self.run_end
        return {
            "format": "mavline-metrics/1",
            "world": settings.world,
            "track_name": self.track.name,
            "route_length_m": route.length_m,
            "route_closed": route.closed,
            "laps": run_end.laps,
            "target_m": run_end.target_m,
            "policy": settings.policy,
            "speed_mps": settings.speed_mps,
            "target_altitude_m": settings.target_altitude_m,
            "end_tolerance_m": settings.end_tolerance_m,
            "timeout_s": settings.timeout_s,
            "started_utc": self.started_utc.isoformat(timespec="seconds"),
            "end_reason": run_end.end_reason,
            "completed": run_end.completed,
            "completion_pct": run_end.completion_pct,
            "progress_m": run_end.progress_max_m,
            "crashed": run_end.crashed,
            **self.flight.metrics(),
            "end_point_error_m": end_point_error_m(self.track.route_end_m, route.closed, self.flight.end_xy_m),
            "monitor_wall_time_s": (wall_ns - self.start_wall_ns) / NS_PER_S,
            "invalid": dict(self.invalid.counts),
            "inbox_dropped": dict(self.node.inbox.overflowed),
            "land_requests": self.land_requests,
            "services_seen": sorted(self.services_seen),
        }

    def dry_run_metrics(self, wall_ns: int) -> dict[str, Any]:
        """metrics.json of a dry run: the footage and what the detector and navigator made of it (no route, no
        vehicle: none of the flight's ground-truth numbers)."""
        flight = self.flight.metrics()
        return {
            "format": "mavline-metrics/1",
            "dry_run": True,
            "world": None,
            "track_name": None,
            "policy": self.settings.policy,
            "speed_mps": self.settings.speed_mps,
            "timeout_s": self.settings.timeout_s,
            "started_utc": self.started_utc.isoformat(timespec="seconds"),
            "end_reason": self.run_end.end_reason,
            "completed": self.run_end.completed,
            "crashed": False,
            **self.footage.metrics(),
            **{key: flight[key] for key in DRY_RUN_FLIGHT_KEYS},
            "monitor_wall_time_s": (wall_ns - self.start_wall_ns) / NS_PER_S,
            "invalid": dict(self.invalid.counts),
            "inbox_dropped": dict(self.node.inbox.overflowed),
            "services_seen": sorted(self.services_seen),
        }

    # -- helpers --------------------------------------------------------------------------------------------------
    @property
    def finish_due_ns(self) -> int | None:
        """When to complete the run folder: END_SETTLE_NS after the flight ended; None before that, or once done."""
        if self.finished or not self.run_end.ended or self.flight.end_wall_ns is None:
            return None
        return self.flight.end_wall_ns + END_SETTLE_NS

    @property
    def following(self) -> bool:
        """Following the line: the FOLLOW phase, or in a dry run from its first frame until it ends (the statistics
        count these times)."""
        if self.dry_run:  # from the first frame on: the time before it is the services starting
            return self.flight.camera_frames > 0 and not self.run_end.ended
        return self.phase is Phase.FOLLOW

    @property
    def phase(self) -> Phase | None:
        return self.last_state.phase if self.last_state is not None else None

    def _wall_s(self, wall_ns: int) -> float:
        return (wall_ns - self.start_wall_ns) / NS_PER_S


def settled(finish_due_ns: int | None, now_ns: int, received: Received | None) -> bool:
    """Whether a run whose folder is due at ``finish_due_ns`` may be completed now: the time has come, and every
    message that arrived before it has been handled (``received``, the one just handled, came later, or none was
    waiting). A monitor that fell behind on a loaded machine still takes the last frames that were on time."""
    if finish_due_ns is None or now_ns < finish_due_ns:
        return False
    return received is None or received.arrived_ns >= finish_due_ns


def rates_clock(now_ns: int, last_arrived_ns: int, backlog: int) -> int:
    """The wall time the once-a-second rates end at: now, unless messages wait in the inbox (the monitor is behind,
    in lockstep or on a busy machine); then the arrival of the last message taken, so that the messages still queued,
    which arrived before now, are not missing from the window and the rates are those of what has been counted."""
    return min(now_ns, last_arrived_ns) if backlog else now_ns


def run(node: Node, settings: MonitorSettings) -> int:
    if settings.vehicles is not None and tuple(settings.vehicles) != (node.vehicle_id,):
        return run_fleet(node, settings, settings.vehicles)
    track = None if settings.dry_run else load_track(settings.world)
    start_wall_ns = time.monotonic_ns()
    for topic in topics.TOPICS:
        node.subscribe(topic)  # FIFO: every message counts toward the rates
    node.subscribe_liveliness(ALIVE, topics.alive_pattern(node.vehicle_id))
    loop = MonitorLoop(node, settings, track, start_wall_ns)
    next_tick_ns = start_wall_ns + TICK_NS
    last_arrived_ns = start_wall_ns
    try:
        while node.running:
            finish_due_ns = loop.finish_due_ns
            wake_ns = next_tick_ns if finish_due_ns is None else min(next_tick_ns, finish_due_ns)
            received = node.inbox.get(timeout_s=max(0.0, (wake_ns - time.monotonic_ns()) / NS_PER_S))
            now_ns = time.monotonic_ns()
            if received is not None:
                loop.on_received(received, received.arrived_ns)  # stamped in the callback: backlog-proof
                last_arrived_ns = received.arrived_ns
            if now_ns >= next_tick_ns:
                loop.tick(now_ns, rates_clock(now_ns, last_arrived_ns, node.inbox.queued()))
                next_tick_ns += TICK_NS
                if next_tick_ns <= now_ns:  # fell behind (a long stall): skip the missed ticks
                    next_tick_ns = now_ns + TICK_NS
            if settled(loop.finish_due_ns, now_ns, received):
                loop.finish(now_ns)
                if settings.exit_on_end:
                    return 0 if loop.run_end.completed else 1
    finally:
        if not loop.finished:
            loop.finish(time.monotonic_ns())  # stopped before the flight ended: still leave metrics.json
    return 0 if loop.run_end.completed else 1


def run_fleet(node: Node, settings: MonitorSettings, vehicle_ids: Sequence[str]) -> int:
    """Follow every vehicle of a fleet in one process: one :class:`MonitorLoop` per vehicle (its own run folder
    ``<run folder>/<id>/``, the single-vehicle format), and the fleet's ``metrics.json`` in the run folder once every
    vehicle's run has ended. Exit code 0 when every vehicle completed, else 1."""
    track = load_track(settings.world)
    start_wall_ns = time.monotonic_ns()
    for topic in topics.TOPICS:  # every vehicle's messages, told apart by the id in their key
        node.subscribe_key(topic.name, f"mav/*/{topic.suffix}")
    node.subscribe_liveliness(ALIVE, topics.alive_pattern("*"))
    # Each vehicle as much room for a backlog as a single vehicle's monitor has: in lockstep the fleet runs as fast
    # as its loops, and the monitor, not on their path, may fall behind for a while.
    node.inbox.set_fifo_limit(INBOX_PER_VEHICLE * len(vehicle_ids))
    base = Path(settings.run_dir) if settings.run_dir else auto_run_dir(settings.out_dir, settings.world,
                                                                        datetime.now(timezone.utc))
    loops = {vehicle_id: MonitorLoop(node, dataclasses.replace(settings, run_dir=str(base / vehicle_id)), track,
                                     start_wall_ns, vehicle_id=vehicle_id)
             for vehicle_id in vehicle_ids}
    launch_file = base / LAUNCH_FILE  # written by mavline up before it started us: each vehicle's report shows it
    try:
        launch = json.loads(launch_file.read_text()) if launch_file.is_file() else None
    except (OSError, json.JSONDecodeError) as exc:
        log.warning("could not read %s: %s", launch_file, exc)
        launch = None
    if launch is not None:
        for vehicle_id in loops:
            write_json(base / vehicle_id, LAUNCH_FILE, vehicle_launch(launch, vehicle_id))
    assert node.session is not None, "use Node as a context manager"
    # The node's own token covers its --id; each other vehicle's services see their monitor come and go as well.
    tokens = [node.session.liveliness().declare_token(topics.alive_key(vehicle_id, "monitor"))
              for vehicle_id in loops if vehicle_id != node.vehicle_id]
    log.info("following %d vehicles (%s); fleet metrics in %s", len(loops), ", ".join(loops), base / "metrics.json")
    next_tick_ns = start_wall_ns + TICK_NS
    last_arrived_ns = start_wall_ns

    def finish_fleet(now_ns: int) -> bool:
        for loop in loops.values():
            if not loop.finished:
                loop.finish(now_ns)
        per_vehicle = {vehicle_id: loop.last_metrics for vehicle_id, loop in loops.items()}
        metrics = fleet_metrics(settings.world, per_vehicle, (now_ns - start_wall_ns) / NS_PER_S)
        write_json(base, "metrics.json", metrics)
        log.info("fleet: %d of %d vehicles completed; metrics in %s", metrics["completed_count"], len(loops),
                 base / "metrics.json")
        return bool(metrics["completed"])

    try:
        while node.running:
            due = [loop.finish_due_ns for loop in loops.values() if loop.finish_due_ns is not None]
            wake_ns = min([next_tick_ns, *due])
            received = node.inbox.get(timeout_s=max(0.0, (wake_ns - time.monotonic_ns()) / NS_PER_S))
            now_ns = time.monotonic_ns()
            if received is not None:
                last_arrived_ns = received.arrived_ns
                loop = loops.get(topics.vehicle_of(received.key) or "")
                if loop is not None:  # another vehicle on the same network, not ours: ignored
                    loop.on_received(received, received.arrived_ns)
            if now_ns >= next_tick_ns:
                rates_at_ns = rates_clock(now_ns, last_arrived_ns, node.inbox.queued())
                for loop in loops.values():
                    loop.tick(now_ns, rates_at_ns)
                next_tick_ns += TICK_NS
                if next_tick_ns <= now_ns:
                    next_tick_ns = now_ns + TICK_NS
            for loop in loops.values():
                if settled(loop.finish_due_ns, now_ns, received):
                    loop.finish(now_ns)
            if settings.exit_on_end and all(loop.finished for loop in loops.values()):
                return 0 if finish_fleet(now_ns) else 1
    except BaseException:
        finish_fleet(time.monotonic_ns())  # stopped before every flight ended: still leave every metrics.json
        raise
    finally:
        for token in tokens:
            token.undeclare()
    return 0 if finish_fleet(time.monotonic_ns()) else 1


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("monitor", MonitorSettings, run, argv, defaults_file=DEFAULTS,
                        description="Topic rates, altitude, cross-track error, end of the run, run folder.")
