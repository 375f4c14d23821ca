"""The detector's shell over two real Zenoh sessions on loopback (peer mode, explicit endpoints, no multicast)."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from common import topics
from common.messages import CameraImage, Command, Direction, LineDetection
from common.node import Node
from detector_frames import image_line
from services.detector import shell
from services.detector.settings import DetectorSettings
from support.zenoh_sessions import loopback_nodes

REPO = Path(__file__).resolve().parents[3]
FRAME_NS = 33_333_333
ANSWER_TIMEOUT_S = 5.0


@dataclass
class Harness:
    """The detector running in a thread on one session; ``camera`` is the test's own session (the simulator)."""

    detector: Node
    camera: Node
    thread: threading.Thread
    pending: dict[int, dict[type, LineDetection | Direction]] = field(default_factory=dict)  # by frame_seq

    def send(self, frame_seq: int, image: np.ndarray, lockstep: bool = False) -> None:
        self.camera.publisher(topics.CAMERA_IMAGE).put(
            CameraImage.from_array(frame_seq, frame_seq * FRAME_NS, image, 70.0, 70.0, lockstep=lockstep))

    def answers(self, frame_seq: int, timeout_s: float = ANSWER_TIMEOUT_S) -> tuple[LineDetection, Direction]:
        """The LINE and DIRECTION messages for ``frame_seq``: older answers are skipped, newer ones kept for later
        (the two topics' relative order is not guaranteed: frame N's direction may come after N+1's line)."""
        deadline = time.monotonic() + timeout_s
        while not self._both(frame_seq) and (remaining := deadline - time.monotonic()) > 0:
            received = self.camera.inbox.get(timeout_s=remaining)
            if received is None:
                continue
            message = self.camera.decode(topics.BY_NAME[received.name], received)
            if isinstance(message, (LineDetection, Direction)) and message.frame_seq >= frame_seq:
                self.pending.setdefault(message.frame_seq, {})[type(message)] = message
        if not self._both(frame_seq):
            raise AssertionError(f"no line and direction for frame {frame_seq} within {timeout_s} s")
        answers = self.pending.pop(frame_seq)
        return answers[LineDetection], answers[Direction]

    def _both(self, frame_seq: int) -> bool:
        return len(self.pending.get(frame_seq, {})) == 2


@pytest.fixture
def harness() -> Iterator[Harness]:
    with loopback_nodes("detector", "camera_sim") as (detector, camera):
        camera.subscribe(topics.LINE)
        camera.subscribe(topics.DIRECTION)
        thread = threading.Thread(target=shell.run, args=(detector, DetectorSettings()), daemon=True)
        thread.start()
        harness = Harness(detector, camera, thread)
        _wait_until_connected(harness)
        try:
            yield harness
        finally:
            detector.stop()
            thread.join(5.0)
    assert not thread.is_alive(), "the detector did not stop"


def _wait_until_connected(harness: Harness) -> None:
    """Send frame 0 until its answer comes back: both sessions and all declarations are then in place."""
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        harness.send(0, image_line(0, 0, 25))
        try:
            harness.answers(0, timeout_s=0.2)
            return
        except AssertionError:
            continue
    raise AssertionError("no answer to frame 0 within 10 s")


def test_each_frame_is_answered_with_its_line_and_direction(harness: Harness) -> None:
    cases = [(-90, Command.LEFT), (0, Command.FORWARD), (90, Command.RIGHT)]
    frames_per_case = 3  # the Kalman filter needs a couple of frames to settle after the line jumps 90 px
    for case, (offset_px, expected) in enumerate(cases):
        for repeat in range(frames_per_case):
            frame_seq = 1 + case * frames_per_case + repeat
            harness.send(frame_seq, image_line(offset_px, 0, 25))
            line, direction = harness.answers(frame_seq)
        assert line.stamp_ns == direction.stamp_ns == frame_seq * FRAME_NS, "the frame's stamp is carried through"
        assert line.found and line.raw is not None and line.filtered is not None
        assert abs(line.raw[0] - (159.5 + offset_px)) < 8.0
        assert (line.width, line.height) == (320, 240) and line.segments > 0 and line.proc_ms > 0
        assert direction.command is expected, f"offset {offset_px} px: expected {expected}, got {direction.command}"
        assert line.seq == direction.seq


def test_blank_frames_lead_to_search(harness: Harness) -> None:
    blank = np.full((240, 320, 3), 178, np.uint8)
    settings = DetectorSettings()
    said = []
    for frame_seq in range(1, settings.max_predict_frames + 3):
        harness.send(frame_seq, blank)
        line, direction = harness.answers(frame_seq)
        said.append(direction.command)
        assert line.raw is None
    assert said[-1] is Command.SEARCH and not line.found and line.filtered is None


def test_a_burst_is_worked_latest_first_without_a_backlog(harness: Harness) -> None:
    last = 40
    for frame_seq in range(1, last + 1):
        harness.send(frame_seq, image_line(0, 0, 25))
    line, _ = harness.answers(last)  # the newest frame is always answered
    assert line.frame_seq == last


def test_lockstep_frames_two_in_flight_are_each_answered_in_order(harness: Harness) -> None:
    """At most two lockstep frames are in flight (camera_sim sends N+1 before N is answered, N+2 only once N is).
    Sent in pairs back to back, the second is often there before the loop has looked at the first: neither may be
    skipped (without the flag the first of a pair is dropped whenever the second is already there)."""
    answered = []
    for first in range(1, 41, 2):
        harness.send(first, image_line(0, 0, 25), lockstep=True)
        harness.send(first + 1, image_line(0, 0, 25), lockstep=True)
        answered += [harness.answers(first)[0].frame_seq, harness.answers(first + 1)[0].frame_seq]
    assert answered == list(range(1, 41))


def test_an_invalid_frame_is_counted_and_the_detector_goes_on(harness: Harness) -> None:
    assert harness.camera.session is not None
    harness.camera.session.put(topics.CAMERA_IMAGE.key(), b"not a frame")
    # Wait for the detector to take it before sending a good frame: frames are latest-only, so a good frame sent
    # at once could replace the bad one unseen.
    deadline = time.monotonic() + ANSWER_TIMEOUT_S
    while harness.detector.invalid.counts[topics.CAMERA_IMAGE.name] == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert harness.detector.invalid.counts[topics.CAMERA_IMAGE.name] == 1
    harness.send(5, image_line(0, 0, 25))
    _, direction = harness.answers(5)
    assert direction.command is Command.FORWARD


def test_entry_point_refuses_a_bad_setting_with_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert shell.main(["--end-confirm-frames", "0"]) == 2
    assert "end_confirm_frames" in capsys.readouterr().err


def test_module_entry_point_lists_the_settings() -> None:
    done = subprocess.run([sys.executable, "-m", "services.detector", "--help"], cwd=REPO, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0 and "--hsv-lower" in done.stdout and "--end-row-frac" in done.stdout
