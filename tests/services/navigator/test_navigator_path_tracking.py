"""The path-tracking law and its speed plan (pure: paths in the floor frame, no simulator), and the path policy
in the Controller: following, stopping over the end of the route, hovering, searching and landing."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from common.messages import Command, Direction, LineDetection
from services.navigator import path_tracking as pt
from services.navigator.control import RESUME_PATH_M, Controller, Mode
from services.navigator.settings import NavigatorSettings

PARAMS = pt.TrackingParams(max_speed_mps=1.0, lateral_accel_mps2=1.0, brake_accel_mps2=1.0)
FRAME_NS = 33_333_333


def straight(length_m: float, spacing_m: float = 0.05, y_m: float = 0.0) -> np.ndarray:
    x = np.arange(0.0, length_m + 1e-9, spacing_m)
    return np.column_stack([x, np.full_like(x, y_m)])


def arc(radius_m: float, length_m: float, spacing_m: float = 0.05) -> np.ndarray:
    """A left-turning arc from the origin along +x."""
    angles = np.arange(0.0, length_m + 1e-9, spacing_m) / radius_m
    return np.column_stack([radius_m * np.sin(angles), radius_m * (1.0 - np.cos(angles))])


def corner(before_m: float, after_m: float, turn_deg: float, spacing_m: float = 0.05) -> np.ndarray:
    heading = math.radians(turn_deg)
    first = straight(before_m, spacing_m)
    s = np.arange(spacing_m, after_m + 1e-9, spacing_m)
    second = first[-1] + np.column_stack([s * math.cos(heading), s * math.sin(heading)])
    return np.vstack([first, second])


def test_curvature_of_an_arc_is_one_over_its_radius() -> None:
    for radius in (0.3, 0.8, 2.0):
        kappa = pt.curvatures(arc(radius, 1.0), 0.1)
        assert np.allclose(kappa[2:-2], 1.0 / radius, rtol=0.02)
    assert np.allclose(pt.curvatures(straight(1.0), 0.1), 0.0)
    assert np.all(pt.curvatures(arc(0.5, 1.0)[:, [0, 1]] * [1, -1], 0.1)[2:-2] < 0)  # right turns are negative


def test_speed_plan_is_full_speed_on_a_straight_and_stops_at_the_last_point() -> None:
    plan = pt.speed_plan(straight(3.0), True, PARAMS)
    assert plan[0] == pytest.approx(1.0)
    assert plan[-1] == 0.0
    s = pt.arc_lengths(straight(3.0))
    # Never faster than it can stop within the path: v^2 <= 2 a (distance left).
    assert np.all(plan**2 <= 2.0 * PARAMS.brake_accel_mps2 * (s[-1] - s) + 1e-9)


def test_speed_plan_slows_into_tight_turns_by_the_lateral_acceleration_limit() -> None:
    path = np.vstack([straight(2.0), straight(2.0)[-1] + arc(0.25, 1.0)[1:]])
    plan = pt.speed_plan(np.vstack([path, path[-1] + straight(2.0)[1:] * [0, 0]]), False, PARAMS)
    in_turn = plan[45:55]
    assert np.all(in_turn <= math.sqrt(PARAMS.lateral_accel_mps2 * 0.25) * 1.05)
    assert plan[5] == pytest.approx(1.0)  # the straight before it, far enough back, is at full speed
    # Slowing down starts before the turn: the plan is below full speed some way before it.
    assert plan[35] < 1.0


def test_a_sharp_corner_is_taken_slowly() -> None:
    plan = pt.speed_plan(corner(2.0, 2.0, 90.0), True, PARAMS)
    at_corner = plan[40]
    assert at_corner <= 0.3


def test_tracking_a_straight_path_flies_along_it_and_corrects_the_offset() -> None:
    result = pt.track(straight(2.0, y_m=0.1), False, np.array([0.5, 0.0]), PARAMS)
    assert result.vx_mps > 0.4
    assert result.vy_mps > 0.1  # the path is 0.1 m to the left: slide left
    assert result.cross_track_m == pytest.approx(-0.1, abs=1e-6)
    assert abs(result.yaw_rate_rps) < 1e-6
    centred = pt.track(straight(2.0), False, np.array([0.5, 0.0]), PARAMS)
    assert abs(centred.vy_mps) < 1e-6 and centred.planned_speed_mps == pytest.approx(1.0, abs=0.01)


def test_tracking_turns_the_heading_toward_a_bend_ahead() -> None:
    left = pt.track(arc(0.8, 1.5), False, np.array([0.5, 0.0]), PARAMS)
    assert left.yaw_rate_rps > 0.1 and left.vy_mps > 0.0
    mirrored = arc(0.8, 1.5) * [1.0, -1.0]
    right = pt.track(mirrored, False, np.array([0.5, 0.0]), PARAMS)
    assert right.yaw_rate_rps == pytest.approx(-left.yaw_rate_rps) and right.vy_mps == pytest.approx(-left.vy_mps)


def test_over_the_end_of_the_route_it_stops_and_says_so() -> None:
    short = straight(0.02)
    near = pt.track(np.vstack([short, [[0.03, 0.0]]]), True, np.array([0.02, 0.0]), PARAMS)
    assert near.at_end and np.hypot(near.vx_mps, near.vy_mps) < 0.1
    far = pt.track(straight(1.0), True, np.array([0.3, 0.0]), PARAMS)
    assert not far.at_end
    open_end = pt.track(np.vstack([short, [[0.03, 0.0]]]), False, np.array([0.0, 0.0]), PARAMS)
    assert not open_end.at_end  # the known path ends there, but not the paint: no end of the route


# -- the path policy in the Controller ------------------------------------------------------------------------------


def line(frame: int, path: np.ndarray | None, end: str = "open", velocity=(0.5, 0.0),
         odom=(0.0, 0.0, 0.0)) -> LineDetection:
    return LineDetection(frame, frame, frame * FRAME_NS, path is not None, None, None, None, 0, 320, 240, 1.0,
                         path=None if path is None else tuple(map(tuple, path.tolist())),
                         path_end=None if path is None else end, odom_pose=odom, velocity_mps=velocity)


def step(controller: Controller, frame: int, message: LineDetection | None, command=Command.FORWARD):
    return controller.update(Direction(frame, frame, frame * FRAME_NS, command), message)


def test_path_policy_is_the_default_and_flies_at_half_a_metre_a_second() -> None:
    settings = NavigatorSettings()
    assert settings.policy == "path" and settings.effective_speed_mps == 0.5
    out = step(Controller(settings), 0, line(0, straight(2.0)))
    assert out.mode is Mode.FOLLOW and out.vx_mps == pytest.approx(0.5, abs=0.01)


def test_path_policy_ends_over_the_end_then_searches_and_lands() -> None:
    settings = dataclasses.replace(NavigatorSettings(), end_search_s=1.0)
    controller = Controller(settings)
    end = np.array([[0.0, 0.0], [0.02, 0.0]])
    out = step(controller, 0, line(0, end, "end", velocity=(0.0, 0.0), odom=(5.0, 2.0, 0.0)))
    assert out.mode is Mode.END_SEARCH
    outputs = [step(controller, k, line(k, None, velocity=(0.0, 0.0), odom=(5.0, 2.0, 0.0)), Command.SEARCH)
               for k in range(1, 40)]
    assert all(o.mode is Mode.END_SEARCH for o in outputs[:25])
    assert any(o.land_reason and "end of the line" in o.land_reason for o in outputs)
    # While searching it holds the end point (odometry): drifted 0.1 m past it, it flies back.
    controller = Controller(settings)
    step(controller, 0, line(0, end, "end", velocity=(0.0, 0.0), odom=(5.0, 2.0, 0.0)))
    back = step(controller, 1, line(1, None, odom=(5.12, 2.0, 0.0)), Command.SEARCH)
    assert back.vx_mps < -0.1 and back.yaw_rate_rps != 0.0


def test_path_policy_hovers_and_searches_without_a_path_then_lands() -> None:
    settings = dataclasses.replace(NavigatorSettings(), search_timeout_s=1.0)
    controller = Controller(settings)
    step(controller, 0, line(0, straight(1.0) + [0.0, 0.2]))  # the line seen to the left
    lost = step(controller, 1, line(1, None), Command.SEARCH)
    assert lost.mode is Mode.SEARCH and (lost.vx_mps, lost.vy_mps) == (0.0, 0.0) and lost.yaw_rate_rps > 0.0
    outputs = [step(controller, k, line(k, None), Command.SEARCH) for k in range(2, 40)]
    assert any(o.land_reason and "lost" in o.land_reason for o in outputs)


def test_path_policy_resumes_when_an_end_was_a_gap() -> None:
    controller = Controller(NavigatorSettings())
    step(controller, 0, line(0, np.array([[0.0, 0.0], [0.02, 0.0]]), "end", velocity=(0.0, 0.0)))
    assert controller.mode is Mode.END_SEARCH
    out = step(controller, 1, line(1, straight(1.0), "open", velocity=(0.0, 0.0)))
    assert out.mode is Mode.FOLLOW and out.vx_mps > 0.0


def test_path_policy_over_the_end_does_not_take_the_way_it_came_for_a_way_on() -> None:
    """Turning on the spot over the end of the route, the camera sees the line it came along: a path back over the
    way just flown does not resume following; one leading elsewhere (a gap taken for the end) does."""
    controller = Controller(NavigatorSettings())
    for k in range(40):  # flown along y = 0 from x = 0 to x = 2 (odometry), heading +x
        step(controller, k, line(k, straight(2.0 - 0.05 * k), odom=(0.05 * k, 0.0, 0.0)))
    step(controller, 40, line(40, np.array([[0.0, 0.0], [0.02, 0.0]]), "end", velocity=(0.0, 0.0),
                              odom=(2.0, 0.0, 0.0)))
    assert controller.mode is Mode.END_SEARCH
    # Yawed round by 150 degrees: the line it came along lies ahead in the floor frame.
    yaw = math.radians(150.0)
    back = np.array([[-d * math.cos(yaw), d * math.sin(yaw)] for d in np.arange(0.0, 1.0, 0.05)])
    out = step(controller, 41, line(41, back, "open", velocity=(0.0, 0.0), odom=(2.0, 0.0, yaw)))
    assert out.mode is Mode.END_SEARCH
    # A path leading elsewhere from the end (a gap taken for the end, the line going on round a corner): follow it.
    on = np.array([[-d * math.cos(yaw), -d * math.sin(yaw)] for d in np.arange(0.0, 1.0, 0.05)])
    out = step(controller, 42, line(42, on, "open", velocity=(0.0, 0.0), odom=(2.0, 0.0, yaw)))
    assert out.mode is Mode.FOLLOW


def test_path_policy_over_the_end_does_not_take_a_short_way_back_for_a_way_on() -> None:
    """The way it came seen from a few centimetres off the vehicle: the path reaches 0.33 m from the vehicle with
    only 0.29 m of its own length; it still runs back over the way just flown, so the search goes on."""
    controller = Controller(NavigatorSettings())
    for k in range(40):  # flown along y = 0 from x = 0 to x = 2 (odometry), heading +x
        step(controller, k, line(k, straight(2.0 - 0.05 * k), odom=(0.05 * k, 0.0, 0.0)))
    step(controller, 40, line(40, np.array([[0.0, 0.0], [0.02, 0.0]]), "end", velocity=(0.0, 0.0),
                              odom=(2.0, 0.0, 0.0)))
    yaw = math.radians(-160.0)  # yawed round while searching: the way back (-x) lies to the right, a little behind
    c, s = math.cos(yaw), math.sin(yaw)
    world = np.array([[2.0 - 0.04 - d, 0.0] for d in np.linspace(0.0, 0.29, 7)])
    back = np.array([[c * (x - 2.0) + s * y, -s * (x - 2.0) + c * y] for x, y in world])
    assert length_of(back) < RESUME_PATH_M < float(np.max(np.linalg.norm(back, axis=1)))
    out = step(controller, 41, line(41, back, "open", velocity=(0.0, 0.0), odom=(2.0, 0.0, yaw)))
    assert out.mode is Mode.END_SEARCH


def test_path_policy_over_the_end_does_not_resume_on_a_path_folded_to_and_fro() -> None:
    """Over the end of the route a path may fold to and fro within a few centimetres of the vehicle (the memory of
    the way in joined to the stub it sees while turning): 0.4 m long, it leads nowhere, so the search goes on; a
    path that gets 0.3 m away from the vehicle resumes following."""
    controller = Controller(NavigatorSettings())
    step(controller, 0, line(0, np.array([[0.0, 0.0], [0.02, 0.0]]), "end", velocity=(0.0, 0.0)))
    folded = np.array([[0.0, 0.02], [0.045, 0.025], [0.06, 0.055], [0.025, 0.08], [-0.005, 0.045], [0.045, 0.045],
                       [0.065, 0.06], [0.025, 0.08], [-0.02, 0.06], [-0.07, 0.06], [-0.08, 0.09]])
    assert length_of(folded) > 0.3
    out = step(controller, 1, line(1, folded, "open", velocity=(0.0, 0.0)))
    assert out.mode is Mode.END_SEARCH
    out = step(controller, 2, line(2, straight(0.35), "open", velocity=(0.0, 0.0)))
    assert out.mode is Mode.FOLLOW


def length_of(path: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
