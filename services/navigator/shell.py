"""The navigator's Zenoh shell: directions in, velocity commands (and one land request) out.

Subscribes: ``direction`` (Direction, FIFO), ``line`` (LineDetection, FIFO, the last few kept: the path and
proportional policies answer each Direction with its own frame's line); invalid messages and messages whose seq is
not above the last one accepted on their topic (replays) are dropped and counted. Liveliness ``mav/<id>/alive/*``:
logged; a detector that comes back (restarted) has its streams accepted from seq 0 again.
Publishes: ``cmd_vel`` (VelocityCommand) once per Direction, in frame order, with the Direction's ``frame_seq`` and
``stamp_ns``: as soon as it is decoded (the paper policy), or as soon as both the Direction and the LineDetection of
its frame are in (the path and proportional policies; without that line, once a newer frame's line shows it lost, or
``line_wait_s`` after the Direction, with the newest older line); ``request`` (FlightRequest LAND) once, when the
control law asks to land.

While no Direction arrives (wall clock), the last command is repeated every 1 / ``repeat_rate_hz`` seconds with its
own frame_seq, so camera_sim's realtime failsafe never fires; after ``silence_timeout_s`` the repetition is zero
velocity (hover) instead, and at once when the detector's liveliness token goes away (its process died). Nothing is
sent before the first Direction: in lockstep, a made-up answer could be taken for the answer to frame 0.

Config keys (services/navigator/settings.py, defaults in default.yaml; env MAVLINE_NAVIGATOR_<KEY>, CLI --key):
policy, speed_mps, yaw_rate_rps, search_yaw_rate_rps, end_search_s, search_timeout_s, side_deadband,
prop_max_yaw_rate_rps, prop_offset_gain_rps, prop_angle_gain, prop_lateral_gain_mps,
prop_slowdown, line_max_age_s, line_wait_s, repeat_rate_hz, silence_timeout_s; plus the connection flags of common/config.py.
See docs/navigator.md.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import time
from collections.abc import Sequence
from pathlib import Path

from common import topics
from common.messages import Direction, FlightRequest, LineDetection, Request, VelocityCommand
from common.node import Node, service_main
from services.navigator.control import Controller, Mode
from services.navigator.settings import NavigatorSettings, Policy

log = logging.getLogger(__name__)

DEFAULTS = Path(__file__).resolve().parent / "default.yaml"
# Lines kept for pairing: lockstep has two frames in flight, so frame N+1's line can come before N's Direction.
LINES_KEPT = 8


class NavigatorLoop:
    """Answers Directions with VelocityCommands, repeats them while directions stop, and forwards land requests."""

    def __init__(self, node: Node, settings: NavigatorSettings) -> None:
        self.settings = settings
        self.controller = Controller(settings)
        self.cmd_pub = node.publisher(topics.CMD_VEL)
        self.request_pub = node.publisher(topics.REQUEST)
        self.repeat_period_s = 1.0 / settings.repeat_rate_hz
        # The path and proportional policies steer by the line estimate of the same frame. Line and direction travel
        # on two topics whose relative order is not guaranteed (frame N's Direction can come after N+1's line), so
        # each Direction is answered with its own frame's line, and one whose line is not in yet waits for it (at
        # most line_wait_s), the newer ones behind it: answering with another frame's estimate instead would make a
        # lockstep run depend on thread timing. Lines come in frame order (one topic, one publisher).
        self.pair_with_line = settings.policy_kind in (Policy.PROPORTIONAL, Policy.PATH)
        self.lines: collections.deque[LineDetection] = collections.deque(maxlen=LINES_KEPT)
        self.waiting: collections.deque[tuple[Direction, float]] = collections.deque()  # with each one's deadline
        self.last_cmd: VelocityCommand | None = None
        self.last_direction_wall_s = 0.0
        self.next_repeat_wall_s = math.inf  # no repetition before the first Direction
        self.last_mode: Mode | None = None
        self._cmd_seq = 0
        self._request_seq = 0

    @property
    def latest_line(self) -> LineDetection | None:
        return self.lines[-1] if self.lines else None

    @property
    def next_wake_s(self) -> float:
        return min(self.next_repeat_wall_s, self.waiting[0][1] if self.waiting else math.inf)

    def on_direction(self, direction: Direction, now_s: float) -> None:
        if not self.pair_with_line:
            self._answer(direction, self.latest_line)
            return
        if self.waiting and direction.frame_seq <= self.waiting[-1][0].frame_seq:
            self._answer_waiting()  # the frames start again (camera_sim restarted): the old ones' lines are gone
        self.waiting.append((direction, now_s + self.settings.line_wait_s))
        self._answer_paired()

    def on_line(self, line: LineDetection) -> None:
        if self.lines and line.frame_seq <= self.lines[-1].frame_seq:
            self.lines.clear()  # the frames start again: the old stream's lines must not pair with the new one's
        self.lines.append(line)
        self._answer_paired()

    def _answer_waiting(self) -> None:
        while self.waiting:
            direction = self.waiting.popleft()[0]
            self._answer(direction, self._line_before(direction))

    def _answer_paired(self) -> None:
        """Answer the waiting Directions, oldest first, as far as their lines are in or known lost."""
        while self.waiting:
            direction = self.waiting[0][0]
            own = self._line_of(direction)
            newest = self.latest_line
            if own is None and (newest is None or newest.frame_seq <= direction.frame_seq):
                return  # its line may still come
            self.waiting.popleft()
            self._answer(direction, own if own is not None else self._line_before(direction))

    def _line_of(self, direction: Direction) -> LineDetection | None:
        return next((line for line in self.lines if line.frame_seq == direction.frame_seq), None)

    def _line_before(self, direction: Direction) -> LineDetection | None:
        """The newest line of an older frame than ``direction``'s (its own never came)."""
        return next((line for line in reversed(self.lines) if line.frame_seq < direction.frame_seq), None)

    def on_detector_gone(self, now_s: float) -> None:
        """The detector died: hover now (zero velocity from the next repeat, which is due at once)."""
        if self.last_cmd is not None:
            self.last_direction_wall_s = -math.inf
            self.next_repeat_wall_s = now_s

    def on_timer(self, now_s: float) -> None:
        while self.waiting and now_s >= self.waiting[0][1]:
            direction = self.waiting.popleft()[0]
            self._answer(direction, self._line_before(direction))  # its line never came: the newest older one
            self._answer_paired()
        if self.last_cmd is not None and now_s >= self.next_repeat_wall_s:
            if now_s - self.last_direction_wall_s > self.settings.silence_timeout_s:
                # The detector has gone quiet: hover rather than keep flying blind on an old command.
                self.last_cmd = VelocityCommand(self._cmd_seq, self.last_cmd.frame_seq, self.last_cmd.stamp_ns,
                                                0.0, 0.0, 0.0, 0.0)
            else:
                self.last_cmd = dataclasses.replace(self.last_cmd, seq=self._cmd_seq)
            self.cmd_pub.put(self.last_cmd)
            self._cmd_seq += 1
            self.next_repeat_wall_s = now_s + self.repeat_period_s

    def _answer(self, direction: Direction, line: LineDetection | None) -> None:
        output = self.controller.update(direction, line)
        self.last_cmd = VelocityCommand(self._cmd_seq, direction.frame_seq, direction.stamp_ns, output.vx_mps,
                                        output.vy_mps, 0.0, output.yaw_rate_rps)
        self.cmd_pub.put(self.last_cmd)  # first thing after the control law: this is the loop's hot path
        self._cmd_seq += 1
        self.last_direction_wall_s = time.monotonic()
        self.next_repeat_wall_s = self.last_direction_wall_s + self.repeat_period_s
        if output.mode != self.last_mode:
            log.info("mode %s (frame %d, %s)", output.mode, direction.frame_seq, direction.command)
            self.last_mode = output.mode
        if output.land_reason is not None:
            self.request_pub.put(FlightRequest(self._request_seq, direction.stamp_ns, Request.LAND,
                                               output.land_reason))
            self._request_seq += 1
            log.info("asked to land: %s", output.land_reason)


def run(node: Node, settings: NavigatorSettings) -> int:
    directions = node.subscribe(topics.DIRECTION)
    lines = node.subscribe(topics.LINE)
    alive = node.watch_services()
    loop = NavigatorLoop(node, settings)
    while node.running:
        received = node.inbox.get(timeout_s=max(0.0, min(loop.next_wake_s - time.monotonic(), 0.5)))
        if received is not None and received.name == directions:
            direction = node.decode_new(topics.DIRECTION, received)
            if isinstance(direction, Direction):
                loop.on_direction(direction, time.monotonic())
        elif received is not None and received.name == lines:
            line = node.decode_new(topics.LINE, received)
            if isinstance(line, LineDetection):
                loop.on_line(line)
        elif received is not None and received.name == alive:
            change = node.presence_change(received)
            if change is not None:
                log.log(logging.INFO if change.up else logging.WARNING, "%s", change.describe())
                if change.service == "detector" and not change.up:
                    loop.on_detector_gone(time.monotonic())
        loop.on_timer(time.monotonic())
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    # The loop blocks on its inbox right after a command's put: Zenoh may send it then (common/transmit.py).
    return service_main("navigator", NavigatorSettings, run, argv, defaults_file=DEFAULTS,
                        description="Turns the detector's directions into velocity commands.",
                        batch_transmit=True)
