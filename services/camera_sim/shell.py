"""camera_sim's Zenoh shell: the simulated quadrotor and its onboard camera on the mavline network.

Subscribes:
    ``cmd_vel`` (VelocityCommand, FIFO): velocity set-points; in lockstep, the first one whose ``frame_seq`` is N
        answers frame N (kept until N's turn when it comes early; others, such as the navigator's repeats for older
        frames, are ignored); in realtime, a command is
        used only if it answers a frame between the last one answered and the newest one published. A ``seq`` not
        above the last accepted one (a replay) is dropped and counted as invalid.
    ``request`` (FlightRequest, FIFO): LAND -> LANDING -> LANDED.
    liveliness ``mav/<id>/alive/*``: take-off waits (up to ``wait_for_services_s``) for the detector and navigator;
        while following, either of them going away (its process died: the token goes within milliseconds) is a
        failsafe HOVER at once, held until every partner that went away is back and commands come again; a
        navigator that comes back has its commands accepted from seq 0 again.
Publishes:
    ``camera/image`` (CameraImage, bgr8): one frame every 1 / ``camera_hz`` s of sim time, ``seq`` from 0,
        ``stamp_ns`` = sim time of capture, plus the mount's ``hfov_deg``, ``pitch_deg`` and offset, and the
        capture pose (position, attitude and velocity of the state at exposure).
    ``state`` (VehicleState): with every frame (same seq and stamp); after the flight (LANDED or CRASHED),
        every 1 / ``end_state_hz`` s of wall time until stopped, so late listeners see how it ended.

Clocks (``clock``):
    realtime: paced to the wall clock. A frame is computed ``realtime_settle_s`` after the previous one is out (time
        for that one's delivery) and published when the wall clock reaches its stamp; commands that arrive before
        its computation act from that frame on. Failsafe: no cmd_vel for ``failsafe_s`` of wall time while
        following -> HOVER (logged once), back to FOLLOW when commands return.
    lockstep: two frames in flight. Once frame N is out, compute frame N+1 (physics with the last command, render)
        and publish it at once, then wait for the cmd_vel with frame_seq N, up to ``lockstep_timeout_s``, before
        computing N+2; frames say ``lockstep`` so that the detector answers each one and never skips one for the
        next. On timeout count a late frame (logged at most once a second) and, while following, HOVER (failsafe)
        until a frame is answered again: a dead detector or navigator must not leave the vehicle flying on its last
        command. Either way the answer to frame N acts from frame N+1 on, as in realtime.

Config keys (services/camera_sim/settings.py, defaults in default.yaml; env MAVLINE_CAMERA_SIM_<KEY>, CLI --key):
world, clock, physics_hz, camera_hz, width, height, hfov_deg, pitch_deg, camera_drop_m, altitude_m, min_altitude_m,
max_altitude_m, takeoff_speed_mps, landing_speed_mps, follow_tolerance_m, max_tilt_deg, max_speed_mps,
max_climb_mps, max_yaw_rate_rps, drag_n_per_mps, crash_speed_mps, lockstep_timeout_s, failsafe_s, realtime_settle_s,
max_flight_s, wait_for_services_s, end_state_hz, image_noise_std, seed, renderer, render_process; plus the connection
flags of common/config.py.
See docs/camera_sim.md.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from pathlib import Path

from common import topics
from common.config import ConfigError
from common.messages import CameraImage, FlightRequest, Phase, Request, VehicleState, VelocityCommand
from common.node import Node, Received, service_main
from common.track import TrackError, load_track
from services.camera_sim.render_process import RenderProcess, RenderProcessError
from services.camera_sim.settings import Clock, SimSettings
from services.camera_sim.sim import FlightPhase, Frame, SimState, Simulation, VelocitySetpoint

log = logging.getLogger(__name__)

DEFAULTS = Path(__file__).resolve().parent / "default.yaml"
PARTNERS = ("detector", "navigator")  # services the flight needs before it takes off
LATE_LOG_INTERVAL_S = 1.0
BEHIND_SLACK_S = 0.1  # realtime: further behind the wall clock than this, stop trying to catch up
SUMMARY_INTERVAL_S = 10.0
STARTUP_SETTLE_S = 0.3  # after the partners' tokens appear, before frame 0


def to_setpoint(command: VelocityCommand) -> VelocitySetpoint:
    return VelocitySetpoint(command.vx, command.vy, command.vz, command.yaw_rate)


def to_message(state: SimState, seq: int | None = None) -> VehicleState:
    return VehicleState(state.seq if seq is None else seq, state.stamp_ns, state.position, state.velocity, state.rpy,
                        state.yaw_rate, Phase(state.phase.value))


class SimShell:
    """The loop around one :class:`Simulation`: inbox handling, pacing, failsafe, publishing."""

    def __init__(self, node: Node, settings: SimSettings, sim: Simulation,
                 renderer: RenderProcess | None = None) -> None:
        self.node = node
        self.settings = settings
        self.sim = sim
        self.renderer = renderer  # None: the simulation renders in its own client, in this process
        self.cmd_name = node.subscribe(topics.CMD_VEL)
        self.request_name = node.subscribe(topics.REQUEST)
        self.alive_name = node.subscribe_liveliness("alive", topics.alive_pattern(node.vehicle_id))
        self.image_pub = node.publisher(topics.CAMERA_IMAGE)
        self.state_pub = node.publisher(topics.STATE)
        self.last_command: VelocityCommand | None = None
        self.published_seq: int | None = None  # the newest frame out
        self.last_command_wall_s = time.monotonic()
        # Lockstep: the answers that came for frames from the one being waited for to the newest out, by frame.
        self.answers: dict[int, VelocityCommand] = {}
        self.awaited_seq: int | None = None
        self.failsafe = False
        self.late_frames = 0
        self._late_unlogged = 0
        self._late_logged_s = -1e9
        self.frames = 0
        self.state_seq = 0
        self._wall_start_s = time.monotonic()
        self._sim_start_s = 0.0
        self._summary_s = time.monotonic()

    # -- inbox ----------------------------------------------------------------------------------------------
    def handle(self, received: Received) -> None:
        if received.name == self.cmd_name:
            command = self.node.decode_new(topics.CMD_VEL, received)
            if isinstance(command, VelocityCommand):
                self._on_command(command)
        elif received.name == self.request_name:
            request = self.node.decode(topics.REQUEST, received)
            if isinstance(request, FlightRequest) and request.request == Request.LAND:
                if self.sim.request_land(f"requested: {request.reason}"):
                    self.log_events()
                else:
                    log.info("land request (%s) ignored: already %s", request.reason, self.sim.phase)
        elif received.name == self.alive_name:
            change = self.node.presence_change(received)
            if change is not None:
                log.log(logging.INFO if change.up else logging.WARNING, "%s", change.describe())
                if not change.up and change.service in PARTNERS:
                    # A dead partner is known at once from its token: no need to fly on for failsafe_s first.
                    self._set_failsafe(True, f"{change.service} went away")

    @property
    def present(self) -> set[str]:
        return self.node.presence.up

    @property
    def partners_back(self) -> bool:
        """No partner is known to have gone away (one whose token never appeared does not hold the failsafe)."""
        return not set(PARTNERS) & self.node.presence.gone

    def _on_command(self, command: VelocityCommand) -> None:
        if self.settings.clock == Clock.LOCKSTEP:
            if (self.awaited_seq is not None and self.published_seq is not None
                    and self.awaited_seq <= command.frame_seq <= self.published_seq):
                self.answers.setdefault(command.frame_seq, command)  # a frame's first answer; repeats come later
            return  # other frames' commands (repeats, stragglers) must not change a deterministic run
        oldest = self.last_command.frame_seq if self.last_command is not None else 0
        if self.published_seq is None or not oldest <= command.frame_seq <= self.published_seq:
            # An answer to a frame older than the one already answered is a straggler or a replay; one to a frame
            # not yet published comes from another flight (e.g. a navigator still repeating for a simulator that
            # was restarted). Neither may steer this one.
            self.node.invalid.record(topics.CMD_VEL.name, ValueError(
                f"cmd_vel answers frame {command.frame_seq}, outside {oldest}..{self.published_seq}"))
            return
        self.last_command = command
        self.last_command_wall_s = time.monotonic()
        self.sim.set_command(to_setpoint(command))
        if self.partners_back:  # the navigator's repeats go on while the detector is away: not enough to follow
            self._set_failsafe(False, "commands are back")

    def drain_until(self, deadline_s: float) -> None:
        """Handle inbox items until the wall clock reaches deadline_s (monotonic) or the node stops."""
        while self.node.running:
            remaining = deadline_s - time.monotonic()
            received = self.node.inbox.get(timeout_s=max(remaining, 0.0))
            if received is not None:
                self.handle(received)
            elif remaining <= 0.0:
                return

    # -- pieces of the loop ---------------------------------------------------------------------------------
    def wait_for_partners(self) -> None:
        """Wait until the detector and navigator are up and someone listens to the camera, or the time is up."""
        deadline = time.monotonic() + self.settings.wait_for_services_s
        while self.node.running and time.monotonic() < deadline:
            if all(p in self.present for p in PARTNERS) and self.image_pub.has_subscribers:
                # A service declares its token before its subscribers, and those declarations may still be on
                # their way: without this pause frame 0 was seen lost (a 1 s lockstep timeout, and a detector that
                # starts from frame 1, so a different run).
                self.drain_until(time.monotonic() + STARTUP_SETTLE_S)
                log.info("detector and navigator are up: taking off")
                return
            received = self.node.inbox.get(timeout_s=0.05)
            if received is not None:
                self.handle(received)
        if self.node.running:
            missing = [p for p in PARTNERS if p not in self.present]
            log.warning("taking off without %s after %.1f s", ", ".join(missing) or "a camera subscriber",
                        self.settings.wait_for_services_s)

    def next_frame(self) -> Frame:
        """Tick to the next frame and render it (in the render process when there is one), waiting for the image."""
        if self.renderer is None:
            return self.sim.advance_to_next_frame()
        capture = self.sim.capture_frame()
        return self.sim.frame_from(capture, self.renderer.render(capture))

    def publish(self, frame: Frame) -> None:
        s = self.settings
        state = frame.state  # the vehicle's state at exposure: the capture pose an autopilot link would give
        self.image_pub.put(CameraImage.from_array(frame.seq, frame.stamp_ns, frame.image_bgr, s.hfov_deg,
                                                  s.pitch_deg, pose_xyz_m=state.position, pose_rpy_rad=state.rpy,
                                                  velocity_mps=state.velocity,
                                                  mount_offset_m=(0.0, 0.0, -s.camera_drop_m),
                                                  lockstep=s.clock == Clock.LOCKSTEP))
        self.state_pub.put(to_message(frame.state, self.state_seq))
        self.state_seq += 1
        self.frames += 1
        self.published_seq = frame.seq

    def log_events(self) -> None:
        for event in self.sim.pop_events():
            level = logging.WARNING if event.new == FlightPhase.CRASHED else logging.INFO
            log.log(level, "t=%.2f s: %s -> %s (%s)", event.stamp_ns / 1e9, event.old, event.new, event.reason)
            if event.new == FlightPhase.FOLLOW and event.old == FlightPhase.TAKEOFF:
                # The failsafe's clock starts when there is something to follow.
                self.last_command_wall_s = max(self.last_command_wall_s, time.monotonic())

    def _set_failsafe(self, on: bool, reason: str) -> None:
        if on == self.failsafe:
            return
        if self.sim.set_hover(on, reason):
            self.failsafe = on
            if on:
                log.warning("failsafe: %s -> hover", reason)
            else:
                log.info("failsafe over: %s -> follow", reason)
            self.log_events()

    def _count_late(self, seq: int) -> None:
        self.late_frames += 1
        self._late_unlogged += 1
        now = time.monotonic()
        if now - self._late_logged_s >= LATE_LOG_INTERVAL_S:
            log.warning("no cmd_vel for frame %d within %.2f s: %d late frame(s) since the last report, %d in all",
                        seq, self.settings.lockstep_timeout_s, self._late_unlogged, self.late_frames)
            self._late_logged_s = now
            self._late_unlogged = 0

    def _summary(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._summary_s < SUMMARY_INTERVAL_S:
            return
        self._summary_s = now
        wall = max(now - self._wall_start_s, 1e-9)
        log.info("t=%.1f s sim, %d frames, %.2f sim s per wall s, %d late frame(s), phase %s", self.sim.time_s,
                 self.frames, (self.sim.time_s - self._sim_start_s) / wall, self.late_frames, self.sim.phase)

    # -- the loops ------------------------------------------------------------------------------------------
    def run(self) -> None:
        self.wait_for_partners()
        self._wall_start_s = time.monotonic()
        self._sim_start_s = self.sim.time_s
        self.last_command_wall_s = time.monotonic()
        if self.settings.clock == Clock.LOCKSTEP:
            self.run_lockstep()
        else:
            self.run_realtime()
        if self.node.running:
            self._summary(force=True)
            self.run_after_flight()

    def run_realtime(self) -> None:
        sim, s = self.sim, self.settings
        behind_logged_s = -1e9
        first = True
        while self.node.running and not sim.flight_over:
            frame = self.next_frame()
            self.log_events()
            if first:  # the schedule starts when the first frame is ready, not before its render
                self._wall_start_s = time.monotonic() - (frame.stamp_ns / 1e9 - self._sim_start_s)
                first = False
            publish_at = self._wall_start_s + (frame.stamp_ns / 1e9 - self._sim_start_s)
            lag = time.monotonic() - publish_at
            if lag > BEHIND_SLACK_S:  # slower than real time: slip the schedule rather than sprint to catch up
                self._wall_start_s += lag
                publish_at += lag
                if time.monotonic() - behind_logged_s > SUMMARY_INTERVAL_S:
                    log.warning("%.0f ms behind the wall clock at t=%.2f s: slipping", lag * 1e3, sim.time_s)
                    behind_logged_s = time.monotonic()
            self.drain_until(publish_at)  # in the past when late: then it only takes what is waiting
            self.publish(frame)
            if s.realtime_settle_s:
                # The frame still has to go through the router to the detector, on the CPUs this process shares:
                # the next frame's physics and render can wait that long (beside busy processes: frame -> command
                # p99 29.1 against 35.7 ms over eight alternated pairs, BENCHMARKS.md).
                self.drain_until(time.monotonic() + s.realtime_settle_s)
            if (sim.phase == FlightPhase.FOLLOW
                    and time.monotonic() - self.last_command_wall_s > s.failsafe_s):
                self._set_failsafe(True, f"no cmd_vel for {s.failsafe_s:g} s")
            self._summary()

    def run_lockstep(self) -> None:
        """Two frames in flight: publish frame N+1 as soon as it is computed (physics with N-1's answer, render),
        before N is answered, then wait for N's answer, which N+2's physics needs.

        The answer to frame N therefore acts from frame N+1's capture on: the same one-frame command latency as the
        realtime clock. A frame's picture does not depend on its predecessor's answer, so nothing changes for the
        flight, bit for bit, but the detector goes from N to N+1 at once instead of waiting for N's answer to come
        round and N+1 to be computed (BENCHMARKS.md, issue 12). With a render process, each render is waited for:
        there is nothing left for it to overlap, the next frame's physics needs the answer this one waits for.
        """
        sim = self.sim
        frame = self.next_frame()
        self.publish(frame)
        while self.node.running and not sim.flight_over:
            self.log_events()
            answering = frame.seq
            frame = self.next_frame()  # N+1, with N-1's answer: N's is not needed yet
            self.publish(frame)
            if sim.flight_over:
                break  # N+1 ended the flight: nothing is left for N's answer to steer
            self.await_answer(answering)
            self._summary()
        self.awaited_seq = None
        self.answers.clear()

    def await_answer(self, seq: int) -> None:
        """Lockstep: handle the inbox until the cmd_vel answering frame ``seq`` comes (then set it as the command)
        or ``lockstep_timeout_s`` passes (then count a late frame and, while following, hover)."""
        sim, s = self.sim, self.settings
        self.awaited_seq = seq
        for older in [k for k in self.answers if k < seq]:
            del self.answers[older]
        deadline = time.monotonic() + s.lockstep_timeout_s
        while self.node.running and seq not in self.answers:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                break
            received = self.node.inbox.get(timeout_s=remaining)
            if received is not None:
                self.handle(received)
        answer = self.answers.pop(seq, None)
        if answer is not None:
            sim.set_command(to_setpoint(answer))
            self.last_command = answer
            if self.partners_back:
                self._set_failsafe(False, f"frame {seq} answered")
        elif self.node.running:
            self._count_late(seq)
            if sim.phase == FlightPhase.FOLLOW:
                # Sim time stands still while it waits, so a timed-out frame already means a second or more
                # of wall time without an answer: hover from the next frame on rather than fly blind.
                self._set_failsafe(True, f"no cmd_vel for frame {seq} within {s.lockstep_timeout_s:g} s")

    def run_after_flight(self) -> None:
        """The flight is over: repeat the final state every 1 / end_state_hz s until stopped."""
        log.info("flight over (%s): %s; publishing the final state at %g Hz", self.sim.phase, self.sim.end_reason,
                 self.settings.end_state_hz)
        period_s = 1.0 / self.settings.end_state_hz
        while self.node.running:
            self.state_pub.put(to_message(self.sim.state(), self.state_seq))
            self.state_seq += 1
            self.drain_until(time.monotonic() + period_s)


def run(node: Node, settings: SimSettings) -> int:
    """The service: build the simulation for ``settings.world`` and fly until stopped."""
    try:
        track = load_track(settings.world)
    except TrackError as exc:
        raise ConfigError(str(exc)) from None
    renderer = RenderProcess(track, settings) if settings.render_process else None  # starts while the sim builds
    sim = None
    try:
        sim = Simulation(track, settings)
        log.info("world %s (%s): %d line(s), %d obstacle(s); clock %s; camera %dx%d at %g Hz, hfov %g deg, "
                 "pitch %g deg, rendered by %s %s", track.name, track.source_file, len(track.lines),
                 len(track.obstacles), settings.clock, settings.width, settings.height, settings.camera_hz,
                 settings.hfov_deg, settings.pitch_deg, settings.renderer,
                 f"in process {renderer.pid}" if renderer is not None else "here")
        SimShell(node, settings, sim, renderer).run()
    except RenderProcessError as exc:
        log.error("%s: stopping", exc)
        return 1
    finally:
        if renderer is not None:
            renderer.close()
        if sim is not None:
            sim.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("camera_sim", SimSettings, run, argv, defaults_file=DEFAULTS,
                        description="Simulated quadrotor with an onboard camera (pybullet)")
