"""camera_sim's shell over real Zenoh sessions on loopback (peer mode, explicit endpoints, no multicast).

The test plays the navigator (and holds a detector token): it answers frames with cmd_vel and checks what the
simulator publishes and when.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import pytest

from camera_sim_helpers import yellow_mask
from common import topics
from common.messages import CameraImage, FlightRequest, Phase, Request, VehicleState, VelocityCommand
from common.node import Node, Publisher
from common.track import load_track
from services.camera_sim import shell
from services.camera_sim.settings import SimSettings
from services.camera_sim.sim import Simulation, VelocitySetpoint
from support.flight_waits import wait_for
from support.zenoh_sessions import loopback_nodes

FRAME_TIMEOUT_S = 60.0  # wall: a timeout for one frame (at load 45 five seconds were not enough)
SILENCE_S = 0.25  # long enough to see that nothing comes, well inside the lockstep timeout
LOCKSTEP = SimSettings(clock="lockstep", width=160, height=120, lockstep_timeout_s=0.6, end_state_hz=10.0,
                       render_process=False)
LOCKSTEP_RENDER_PROCESS = dataclasses.replace(LOCKSTEP, render_process=True)


def late_frames(caplog: pytest.LogCaptureFixture) -> list[str]:
    """camera_sim's log lines about frames whose answer did not come within the lockstep timeout."""
    return [r.getMessage() for r in caplog.records if r.getMessage().startswith("no cmd_vel for frame")]


@dataclass
class Navigator:
    """The test's side: one session subscribed to images and state, publishing cmd_vel and requests."""

    node: Node
    sim_node: Node
    thread: threading.Thread
    cmd_pub: Publisher
    cmd_seq: int = 0
    states: list[VehicleState] = field(default_factory=list)
    images: dict[int, CameraImage] = field(default_factory=dict)  # received, not yet paired with their state
    by_seq: dict[int, VehicleState] = field(default_factory=dict)  # likewise the states

    def next_frame(self, timeout_s: float = FRAME_TIMEOUT_S) -> tuple[CameraImage | None, VehicleState | None]:
        """The next camera frame and the state published with it (None, None if none within timeout_s).

        Frames and states are paired by seq, in order: a frame goes through shared memory and a state through the
        socket, so either may arrive first, and on a loaded machine a state can overtake its frame by several."""
        deadline = time.monotonic() + timeout_s
        while True:
            if self.images:
                seq = min(self.images)
                if seq in self.by_seq:
                    return self.images.pop(seq), self.by_seq.pop(seq)
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return None, None
            received = self.node.inbox.get(timeout_s=remaining)
            if received is None:
                continue
            if received.name == topics.CAMERA_IMAGE.name:
                image = self.node.decode(topics.CAMERA_IMAGE, received)
                self.images[image.seq] = image
            elif received.name == topics.STATE.name:
                state = self.node.decode(topics.STATE, received)
                self.states.append(state)
                self.by_seq[state.seq] = state

    def answer(self, frame_seq: int, vx: float = 0.0, yaw_rate: float = 0.0) -> None:
        self.cmd_pub.put(VelocityCommand(self.cmd_seq, frame_seq, 0, vx, 0.0, 0.0, yaw_rate))
        self.cmd_seq += 1


@pytest.fixture
def navigator(request: pytest.FixtureRequest) -> Iterator[Navigator]:
    settings: SimSettings = getattr(request, "param", LOCKSTEP)
    with loopback_nodes("camera_sim", "navigator", "detector") as (sim_node, nav_node, _detector):
        nav_node.subscribe(topics.CAMERA_IMAGE)
        nav_node.subscribe(topics.STATE)
        thread = threading.Thread(target=shell.run, args=(sim_node, settings), daemon=True)
        thread.start()
        try:
            yield Navigator(nav_node, sim_node, thread, nav_node.publisher(topics.CMD_VEL))
        finally:
            sim_node.stop()
            thread.join(10.0)
    assert not thread.is_alive(), "camera_sim did not stop"


@pytest.mark.parametrize("navigator", [LOCKSTEP, LOCKSTEP_RENDER_PROCESS], indirect=True,
                         ids=["render here", "render process"])
def test_lockstep_advances_only_as_frames_are_answered(navigator: Navigator, caplog) -> None:
    caplog.set_level(logging.INFO, logger="services.camera_sim.shell")
    commands: dict[int, VelocitySetpoint] = {}  # frame seq -> the command that answered it
    images: dict[int, np.ndarray] = {}  # frame seq -> the image on the wire
    land_after: int | None = None

    image, state = navigator.next_frame()
    assert image is not None and image.seq == 0 and image.stamp_ns == 0 and state.stamp_ns == 0
    assert (image.width, image.height, image.hfov_deg, image.pitch_deg) == (160, 120, 70.0, 70.0)
    assert state.phase == Phase.TAKEOFF and image.lockstep, "a lockstep frame says so (the detector never skips it)"
    images[0] = image.to_array()

    # Two frames in flight: frame 1 comes unanswered; frame 2 waits for the answer to frame 0.
    image, state = navigator.next_frame()
    assert image.seq == 1 and image.stamp_ns == 33_333_333
    images[1] = image.to_array()
    assert navigator.next_frame(SILENCE_S) == (None, None), "frame 2 must wait for the answer to frame 0"
    navigator.answer(0)
    commands[0] = VelocitySetpoint()
    image, state = navigator.next_frame()
    assert image.seq == 2 and not late_frames(caplog), "frame 2 was released by the answer to frame 0, not by the timeout"
    images[2] = image.to_array()
    # An answer for another frame (such as a navigator's repeat for an old one) does not count.
    navigator.answer(0)
    assert navigator.next_frame(SILENCE_S) == (None, None), "a stale cmd_vel must not release frame 3"
    navigator.answer(1)
    commands[1] = VelocitySetpoint()

    # Fly: on frame N, answer frame N - 1; forward once following, one frame left unanswered, then a land request.
    states = {}
    late_seq = None
    while True:
        image, state = navigator.next_frame()
        assert image is not None, f"no frame after {navigator.states[-1]}"
        seq = image.seq
        images[seq] = image.to_array()
        states[seq] = state
        if state.phase in (Phase.LANDED, Phase.CRASHED):
            break  # the frame that ended the flight: camera_sim waits for no more answers
        assert seq < 400, f"still {state.phase} after {seq} frames"
        answering = seq - 1
        flown = states.get(answering, state)
        if flown.phase == Phase.FOLLOW and late_seq is None:
            late_seq = answering + 20
        if answering == late_seq:
            t_late = time.monotonic()
            continue  # no answer: the simulator waits lockstep_timeout_s, then hovers until answered again
        if late_seq is not None and answering == late_seq + 1:
            assert seq == late_seq + 2 and time.monotonic() - t_late >= LOCKSTEP.lockstep_timeout_s * 0.9, \
                "the timeout was waited out before the frame after the late one's successor"
            assert state.phase == Phase.HOVER, f"the frame after a late one is flown in the failsafe hover: {state}"
        if late_seq is not None and answering == late_seq + 40:
            assert flown.position[0] > 0.3, f"flew forward while following: {flown}"
            navigator.node.publisher(topics.REQUEST).put(FlightRequest(0, flown.stamp_ns, Request.LAND, "test"))
            land_after = answering
            # The request is handled before the answer, so that both act from the next frame computed on.
            wait_for(lambda: any("-> landing (requested: test)" in r.getMessage() for r in caplog.records),
                     "camera_sim to take the land request", FRAME_TIMEOUT_S)
        vx = 0.4 if flown.phase == Phase.FOLLOW else 0.0
        navigator.answer(answering, vx=vx)
        commands[answering] = VelocitySetpoint(vx_mps=vx)
    # (No assertion on speed: other processes share the 2 cores; docs/camera_sim.md gives measured figures.)
    assert state.phase == Phase.LANDED, f"ended {state.phase}"
    assert [f"frame {late_seq} " in message for message in late_frames(caplog)] == [True], "the late frame was logged"

    # After the flight: no more frames, the final state a few times a second (end_state_hz of wall time: never
    # faster; slower only as much as a loaded machine delays a sleeping thread).
    after: list[tuple[int, VehicleState]] = []
    while len(after) < 5:
        received = navigator.node.inbox.get(timeout_s=FRAME_TIMEOUT_S)
        assert received is not None, f"no state within {FRAME_TIMEOUT_S} s once the flight was over"
        assert received.name == topics.STATE.name, "no camera frames once the flight is over"
        after.append((received.arrived_ns, navigator.node.decode(topics.STATE, received)))
    assert all(s.phase == Phase.LANDED for _, s in after)
    seqs = [s.seq for _, s in after]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "state seq keeps counting"
    period_s = (after[-1][0] - after[0][0]) / 1e9 / (len(after) - 1)
    assert 0.8 <= period_s * LOCKSTEP.end_state_hz <= 3.0, f"a final state every {period_s:.3f} s"

    # The same commands at the same frames, in the core alone, give the same flight bit for bit, and the same
    # pictures (also when the shell renders in a process of its own). The answer to frame N acts from frame N+1 on
    # (the simulator computes N+1 while N is being answered).
    replay = Simulation(load_track(LOCKSTEP.world), LOCKSTEP)
    replay.advance_to_next_frame()
    by_seq = {s.seq: s for s in navigator.states if s.seq <= image.seq}
    for seq in range(image.seq):
        frame = replay.advance_to_next_frame()  # frame seq + 1
        if seq == land_after:
            replay.request_land("test")
        if seq in commands:
            replay.set_command(commands[seq])
            replay.set_hover(False, "answered again")  # the failsafe ends with the first answer after a late frame
        else:  # a late frame keeps the last command and, while following, hovers from the next frame on
            replay.set_hover(True, "late frame")
        wire = by_seq[frame.seq]
        assert (wire.position, wire.velocity, wire.rpy, wire.phase.value) == (
            frame.state.position, frame.state.velocity, frame.state.rpy, frame.state.phase.value), f"frame {seq + 1}"
        if frame.seq in images:
            assert np.array_equal(images[frame.seq], frame.image_bgr), f"the image of frame {frame.seq}"
    assert len(images) > 100
    replay.close()


REALTIME = dataclasses.replace(LOCKSTEP, clock="realtime", altitude_m=0.5, failsafe_s=0.3)


@pytest.mark.parametrize("navigator", [REALTIME, dataclasses.replace(REALTIME, render_process=True)], indirect=True,
                         ids=["render here", "render process"])
def test_realtime_is_paced_by_the_wall_clock_and_hovers_without_commands(navigator: Navigator) -> None:
    image, state = navigator.next_frame()
    assert image is not None, f"no frame within {FRAME_TIMEOUT_S} s"
    arrivals, stamps = [time.monotonic()], [image.stamp_ns]
    phases = [state.phase]
    while len(arrivals) < 31:
        image, state = navigator.next_frame()
        arrivals.append(time.monotonic())
        stamps.append(image.stamp_ns)
        phases.append(state.phase)
    # Never ahead of the wall clock (it may fall behind when other processes load the CPU: then it slips): a second
    # of sim time takes at least about a second of wall time. Fitted over the 31 frames, so that the delivery delay
    # of any one frame (tens of ms on a loaded machine; the first one was the reference before) does not count.
    wall_per_sim = float(np.polyfit(np.array(stamps) / 1e9, np.array(arrivals), 1)[0])
    assert wall_per_sim > 0.9, f"{wall_per_sim:.2f} s of wall time per second of sim time: ahead of the wall clock"
    assert (stamps[-1] - stamps[0]) / 1e9 == pytest.approx(1.0, abs=0.01) and image.seq == 30, "every frame sent"

    # No cmd_vel at all: once following, the failsafe hovers; commands bring it back to FOLLOW.
    while state.phase in (Phase.TAKEOFF, Phase.FOLLOW):
        image, state = navigator.next_frame()
        assert image.stamp_ns < 6e9, f"still {state.phase} at {image.stamp_ns / 1e9:.1f} s"
    assert state.phase == Phase.HOVER
    for _ in range(10):
        image, state = navigator.next_frame()
        navigator.answer(image.seq, vx=0.2)
    assert state.phase == Phase.FOLLOW, "commands are back: following again"
    assert yellow_mask(image.to_array()).mean() > 0.03, "over the start of env1 the camera sees the line"


def test_a_bad_world_is_a_one_line_error(capsys) -> None:
    assert shell.main(["--world", "no-such-world"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-world" in err[0], err
    assert shell.main(["--world", "/nonexistent/track.json"]) == 2
