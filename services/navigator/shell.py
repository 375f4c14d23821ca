"""The navigator's Zenoh shell: directions in, velocity commands (and one land request) out.

Subscribes: ``direction`` (Direction, FIFO), ``line`` (LineDetection, FIFO, the latest one kept for the
proportional policy and for remembering the side the line was last seen on); invalid messages and messages whose seq
is not above the last one accepted on their topic (replays) are dropped and counted. Liveliness ``mav/<id>/alive/*``:
logged; a detector that comes back (restarted) has its streams accepted from seq 0 again.
Publishes: ``cmd_vel`` (VelocityCommand) once per Direction, as soon as it is decoded, with the Direction's
``frame_seq`` and ``stamp_ns`` (with the proportional policy, as soon as both the Direction and the LineDetection of
its frame are in, or ``line_wait_s`` after the Direction); ``request`` (FlightRequest LAND) once, when the control law
asks to land.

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


class NavigatorLoop:
    """Answers Directions with VelocityCommands, repeats them while directions stop, and forwards land requests."""

    def __init__(self, node: Node, settings: NavigatorSettings) -> None:
        self.settings = settings
        self.controller = Controller(settings)
        self.cmd_pub = node.publisher(topics.CMD_VEL)
        self.request_pub = node.publisher(topics.REQUEST)
        self.repeat_period_s = 1.0 / settings.repeat_rate_hz
        # The proportional policy steers by the line estimate of the same frame. Line and direction travel on two
        # topics whose relative order is not guaranteed, so a Direction that arrives before its LineDetection waits
        # for it (at most line_wait_s); answering with the previous frame's estimate instead would make a lockstep
        # run depend on thread timing.
        self.pair_with_line = settings.policy_kind in (Policy.PROPORTIONAL, Policy.PATH)
        self.latest_line: LineDetection | None = None
        self.waiting: Direction | None = None
        self.waiting_deadline_s = math.inf
        self.last_cmd: VelocityCommand | None = None
        self.last_direction_wall_s = 0.0
        self.next_repeat_wall_s = math.inf  # no repetition before the first Direction
        self.last_mode: Mode | None = None
        self._cmd_seq = 0
        self._request_seq = 0

    @property
    def next_wake_s(self) -> float:
        return min(self.next_repeat_wall_s, self.waiting_deadline_s)

    def on_direction(self, direction: Direction, now_s: float) -> None:
        if self.waiting is not None:
            self._answer(self.waiting)  # its line never came; the newer direction must not wait behind it
        line = self.latest_line
        if self.pair_with_line and (line is None or line.frame_seq < direction.frame_seq):
            self.waiting, self.waiting_deadline_s = direction, now_s + self.settings.line_wait_s
            return
        self._answer(direction)

    def on_line(self, line: LineDetection) -> None:
        self.latest_line = line
        if self.waiting is not None and line.frame_seq >= self.waiting.frame_seq:
            self._answer(self.waiting)

    def on_detector_gone(self, now_s: float) -> None:
        """The detector died: hover now (zero velocity from the next repeat, which is due at once)."""
        if self.last_cmd is not None:
            self.last_direction_wall_s = -math.inf
            self.next_repeat_wall_s = now_s

    def on_timer(self, now_s: float) -> None:
        if self.waiting is not None and now_s >= self.waiting_deadline_s:
            self._answer(self.waiting)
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

    def _answer(self, direction: Direction) -> None:
        self.waiting, self.waiting_deadline_s = None, math.inf
        output = self.controller.update(direction, self.latest_line)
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
