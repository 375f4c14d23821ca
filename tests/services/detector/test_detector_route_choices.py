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


# --- Which branching points use up the route plan, and which ways may be taken (a vehicle at the origin, heading +x)

AT_ORIGIN = CapturePose(1.0, x_m=0.0, y_m=0.0, yaw_rad=0.0)
SEEN_VIEW = BirdsEye(np.zeros((300, 300), bool), np.ones((300, 300), bool), 2.0, 1.5, 0.01)  # x -1..2 m, y -1.5..1.5 m


def planned_chooser(*plan: str) -> BranchChooser:
    chooser = BranchChooser(RouteParams(route_plan=plan, spacing_m=0.05, straight_deg=20.0, decide_margin_m=0.12,
                                        min_branch_m=0.15))
    chooser.move_to(Frame2D(AT_ORIGIN), True)
    return chooser


def way(angle_deg: float, length_m: float = 0.3, incoming_deg: float = 0.0) -> Branch:
    """A way on at ``angle_deg`` from the way in (+ = left), ``length_m`` of it in view, ending inside the view."""
    return Branch(math.radians(incoming_deg + angle_deg), math.radians(angle_deg), length_m, False)


def point(x_m: float, *ways: Branch, y_m: float = 0.0, incoming_deg: float = 0.0) -> BranchingPoint:
    return BranchingPoint(np.array([x_m, y_m]), math.radians(incoming_deg), ways)


def choose(chooser: BranchChooser, at: BranchingPoint, decisions: list, remembered: np.ndarray | None = None,
           width_m: float | None = None) -> int | None:
    return chooser.choose(at, Frame2D(AT_ORIGIN), SEEN_VIEW, 1, decisions, remembered, width_m)


def test_a_real_fork_uses_up_a_plan_entry() -> None:
    chooser, decisions = planned_chooser("left", "right"), []
    assert choose(chooser, point(0.6, way(-30.0), way(30.0)), decisions) == 1  # left
    assert chooser.count == 1 and [d.choice for d in decisions] == ["left"]
    # ... and a T's arms
    assert choose(chooser, point(0.6, way(90.0), way(-90.0), y_m=0.9), decisions) == 1  # right
    assert [d.choice for d in decisions] == ["left", "right"]


def test_false_branching_points_of_dashed_paint_use_up_no_plan_entry() -> None:
    """A stub of a few centimetres turning back beside the line, or a second way a few degrees beside the first
    (measured at dash-gap joins of dashed loops: 160-177 degrees and 4-11 cm; 2-11 degrees apart)."""
    chooser, decisions = planned_chooser("left"), []
    assert choose(chooser, point(0.6, way(170.0, 0.08), way(5.0)), decisions) == 1  # on along the line
    assert choose(chooser, point(0.6, way(16.0, 0.06), way(10.0, 0.38), y_m=0.5), decisions) == 1  # the straighter
    assert chooser.count == 0 and decisions == []
    # The plan's entry is still there for the fork that comes next.
    assert choose(chooser, point(0.7, way(-30.0), way(30.0), y_m=-0.5), decisions) == 1
    assert [d.choice for d in decisions] == ["left"]


def test_a_long_way_back_still_offers_a_choice() -> None:
    """A line that merges from behind is a branching point of the plan (a way back that is long, not a stub)."""
    chooser, decisions = planned_chooser("straight"), []
    choose(chooser, point(0.6, way(150.0, 0.4), way(0.0)), decisions)
    assert [d.choice for d in decisions] == ["straight"]


def test_a_node_beside_a_fork_just_decided_is_that_fork() -> None:
    """In dashed paint a slowly parting Y splits into nodes a few centimetres apart, and a trace may come to the next
    one from the other branch (incoming 60 degrees off, beyond the 50 of a match): within JUNCTION_PASS_M and soon
    after, it is the same place."""
    chooser, decisions = planned_chooser("left", "right"), []
    assert choose(chooser, point(0.6, way(-17.0), way(11.0)), decisions) == 1  # left: the way at +11 degrees
    beside = point(0.7, way(80.0, incoming_deg=-60.0), way(30.0, incoming_deg=-60.0), y_m=-0.05, incoming_deg=-60.0)
    # The way nearest the chosen one (world -60 + 80 = 20 degrees against 11 chosen; the other -30) ...
    assert choose(chooser, beside, decisions) == 0
    assert chooser.count == 1 and len(decisions) == 1  # ... and "right" is still the plan's next entry
    # Once the vehicle has flown on 2 m, a branching point there would be a new one (a loop back across the approach).
    chooser.move_to(Frame2D(CapturePose(1.0, x_m=1.0, y_m=0.0, yaw_rad=0.0)), True)
    chooser.move_to(Frame2D(CapturePose(1.0, x_m=2.0, y_m=0.0, yaw_rad=0.0)), True)
    assert choose(chooser, beside, decisions) == 1  # right: the right-most way (30 degrees)
    assert chooser.count == 2 and [d.choice for d in decisions] == ["left", "right"]


def test_a_way_back_over_the_path_flown_is_not_taken() -> None:
    """At the end of a bend whose way on the graph lacked (8 cm dashes at 1 m/s) a node had a stub and the bend just
    flown as its ways: with no straight way the default took the left-most, the bend back."""
    came = np.array([[-0.3, 0.0], [0.6, 0.0]])  # flown along +x up to the node at x = 0.6
    back = way(178.0, 0.32)
    at = point(0.6, way(-49.0, 0.06), back)
    assert choose(planned_chooser(), at, [], came, width_m=0.05) == 0
    assert choose(planned_chooser(), at, []) == 1  # without the path flown: as before
    # A sharp hairpin's other leg, where the vertex reads as a branching point, lies a line's width or more off the
    # leg flown (0.9-1.7 widths measured): it may be taken.
    hairpin_leg = Branch(math.radians(160.0), math.radians(160.0), 0.8, False)  # 0.15 m on: 5.1 cm (1.03 widths) off
    assert choose(planned_chooser("left"), point(0.6, way(-5.0, 0.05), hairpin_leg), [], came, width_m=0.05) == 1
