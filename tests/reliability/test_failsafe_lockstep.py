"""Lockstep: a hung detector (SIGSTOP: its token stays, only the answers stop) and a killed navigator mid-flight.

In lockstep the simulation waits for each frame's answer, so a silent partner stops sim time rather than letting the
vehicle fly on; but after ``lockstep_timeout_s`` it goes on, and it must not go on flying blind on the last command:
it hovers from the first timed-out frame, and follows again when answers come back. A dead navigator's token goes
away, which is a hover at once.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest

from common.messages import Phase

from .reliability_harness import Arrival, Flight, measure_hover, write_straight_track

pytestmark = pytest.mark.integration

TRACK_LENGTH_M = 2.6
LOCKSTEP_TIMEOUT_S = 0.5
STOPPED_S = 2.5  # well inside Zenoh's lease (10 s): the stopped detector still counts as present
FRAME_S = 1 / 30
DRIFT_LIMIT_M = 0.10
HOVER_WITHIN_FRAMES = 3  # of sim time: the frame being computed when it happened may still be flown as before


def frames_to_hover(flight: Flight, event_s: float, timeout_s: float = 10.0) -> tuple[int, float]:
    """Frames of sim time (and wall seconds) from the last state before ``event_s`` to the first HOVER state.

    In lockstep, wall time says little: the simulation waits for the missing answers, up to lockstep_timeout_s per
    frame, and the vehicle does not move meanwhile."""
    deadline = time.monotonic() + timeout_s
    first: Arrival | None = None
    while first is None and time.monotonic() < deadline:
        first = next((a for a in flight.states() if a.wall_s > event_s and a.message.phase == Phase.HOVER), None)
        time.sleep(0.05)
    assert first is not None, f"no hover within {timeout_s} s\n{flight.all_logs()}"
    last_before = [a for a in flight.states() if a.wall_s <= event_s][-1]
    frames = round((first.message.stamp_ns - last_before.message.stamp_ns) / 1e9 / FRAME_S)
    return frames, first.wall_s - event_s


def test_hung_detector_and_dead_navigator_in_lockstep(flight: Flight, tmp_path: Path) -> None:
    track = write_straight_track(tmp_path / "straight.json", TRACK_LENGTH_M)
    navigator_args = ("--end-search-s", "1")
    flight.start("camera_sim", "--world", str(track), "--clock", "lockstep",
                 "--lockstep-timeout-s", str(LOCKSTEP_TIMEOUT_S))
    flight.start("detector")
    flight.start("navigator", *navigator_args)
    monitor = flight.start("monitor", "--world", str(track), "--run-dir", str(tmp_path / "run"), "--report", "false",
                           "--record-mcap", "false")
    flight.wait_until(lambda s: s.phase == Phase.FOLLOW and s.position[0] > 0.5, 60.0, "following past 0.5 m")

    # The detector hangs: frames time out one by one; the first one while following is a hover.
    stop_s = flight.kill("detector", signal.SIGSTOP)
    hover_frames, hover_wall_s = frames_to_hover(flight, stop_s)
    time.sleep(max(0.0, stop_s + STOPPED_S - time.monotonic()))
    flight.processes["detector"].send_signal(signal.SIGCONT)
    hang = measure_hover(flight.states(), stop_s, stop_s + STOPPED_S)
    print(f"detector hung: first HOVER state {hover_frames} frame(s) of sim time after the last state before the "
          f"stop ({hover_wall_s:.2f} s of wall time); excursion {hang.excursion_m:.3f} m")
    assert hover_frames <= HOVER_WITHIN_FRAMES, f"hover came {hover_frames} frames after the detector stopped"
    assert hang.excursion_m < DRIFT_LIMIT_M, f"moved {hang.excursion_m:.3f} m while the detector was stopped"
    flight.wait_until(lambda s: s.phase == Phase.FOLLOW, 30.0, "following again after SIGCONT")

    # The navigator dies: its token goes, the hover is at once; started again, it takes over.
    resumed_x = flight.last_state().position[0]
    flight.wait_until(lambda s: s.position[0] > resumed_x + 0.3, 30.0, "following on")
    kill_s = flight.kill("navigator", signal.SIGKILL)
    hover_frames, hover_wall_s = frames_to_hover(flight, kill_s)
    time.sleep(1.0)
    dead = measure_hover(flight.states(), kill_s, time.monotonic())
    print(f"navigator killed: first HOVER state {hover_frames} frame(s) of sim time later ({hover_wall_s:.2f} s of "
          f"wall time); excursion {dead.excursion_m:.3f} m")
    assert hover_frames <= HOVER_WITHIN_FRAMES, f"hover came {hover_frames} frames after the navigator died"
    assert dead.excursion_m < DRIFT_LIMIT_M
    flight.start("navigator", *navigator_args)

    end = flight.wait_for_landing(120.0)
    assert end.phase == Phase.LANDED and end.position[0] >= TRACK_LENGTH_M - 0.5, f"ended {end}\n{flight.all_logs()}"
    assert monitor.wait(30) == 0, flight.log_text("monitor")[-3000:]
    sim_log = flight.log_text("camera_sim")
    assert "late frame" in sim_log and "-> hover" in sim_log and "failsafe over" in sim_log, sim_log[-3000:]
