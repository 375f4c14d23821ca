"""direction.py and the whole LineDetector: steering, SEARCH, and END only where the line really ends.

The flights render a sequence of frames as the vehicle moves over painted floors (``detector_frames``), 30 frames per
second of stamps, and check the command of every frame.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np
import pytest

from common.messages import Command
from common.track import load_track
from detector_frames import (
    BLUE,
    BROWN,
    GREY_DARK,
    RACK_GREY,
    RED,
    WHITE,
    YELLOW_ENV2,
    Floor,
    arc,
    image_line,
)
from services.detector import detection
from services.detector.direction import DirectionParams, DirectionState, decide, steer
from services.detector.pipeline import FrameResult, LineDetector
from services.detector.settings import DetectorSettings
from services.detector.tracking import TrackEstimate

SETTINGS = DetectorSettings()
FRAME_NS = 33_333_333
Pose = tuple[float, float, float]
Painter = Callable[[Floor], object]


def fly(paint: Painter, poses: Sequence[Pose], floor_rgb: Sequence[int] = (178, 178, 178),
        settings: DetectorSettings = SETTINGS) -> list[FrameResult]:
    """The detector's results for frames of ``paint`` seen from each pose in turn."""
    detector = LineDetector(settings)
    results = []
    for index, pose in enumerate(poses):
        floor = Floor(floor_rgb=floor_rgb, pose=pose)
        paint(floor)
        results.append(detector.process(floor.photograph(noise_std=2.0, seed=index), index, index * FRAME_NS))
    return results


def commands(results: Sequence[FrameResult]) -> str:
    """One letter per frame (F, L, R, S, E), easy to read in an assertion message."""
    return "".join(result.command.value[0].upper() for result in results)


def straight_ahead(x_from_m: float, x_to_m: float, step_m: float = 0.025) -> list[Pose]:
    return [(float(x), 0.0, 0.0) for x in np.arange(x_from_m, x_to_m, step_m)]


# --- the decision on its own -----------------------------------------------------------------------------------
def test_steer_against_the_dead_band() -> None:
    assert steer(160.0, 320, 0.1) is Command.FORWARD
    assert steer(160.0 - 0.09 * 320, 320, 0.1) is Command.FORWARD
    assert steer(160.0 - 0.11 * 320, 320, 0.1) is Command.LEFT  # line left of centre: yaw left
    assert steer(160.0 + 0.11 * 320, 320, 0.1) is Command.RIGHT


def _end_like_detection() -> detection.Detection:
    frame = np.full((240, 320, 3), 178, np.uint8)
    frame[150:, 150:175] = (0, 215, 255)
    return detection.detect(frame, SETTINGS.detection_params())


def test_end_needs_consecutive_frames_and_frames_without_a_detection_do_not_count() -> None:
    params = SETTINGS.direction_params()
    state = DirectionState()
    ending = _end_like_detection()
    nothing = detection.detect(np.full((240, 320, 3), 178, np.uint8), SETTINGS.detection_params())
    centred = detection.detect(image_line(0, 0, 25), SETTINGS.detection_params())
    tracked = TrackEstimate(True, (160.0, 200.0), (0.0, 0.0), True, 0)
    coasting = TrackEstimate(True, (160.0, 200.0), (0.0, 0.0), False, 1)
    lost = TrackEstimate(False, None, None, False, 0)

    said = [decide(tracked, ending, params, state) for _ in range(params.end_confirm_frames - 1)]
    assert Command.END not in said
    assert decide(coasting, nothing, params, state) is Command.FORWARD  # no evidence: the count waits
    assert decide(tracked, ending, params, state) is Command.END
    assert decide(coasting, nothing, params, state) is Command.END  # the end passing under the vehicle
    assert decide(tracked, centred, params, state) is Command.FORWARD  # a line going on takes END back
    assert decide(tracked, ending, params, state) is Command.FORWARD  # and the count starts again
    assert decide(lost, nothing, params, state) is Command.SEARCH
    assert state.end_frames == 0


# --- steering and SEARCH through the whole pipeline ---------------------------------------------------------------
@pytest.mark.parametrize(("lateral_m", "expected"), [(0.3, Command.LEFT), (0.0, Command.FORWARD),
                                                     (-0.3, Command.RIGHT)])
def test_line_offset_gives_the_direction(lateral_m: float, expected: Command) -> None:
    results = fly(lambda floor: floor.line([(-1.0, lateral_m), (3.0, lateral_m)]), [(0.0, 0.0, 0.0)] * 3)
    assert [r.command for r in results] == [expected] * 3


def test_line_angled_off_to_the_left_gives_left() -> None:
    # The vehicle on the line but yawed 30 degrees right of it: the line ahead lies to the left.
    results = fly(lambda floor: floor.line([(-1.0, 0.0), (3.0, 0.0)]), [(0.0, 0.0, -30.0)] * 3)
    assert results[-1].command is Command.LEFT


def test_blank_floor_is_search_after_the_predicted_frames() -> None:
    detector = LineDetector(SETTINGS)
    line = image_line(0, 0, 25)
    blank = np.full((240, 320, 3), 178, np.uint8)
    assert detector.process(line, 0, 0).command is Command.FORWARD
    predicted = [detector.process(blank, i, i * FRAME_NS) for i in range(1, SETTINGS.max_predict_frames + 1)]
    assert all(r.found and r.raw is None and r.command is Command.FORWARD for r in predicted)
    lost = detector.process(blank, 99, (SETTINGS.max_predict_frames + 1) * FRAME_NS)
    assert not lost.found and lost.filtered is None and lost.command is Command.SEARCH


def test_blank_floor_from_the_start_is_search() -> None:
    result = LineDetector(SETTINGS).process(np.full((240, 320, 3), 116, np.uint8), 0, 0)
    assert result.command is Command.SEARCH and not result.found


def test_line_message_carries_the_frame_and_the_result() -> None:
    result = LineDetector(SETTINGS).process(image_line(-60, 10, 25), 42, 1_000_000)
    message = result.line_message(7)
    assert (message.seq, message.frame_seq, message.stamp_ns) == (7, 42, 1_000_000)
    assert message.found and message.raw == pytest.approx(result.raw) and message.segments == result.segments
    assert (message.width, message.height) == (320, 240) and message.proc_ms > 0


# --- END only at a real end -------------------------------------------------------------------------------------
def _uturn(radius_m: float) -> Painter:
    return lambda floor: floor.line([(-1.0, radius_m), (1.0, radius_m)] + arc((1.0, 0.0), radius_m, 90, -90)
                                    + [(-1.0, -radius_m)])


NOT_AN_END: dict[str, tuple[Painter, list[Pose]]] = {
    "dashed 0.10 m, 0.30/0.15": (lambda f: f.line([(-1, 0), (4, 0)], 0.10, dash_m=(0.30, 0.15)),
                                 straight_ahead(0.0, 1.5)),
    "dashed 0.19 m, 0.30/0.15": (lambda f: f.line([(-1, 0), (4, 0)], 0.19, YELLOW_ENV2, dash_m=(0.30, 0.15)),
                                 straight_ahead(0.0, 1.5)),
    "short dashes 0.10/0.15": (lambda f: f.line([(-1, 0), (4, 0)], 0.10, dash_m=(0.10, 0.15)),
                               straight_ahead(0.0, 1.5)),
    "right-angle corner left": (lambda f: f.line([(-1, 0), (1, 0), (1, 3)]), straight_ahead(0.0, 1.3)),
    "right-angle corner right": (lambda f: f.line([(-1, 0), (1, 0), (1, -3)]), straight_ahead(0.0, 1.3)),
    "45-degree bend": (lambda f: f.line([(-1, 0), (1, 0), (3, 2)]), straight_ahead(0.0, 1.3)),
    "tight S-bend r 0.3 m": (lambda f: f.line([(-1, 0), (0.5, 0)] + arc((0.5, 0.3), 0.3, -90, 0)
                                              + arc((1.1, 0.3), 0.3, 180, 90) + [(4, 0.6)]),
                             straight_ahead(0.0, 1.5)),
    "crossing line": (lambda f: (f.line([(-1, 0), (4, 0)]), f.line([(1, -3), (1, 3)])), straight_ahead(0.0, 1.5)),
    "U-turn r 0.3 m": (_uturn(0.3), straight_ahead(0.0, 1.2)),
    "U-turn r 0.2 m": (_uturn(0.2), straight_ahead(0.0, 1.2)),
    "markings and boxes": (lambda f: (f.line([(-1, 0), (4, 0)]), f.line([(1, -3), (1, 3)], rgb=WHITE),
                                      f.rect((1.5, 0.4), (0.3, 0.6), 0, BLUE), f.line([(0.5, -1), (2, -0.2)], rgb=RED),
                                      f.rect((1.3, -0.5), (0.5, 0.5), 20, BROWN),
                                      f.rect((2, 0.7), (0.6, 1.5), 0, RACK_GREY)),
                           straight_ahead(0.0, 1.5)),
}


@pytest.mark.parametrize("name", list(NOT_AN_END))
def test_no_end_where_the_line_goes_on(name: str) -> None:
    paint, poses = NOT_AN_END[name]
    said = commands(fly(paint, poses))
    assert "E" not in said, f"{name}: {said}"


def test_corner_flown_while_turning_is_not_an_end() -> None:
    # Through a right-angle corner at (1, 0), yawing from 0 to 90 degrees over the last 0.4 m before it.
    poses = [(x, 0.0, 90.0 * min(1.0, max(0.0, (x - 0.6) / 0.4))) for x in np.arange(0.0, 1.0, 0.025)]
    poses += [(1.0, y, 90.0) for y in np.arange(0.0, 1.0, 0.025)]
    said = commands(fly(lambda f: f.line([(-1, 0), (1, 0), (1, 3)]), poses))
    assert "E" not in said, said


ENDS: dict[str, Painter] = {
    "solid": lambda f: f.line([(-1, 0), (1.2, 0)]),
    "dashed": lambda f: f.line([(-1, 0), (1.2, 0)], dash_m=(0.30, 0.15)),
    "wide on dark floor": lambda f: f.line([(-1, 0), (1.2, 0)], 0.19, YELLOW_ENV2),
    "among markings": lambda f: (f.line([(-1, 0), (1.2, 0)]), f.line([(1.5, -3), (1.5, 3)], rgb=WHITE),
                                 f.rect((1.1, 0.4), (0.3, 0.3), 0, BLUE)),
}


@pytest.mark.parametrize("name", list(ENDS))
def test_end_is_said_when_the_line_runs_out_ahead(name: str) -> None:
    end_x_m = 1.2
    poses = straight_ahead(0.0, 1.4)
    results = fly(ENDS[name], poses, floor_rgb=GREY_DARK if "dark" in name else (178, 178, 178))
    said = commands(results)
    assert "E" in said, f"{name}: {said}"
    first = said.index("E")
    distance_m = end_x_m - poses[first][0]
    # The end is at most about 0.36 m ahead (the image's middle row) when it starts to look like one, and END
    # follows end_confirm_frames later; it must come before the vehicle has passed the end.
    assert 0.0 < distance_m <= 0.4, f"{name}: END with the end {distance_m:.2f} m ahead: {said}"
    assert "F" not in said[first:] and "L" not in said[first:] and "R" not in said[first:], said


def test_a_glitch_frame_does_not_make_an_end() -> None:
    # One frame in which glare hides all but the bottom of the line, among normal frames.
    detector = LineDetector(SETTINGS)
    normal = Floor().line([(-1, 0), (3, 0)]).photograph()
    glare = normal.copy()
    glare[:150] = 230
    frames = [normal] * 5 + [glare] + [normal] * 5 + [glare] * (SETTINGS.end_confirm_frames - 1) + [normal]
    said = commands([detector.process(frame, i, i * FRAME_NS) for i, frame in enumerate(frames)])
    assert "E" not in said, said


def test_a_lone_yellow_patch_mid_image_is_not_an_end() -> None:
    patch = lambda f: f.rect((0.4, 0.0), (0.2, 0.1), 0, (255, 215, 0))  # noqa: E731 - a painter
    said = commands(fly(patch, [(0.0, 0.0, 0.0)] * 10))
    assert "E" not in said, said


# --- the two warehouses of the paper, flown along their routes ----------------------------------------------------
def _route_flight(world: str, lateral_m: float, yaw_noise_deg: float, step_m: float = 0.05) -> tuple[str, float]:
    """Commands along a whole route (heading towards a point 0.3 m ahead, offset and yaw noise), and the route
    length."""
    track = load_track(world)
    route = track.route
    rng = np.random.default_rng(3)
    poses = []
    for s in np.arange(0.0, route.length_m, step_m):
        here, ahead = route.point_at(s), route.point_at(s + 0.3)
        heading = math.atan2(ahead[1] - here[1], ahead[0] - here[0])
        poses.append((here[0] - lateral_m * math.sin(heading), here[1] + lateral_m * math.cos(heading),
                      math.degrees(heading) + rng.normal(0.0, yaw_noise_deg)))

    strokes = [(np.vstack([line.points, line.points[:1]]) if line.closed else line.points, line)
               for line in track.lines]

    def paint(floor: Floor) -> None:
        for points, line in strokes:
            floor.line(points, line.width_m, line.rgb, line.dash_m)
        for obstacle in track.obstacles:
            floor.rect(obstacle.center, obstacle.size[:2], obstacle.yaw_deg,
                       BROWN if obstacle.kind == "box" else RACK_GREY)

    return commands(fly(paint, poses, floor_rgb=track.floor_rgb)), route.length_m


def test_env2_loop_never_ends() -> None:
    said, _ = _route_flight("env2", lateral_m=0.12, yaw_noise_deg=8.0)
    assert "E" not in said and "S" not in said, said


def test_env1_ends_only_at_its_end() -> None:
    step_m = 0.05
    said, length_m = _route_flight("env1", lateral_m=-0.12, yaw_noise_deg=8.0, step_m=step_m)
    assert "S" not in said, said
    assert "E" in said, said
    remaining_m = length_m - said.index("E") * step_m
    assert remaining_m <= 0.5, f"END with {remaining_m:.2f} m of route left: {said}"


def test_direction_parameters_are_checked() -> None:
    good = dataclasses.asdict(SETTINGS.direction_params())
    for bad in ({"dead_band_frac": 0.5}, {"dead_band_frac": 0.0}, {"end_row_frac": 1.0},
                {"end_entry_row_frac": 0.4}, {"end_confirm_frames": 0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            DirectionParams(**{**good, **bad})
