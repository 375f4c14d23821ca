"""camera_sim's choice of commands and its token-driven failsafe, without Zenoh: a stub stands in for the node."""

from __future__ import annotations

import time
from collections.abc import Iterator
from types import SimpleNamespace

import pytest

from common import topics
from common.freshness import Presence, SequenceGuard
from common.messages import VelocityCommand
from common.node import InvalidCounter, Received
from common.track import load_track
from services.camera_sim.settings import SimSettings
from services.camera_sim import shell as shell_module
from services.camera_sim.shell import SimShell
from services.camera_sim.sim import FlightPhase, Simulation


class StubPublisher:
    has_subscribers = True

    def put(self, message: object) -> None:
        pass


class StubNode:
    """What SimShell uses of a Node, with no session: decode_new and presence_change as the real ones do them."""

    service = "camera_sim"
    vehicle_id = "mav0"
    running = True

    def __init__(self) -> None:
        self.invalid = InvalidCounter()
        self.sequences = SequenceGuard()
        self.presence = Presence("camera_sim")

    def subscribe(self, topic: topics.Topic, latest_only: bool = False) -> str:
        return topic.name

    def subscribe_liveliness(self, name: str, key_expr: str) -> str:
        return name

    def publisher(self, topic: topics.Topic) -> StubPublisher:
        return StubPublisher()

    def decode_new(self, topic: topics.Topic, received: Received) -> object:
        message = topic.message.decode(received.payload)
        if self.sequences.stale_reason(topic, message.seq) is not None:
            self.invalid.record(topic.name, ValueError("replayed"))
            return None
        return message

    def presence_change(self, received: Received):
        change = self.presence.update(received.key, received.payload == b"+")
        if change is not None and change.up:
            self.sequences.forget_publisher(change.service)
        return change


@pytest.fixture
def following() -> Iterator[tuple[SimShell, StubNode]]:
    settings = SimSettings(clock="realtime", width=16, height=16)
    sim = Simulation(load_track("env1"), settings)
    node = StubNode()
    shell = SimShell(node, settings, sim)  # type: ignore[arg-type]
    for service in ("detector", "navigator"):
        shell.handle(Received("alive", topics.alive_key("mav0", service), b"+", 0))
    while sim.phase != FlightPhase.FOLLOW:
        sim.step()
    shell.published_seq = 100
    try:
        yield shell, node
    finally:
        sim.close()


def command(seq: int, frame_seq: int, vx: float = 0.3) -> Received:
    message = VelocityCommand(seq, frame_seq, 0, vx, 0.0, 0.0, 0.0)
    return Received(topics.CMD_VEL.name, topics.CMD_VEL.key(), message.encode(), 0)


def test_only_answers_to_frames_between_the_last_answered_and_the_newest_are_used(following) -> None:
    shell, node = following
    shell.handle(command(0, 90))
    assert shell.last_command.frame_seq == 90 and shell.sim.command.vx_mps == pytest.approx(0.3)
    shell.handle(command(1, 90, vx=0.1))  # a repeat for the same frame: used
    assert shell.sim.command.vx_mps == pytest.approx(0.1)
    shell.handle(command(2, 80, vx=0.5))  # a straggler for an older frame
    shell.handle(command(3, 101, vx=0.5))  # a frame not published yet (another flight's)
    shell.handle(command(1, 95, vx=0.5))  # a replayed seq
    assert shell.sim.command.vx_mps == pytest.approx(0.1) and node.invalid.counts["cmd_vel"] == 3


def test_a_partner_going_away_is_a_hover_held_until_it_is_back(following) -> None:
    shell, node = following
    shell.handle(command(0, 90))
    shell.handle(Received("alive", topics.alive_key("mav0", "detector"), b"-", 0))
    assert shell.sim.phase == FlightPhase.HOVER
    shell.handle(command(1, 91))  # the navigator's repeats go on: not enough
    assert shell.sim.phase == FlightPhase.HOVER
    shell.handle(Received("alive", topics.alive_key("mav0", "detector"), b"+", 0))
    shell.handle(command(2, 92))
    assert shell.sim.phase == FlightPhase.FOLLOW
    shell.handle(Received("alive", topics.alive_key("mav0", "navigator"), b"-", 0))
    shell.handle(Received("alive", topics.alive_key("mav0", "navigator"), b"+", 0))
    shell.handle(command(0, 93))  # the restarted navigator counts from 0 again
    assert shell.sim.phase == FlightPhase.FOLLOW and shell.last_command.frame_seq == 93


def test_realtime_waits_its_settle_after_each_frame_it_publishes(following, monkeypatch) -> None:
    shell, node = following
    # The shell's clock only moves when it drains its inbox (as a real drain takes until its deadline), so the wait
    # after each publish is read exactly, however the machine is loaded.
    now = [time.monotonic()]
    monkeypatch.setattr(shell_module, "time", SimpleNamespace(monotonic=lambda: now[0]))
    waits: list[tuple[str, float]] = []

    def drain_until(deadline_s: float) -> None:
        waits.append(("drain", deadline_s - now[0]))
        now[0] = max(now[0], deadline_s)

    def publish(frame: object) -> None:
        waits.append(("publish", 0.0))
        if sum(kind == "publish" for kind, _ in waits) == 3:
            node.running = False

    monkeypatch.setattr(shell, "drain_until", drain_until)
    monkeypatch.setattr(shell, "publish", publish)
    shell._wall_start_s, shell._sim_start_s = now[0], shell.sim.time_s
    shell.run_realtime()
    settle = shell.settings.realtime_settle_s
    assert settle > 0.0
    after = [waits[i + 1] for i, (kind, _) in enumerate(waits) if kind == "publish"]
    assert len(after) == 3
    assert all(kind == "drain" and wait == pytest.approx(settle) for kind, wait in after), waits


@pytest.mark.parametrize("settle_s", [-0.001, 1.0 / 30.0])
def test_the_settle_must_fit_in_a_frame(settle_s: float) -> None:
    with pytest.raises(ValueError, match="realtime_settle_s"):
        SimSettings(realtime_settle_s=settle_s).check_ranges()
