"""The navigator loop's ordering rules (pairing a Direction with its frame's line, repeats), with no Zenoh: the
loop only needs publishers, so a recording stand-in for the node is enough and the wall clock is passed in."""

from __future__ import annotations

from common import topics
from common.messages import Command, Direction, LineDetection, Message, VelocityCommand
from common.topics import Topic
from services.navigator.settings import NavigatorSettings
from services.navigator.shell import NavigatorLoop

FRAME_NS = 33_333_333
PROPORTIONAL = NavigatorSettings(policy="proportional", line_wait_s=0.02)


class RecordingPublisher:
    def __init__(self) -> None:
        self.sent: list[Message] = []

    def put(self, message: Message) -> None:
        self.sent.append(message)


class RecordingNode:
    """Stands in for common.node.Node: hands out one recording publisher per topic."""

    def __init__(self) -> None:
        self.publishers: dict[str, RecordingPublisher] = {}

    def publisher(self, topic: Topic) -> RecordingPublisher:
        return self.publishers.setdefault(topic.name, RecordingPublisher())

    @property
    def commands(self) -> list[VelocityCommand]:
        return self.publishers[topics.CMD_VEL.name].sent  # type: ignore[return-value]


def line_at(frame: int, cx_px: float) -> LineDetection:
    return LineDetection(frame, frame, frame * FRAME_NS, True, (cx_px, 120.0), (cx_px, 120.0), 0.0, 4, 320, 240, 1.0)


def direction(frame: int, command: Command = Command.RIGHT) -> Direction:
    return Direction(frame, frame, frame * FRAME_NS, command)


def make_loop(settings: NavigatorSettings = PROPORTIONAL) -> tuple[NavigatorLoop, RecordingNode]:
    node = RecordingNode()
    return NavigatorLoop(node, settings), node  # type: ignore[arg-type]


OFFSET_HALF_RIGHT_YAW = -0.5 * PROPORTIONAL.prop_offset_gain_rps  # a line at x = 240 of 320


def test_a_direction_that_arrives_before_its_line_waits_for_it() -> None:
    loop, node = make_loop()
    loop.on_line(line_at(0, 160.0))
    loop.on_direction(direction(1), now_s=10.0)
    assert node.commands == [], "frame 1 must not be answered with frame 0's line"
    loop.on_line(line_at(1, 240.0))
    assert [cmd.frame_seq for cmd in node.commands] == [1]
    assert node.commands[0].yaw_rate == OFFSET_HALF_RIGHT_YAW


def test_a_line_that_arrives_first_is_used_at_once() -> None:
    loop, node = make_loop()
    loop.on_line(line_at(1, 240.0))
    loop.on_direction(direction(1), now_s=10.0)
    assert [(cmd.frame_seq, cmd.yaw_rate) for cmd in node.commands] == [(1, OFFSET_HALF_RIGHT_YAW)]


def test_the_first_direction_waits_even_when_no_line_has_come_yet() -> None:
    loop, node = make_loop()
    loop.on_direction(direction(1), now_s=10.0)
    assert node.commands == []
    loop.on_line(line_at(1, 240.0))
    assert [(cmd.frame_seq, cmd.yaw_rate) for cmd in node.commands] == [(1, OFFSET_HALF_RIGHT_YAW)]


def test_a_line_that_never_comes_is_waited_for_line_wait_s_then_the_newest_line_is_used() -> None:
    loop, node = make_loop()
    loop.on_line(line_at(1, 240.0))
    loop.on_direction(direction(2), now_s=10.0)
    assert loop.next_wake_s == 10.0 + PROPORTIONAL.line_wait_s
    loop.on_timer(10.0 + PROPORTIONAL.line_wait_s / 2)
    assert node.commands == []
    loop.on_timer(10.0 + PROPORTIONAL.line_wait_s)
    assert [(cmd.frame_seq, cmd.yaw_rate) for cmd in node.commands] == [(2, OFFSET_HALF_RIGHT_YAW)]


def test_a_direction_whose_line_is_lost_is_answered_once_a_newer_line_shows_it() -> None:
    loop, node = make_loop()
    loop.on_line(line_at(0, 160.0))
    loop.on_direction(direction(1), now_s=10.0)
    loop.on_direction(direction(2), now_s=10.001)
    assert node.commands == [], "frame 1's line may still come: both wait, in frame order"
    loop.on_line(line_at(2, 240.0))  # lines come in frame order: frame 1's is lost
    assert [(cmd.frame_seq, cmd.yaw_rate) for cmd in node.commands] == [(1, 0.0), (2, OFFSET_HALF_RIGHT_YAW)], \
        "frame 1 with the newest older line (frame 0's, centred), frame 2 with its own"


def test_a_direction_waits_at_most_line_wait_s_even_with_newer_ones_behind_it() -> None:
    loop, node = make_loop()
    loop.on_line(line_at(0, 240.0))
    loop.on_direction(direction(1), now_s=10.0)
    loop.on_direction(direction(2), now_s=10.015)
    loop.on_timer(10.0 + PROPORTIONAL.line_wait_s)
    assert [cmd.frame_seq for cmd in node.commands] == [1], "frame 1 at its deadline, frame 2 still within its own"
    loop.on_timer(10.015 + PROPORTIONAL.line_wait_s)
    assert [(cmd.frame_seq, cmd.yaw_rate) for cmd in node.commands] == [(1, OFFSET_HALF_RIGHT_YAW),
                                                                       (2, OFFSET_HALF_RIGHT_YAW)]


def test_each_direction_gets_its_own_frames_line_when_lines_run_ahead() -> None:
    """Lockstep: frame N+1's line can come before N's Direction (two frames in flight, two topics)."""
    loop, node = make_loop()
    loop.on_line(line_at(1, 160.0))
    loop.on_line(line_at(2, 240.0))
    loop.on_direction(direction(1), now_s=10.0)
    loop.on_direction(direction(2), now_s=10.0)
    assert [(cmd.frame_seq, cmd.yaw_rate) for cmd in node.commands] == [(1, 0.0), (2, OFFSET_HALF_RIGHT_YAW)]


def test_frames_that_start_again_do_not_pair_with_the_old_streams_lines() -> None:
    loop, node = make_loop()
    for frame in range(5):
        loop.on_line(line_at(frame, 240.0))
        loop.on_direction(direction(frame), now_s=10.0 + frame * 0.033)
    loop.on_line(line_at(0, 160.0))  # camera_sim restarted: frame 0 again, its line first
    loop.on_direction(direction(0), now_s=11.0)
    loop.on_direction(direction(1), now_s=11.033)
    assert [cmd.frame_seq for cmd in node.commands] == [0, 1, 2, 3, 4, 0], "frame 1 waits for the new stream's line"
    assert node.commands[-1].yaw_rate == 0.0, "the new frame 0 with its own (centred) line"
    loop.on_line(line_at(1, 160.0))
    assert [cmd.frame_seq for cmd in node.commands][-1] == 1 and node.commands[-1].yaw_rate == 0.0


def test_the_paper_policy_never_waits_for_a_line() -> None:
    loop, node = make_loop(NavigatorSettings(policy="paper"))
    loop.on_direction(direction(1, Command.FORWARD), now_s=10.0)
    assert [(cmd.frame_seq, cmd.vx) for cmd in node.commands] == [(1, NavigatorSettings(policy="paper").effective_speed_mps)]
