"""The navigator's Zenoh shell: directions in, velocity commands (and one land request) out.

Subscribes: ``direction`` (Direction, FIFO), ``line`` (LineDetection, FIFO, the latest one kept for the
proportional policy and for remembering the side the line was last seen on).
Publishes: ``cmd_vel`` (VelocityCommand) once per Direction, as soon as it is decoded, with the Direction's
``frame_seq`` and ``stamp_ns``; ``request`` (FlightRequest LAND) once, when the control law asks to land.

While no Direction arrives (wall clock), the last command is repeated every 1 / ``repeat_rate_hz`` seconds with its
own frame_seq, so camera_sim's realtime failsafe never fires; after ``silence_timeout_s`` the repetition is zero
velocity (hover) instead. Nothing is sent before the first Direction: in lockstep, a made-up answer could be taken for
the answer to frame 0.

Config keys (services/navigator/settings.py, defaults in default.yaml; env MAVLINE_NAVIGATOR_<KEY>, CLI --key):
policy, speed_mps, yaw_rate_rps, search_yaw_rate_rps, end_search_s, search_timeout_s, side_deadband,
prop_max_yaw_rate_rps, prop_offset_gain_rps, prop_angle_gain, prop_lateral_gain_mps,
prop_slowdown, line_max_age_s, repeat_rate_hz, silence_timeout_s; plus the connection flags of common/config.py.
See docs/navigator.md.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from pathlib import Path

from common import topics
from common.messages import Direction, FlightRequest, LineDetection, Request, VelocityCommand
from common.node import Node, service_main
from services.navigator.control import Controller, Mode, Output
from services.navigator.settings import NavigatorSettings

log = logging.getLogger(__name__)

DEFAULTS = Path(__file__).resolve().parent / "default.yaml"


def run(node: Node, settings: NavigatorSettings) -> int:
    controller = Controller(settings)
    directions = node.subscribe(topics.DIRECTION)
    lines = node.subscribe(topics.LINE)
    cmd_pub = node.publisher(topics.CMD_VEL)
    request_pub = node.publisher(topics.REQUEST)
    repeat_period_s = 1.0 / settings.repeat_rate_hz

    cmd_seq = 0
    request_seq = 0
    latest_line: LineDetection | None = None
    last_cmd: VelocityCommand | None = None
    last_direction_wall_s = 0.0
    next_repeat_wall_s = float("inf")  # no repetition before the first Direction
    last_mode: Mode | None = None

    while node.running:
        now_s = time.monotonic()
        received = node.inbox.get(timeout_s=max(0.0, min(next_repeat_wall_s - now_s, 0.5)))
        if received is not None and received.name == directions:
            direction = node.decode(topics.DIRECTION, received)
            if isinstance(direction, Direction):
                output = controller.update(direction, latest_line)
                last_cmd = _command(cmd_seq, direction.frame_seq, direction.stamp_ns, output)
                cmd_pub.put(last_cmd)  # first thing after the control law: this is the loop's hot path
                cmd_seq += 1
                last_direction_wall_s = time.monotonic()
                next_repeat_wall_s = last_direction_wall_s + repeat_period_s
                if output.mode != last_mode:
                    log.info("mode %s (frame %d, %s)", output.mode, direction.frame_seq, direction.command)
                    last_mode = output.mode
                if output.land_reason is not None:
                    request_pub.put(FlightRequest(request_seq, direction.stamp_ns, Request.LAND, output.land_reason))
                    request_seq += 1
                    log.info("asked to land: %s", output.land_reason)
        elif received is not None and received.name == lines:
            line = node.decode(topics.LINE, received)
            if isinstance(line, LineDetection):
                latest_line = line

        now_s = time.monotonic()
        if last_cmd is not None and now_s >= next_repeat_wall_s:
            if now_s - last_direction_wall_s > settings.silence_timeout_s:
                # The detector has gone quiet: hover rather than keep flying blind on an old command.
                last_cmd = VelocityCommand(cmd_seq, last_cmd.frame_seq, last_cmd.stamp_ns, 0.0, 0.0, 0.0, 0.0)
            else:
                last_cmd = dataclasses.replace(last_cmd, seq=cmd_seq)
            cmd_pub.put(last_cmd)
            cmd_seq += 1
            next_repeat_wall_s = now_s + repeat_period_s
    return 0


def _command(seq: int, frame_seq: int, stamp_ns: int, output: Output) -> VelocityCommand:
    return VelocityCommand(seq, frame_seq, stamp_ns, output.vx_mps, output.vy_mps, 0.0, output.yaw_rate_rps)


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("navigator", NavigatorSettings, run, argv, defaults_file=DEFAULTS,
                        description="Turns the detector's directions into velocity commands.")
