"""A choice made at a branching point holds in later frames (services/detector/route.py): a path that goes on from a
known branching point along a branch not taken is told apart from one along the chosen way, and a known branching
point does not follow a node that matches it from further off than a node's jitter."""

from __future__ import annotations

import math

import numpy as np

from services.detector.floor import BirdsEye, CapturePose
from services.detector.path import Branch, BranchingPoint
from services.detector.route import BranchChooser, Frame2D, Junction, RouteParams

FORK = np.array([2.0, 1.0])  # the known branching point, odometry frame (m)
STRAIGHT, BRANCH = math.radians(90.0), math.radians(120.0)  # chosen way and the branch not taken, odometry frame


def chooser_with_a_fork() -> BranchChooser:
    chooser = BranchChooser(RouteParams(route_plan=("straight",), spacing_m=0.05, straight_deg=20.0,
                                        decide_margin_m=0.12, min_branch_m=0.15))
    chooser.junctions.append(Junction(FORK.copy(), STRAIGHT, STRAIGHT, "straight", 1, 0, (BRANCH,)))
    return chooser


def vehicle_below(distance_m: float) -> Frame2D:
    """The vehicle heading along the chosen way (+y), ``distance_m`` short of the fork."""
    return Frame2D(CapturePose(1.0, x_m=FORK[0], y_m=FORK[1] - distance_m, yaw_rad=STRAIGHT))


def path_through_the_fork(frame: Frame2D, heading_rad: float, before_m: float = 0.4, after_m: float = 0.5,
                          offset_m: float = 0.0) -> np.ndarray:
    """A polyline (floor frame) up to the fork along the chosen way, then on at ``heading_rad`` (odometry frame); with
    ``offset_m`` the whole path is moved to the side of the fork."""
    up = np.array([math.cos(STRAIGHT), math.sin(STRAIGHT)])
    on = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    side = np.array([-up[1], up[0]])
    world = [FORK - up * s + side * offset_m for s in np.arange(before_m, 0.0, -0.05)]
    world += [FORK + on * s + side * offset_m for s in np.arange(0.0, after_m + 1e-9, 0.05)]
    return frame.to_floor(np.array(world))


def test_a_path_on_along_the_chosen_way_keeps_to_the_choice() -> None:
    frame = vehicle_below(0.4)
    assert not chooser_with_a_fork().leaves_against_a_choice(path_through_the_fork(frame, STRAIGHT), frame)


def test_a_path_on_along_the_branch_not_taken_goes_against_the_choice() -> None:
    frame = vehicle_below(0.4)
    assert chooser_with_a_fork().leaves_against_a_choice(path_through_the_fork(frame, BRANCH), frame)
    # ... also when its trace starts on the branch beside the fork (0.1 m off it)
    assert chooser_with_a_fork().leaves_against_a_choice(path_through_the_fork(frame, BRANCH, offset_m=0.1), frame)


def test_a_path_that_does_not_pass_the_fork_is_not_judged_by_it() -> None:
    frame = vehicle_below(0.4)
    assert not chooser_with_a_fork().leaves_against_a_choice(path_through_the_fork(frame, BRANCH, offset_m=0.3), frame)
    # ... nor one with too little of it beyond the fork to tell
    assert not chooser_with_a_fork().leaves_against_a_choice(path_through_the_fork(frame, BRANCH, after_m=0.05), frame)


def test_halfway_between_the_ways_is_not_against_the_choice() -> None:
    frame = vehicle_below(0.4)  # within the 10 degree margin of both: not told
    assert not chooser_with_a_fork().leaves_against_a_choice(path_through_the_fork(frame, 0.5 * (STRAIGHT + BRANCH)),
                                                             frame)


def test_a_path_ending_at_a_known_fork_is_told() -> None:
    frame = vehicle_below(0.4)
    chooser = chooser_with_a_fork()
    assert chooser.known_near(frame.to_floor(FORK + np.array([0.05, -0.05]))[0], frame)
    assert not chooser.known_near(frame.to_floor(FORK + np.array([0.0, -0.3]))[0], frame)


def node_at(frame: Frame2D, world: np.ndarray) -> BranchingPoint:
    """A branching point met at ``world`` (odometry frame) arriving along the chosen way, its two ways on."""
    incoming = STRAIGHT - frame.yaw
    ways = (Branch(BRANCH - frame.yaw, BRANCH - STRAIGHT, 0.3, False), Branch(incoming, 0.0, 0.3, False))
    return BranchingPoint(frame.to_floor(world)[0], incoming, ways)


def test_a_known_fork_follows_a_match_only_as_near_as_a_nodes_jitter() -> None:
    frame = vehicle_below(0.6)
    view = BirdsEye(np.zeros((10, 10), bool), np.ones((10, 10), bool), 1.0, 0.5, 0.01)
    chooser = chooser_with_a_fork()
    near = FORK + np.array([0.02, 0.0])
    assert chooser.choose(node_at(frame, near), frame, view, 1, []) == 1  # the chosen way
    assert np.allclose(chooser.junctions[0].position, 0.5 * (FORK + near))
    # A node 0.23 m up the branch matches it (within 0.3 m, arriving within 50 degrees) but does not move it there.
    before = chooser.junctions[0].position.copy()
    up_the_branch = before + 0.23 * np.array([math.cos(BRANCH), math.sin(BRANCH)])
    chooser.choose(node_at(frame, up_the_branch), frame, view, 2, [])
    assert np.allclose(chooser.junctions[0].position, before) and chooser.junctions[0].seen_ns == 2
    assert chooser.count == 0  # (the fixture's fork was not counted: nothing new was decided)
