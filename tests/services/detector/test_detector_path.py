"""The floor path and the branch choice, on frames rendered by camera_sim's own camera: the path lies on the paint,
from under the vehicle forward; it bridges dashes and stop bars; it ends where the paint ends; at a crossing or a
junction it takes the branch the route plan names (or straight, else left), and counts each branching point once."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
from skimage.morphology import skeletonize

from common.track import Route
from services.detector import floor
from services.detector.floor import BirdsEye
from services.detector.path import (BORDER_TRIM_CELLS, FREE, _arrival_heading, _closed_paint, _heading, _length,
                                    _painted, _piece_labels, _pieces, _radius_along, _smoothed, arc_lengths,
                                    build_graph, lower_quartile, median, norms, row_dots, row_gradient, skeleton,
                                    vector_length)
from services.detector.pipeline import Capture, LineDetector
from services.detector.settings import DetectorSettings

from rendered_frames import CAMERA, Scene, line, line_mask, to_world

FRAME_NS = 33_333_333
ON_PAINT_M = 0.025  # path points within this of the painted centreline
RED, WHITE = [200, 30, 30], [255, 255, 255]


def detector(plan: tuple[str, ...] = ()) -> LineDetector:
    return LineDetector(dataclasses.replace(DetectorSettings(), route_plan=plan))


def fly(scene: Scene, poses, plan: tuple[str, ...] = ()):
    """Process frames from ``poses`` (x, y, yaw[, z, roll, pitch]) in order; the results and the world paths."""
    det = detector(plan)
    results, paths = [], []
    for i, pose in enumerate(poses):
        x, y, yaw, z, roll, pitch = (*pose, 1.0, 0.0, 0.0)[:6] if len(pose) == 3 else pose
        image = scene.render(x, y, z, roll, pitch, yaw)
        capture = Capture(CAMERA, floor.CapturePose(z, roll, pitch, x, y, yaw, (0.0, 0.0)))
        result = det.process(image, i, i * FRAME_NS, capture)
        results.append(result)
        path = result.path
        if path is not None:
            c, s = math.cos(yaw), math.sin(yaw)
            path = path @ np.array([[c, s], [-s, c]]) + np.array([x, y])
        paths.append(path)
    return results, paths


def distances(points: np.ndarray, polyline) -> np.ndarray:
    route = Route(np.asarray(polyline, dtype=float), closed=False)
    return np.array([route.project(p)[1] for p in points])


def along(start, direction_deg: float, steps: int, step_m: float = 0.05):
    """Poses moving from ``start`` along a heading (deg), ``step_m`` a frame."""
    heading = math.radians(direction_deg)
    return [(start[0] + k * step_m * math.cos(heading), start[1] + k * step_m * math.sin(heading), heading)
            for k in range(steps)]


@pytest.fixture
def scene_of():
    scenes = []

    def make(*lines):
        scene = Scene(list(lines))
        scenes.append(scene)
        return scene

    yield make
    for scene in scenes:
        scene.close()


def test_straight_line_path_runs_from_under_the_vehicle_on_the_paint(scene_of) -> None:
    route = [[-3.0, 0.1], [3.0, -0.2]]
    results, paths = fly(scene_of(line(route, 0.10)), [(0.0, 0.0, 0.0)])
    path = paths[0]
    assert results[0].route.end == "open"  # it runs out of view
    assert np.all(distances(path, route) <= ON_PAINT_M)
    assert np.linalg.norm(results[0].path[0]) <= 0.12  # the first point is the one nearest under the vehicle
    assert results[0].path[-1][0] >= 0.9  # out to the far edge of the view
    assert np.all(np.diff(results[0].path[:, 0]) > 0)  # ordered forward


@pytest.mark.parametrize("roll, pitch", [(math.radians(20), 0.0), (0.0, math.radians(20)),
                                         (0.0, math.radians(-20)), (math.radians(-15), math.radians(15))])
def test_tilted_vehicle_sees_the_same_straight_path(scene_of, roll: float, pitch: float) -> None:
    route = [[-3.0, 0.0], [3.0, 0.0]]
    _, paths = fly(scene_of(line(route, 0.10)), [(0.0, 0.0, 0.0, 1.0, roll, pitch)])
    assert paths[0] is not None and len(paths[0]) >= 5
    assert np.all(distances(paths[0], route) <= ON_PAINT_M)


@pytest.mark.parametrize("turn_deg, reach_m", [(90, 0.05), (-90, 0.05), (135, 0.12)])
def test_sharp_corner_path_follows_the_paint(scene_of, turn_deg: float, reach_m: float) -> None:
    """The path goes round the corner on the paint; it turns within ``reach_m`` of the vertex (a skeleton turns
    inside a sharp corner: about 0.6 widths from the vertex at 135 degrees, a few centimetres off either leg)."""
    corner = np.array([0.5, 0.0])
    heading = math.radians(turn_deg)
    route = [[-3.0, 0.0], corner.tolist(), (corner + 1.5 * np.array([math.cos(heading), math.sin(heading)])).tolist()]
    _, paths = fly(scene_of(line(route, 0.10)), [(0.0, 0.0, 0.0)])
    path = paths[0]
    assert np.all(distances(path, route) <= 0.04)  # a sharp corner may be cut by a few centimetres
    assert np.linalg.norm(path - corner, axis=1).min() <= reach_m
    beyond = path[np.linalg.norm(path - corner, axis=1) > 0.2]
    outgoing = beyond[(beyond - corner) @ np.array([math.cos(heading), math.sin(heading)]) > 0.1]
    assert len(outgoing) >= 3, "the path goes on round the corner"


@pytest.mark.parametrize("width_m", [0.10, 0.19])
def test_end_of_the_line_is_seen_as_an_end(scene_of, width_m: float) -> None:
    route = [[-3.0, 0.0], [0.6, 0.0]]
    results, paths = fly(scene_of(line(route, width_m)), [(0.0, 0.0, 0.0)])
    assert results[0].route.end == "end"
    assert np.linalg.norm(paths[0][-1] - np.array(route[-1])) <= 0.03


@pytest.mark.parametrize("dash_m", [(0.30, 0.15), (0.10, 0.15), (0.20, 0.25)])
def test_dashes_are_bridged(scene_of, dash_m) -> None:
    route = [[-3.0, 0.0], [3.0, 0.3]]
    results, paths = fly(scene_of(line(route, 0.10, dash_m=dash_m)), [(0.0, 0.15, math.atan2(0.3, 6.0))])
    assert results[0].route.end == "open"
    assert results[0].path[-1][0] >= 0.75
    # Where a gap is crossed, the path joins the next dash where its skeleton starts (a little off its middle), and
    # a dash cut by the top of the view bends its skeleton's end: up to 4.5 cm there.
    assert np.all(distances(paths[0], route) <= 0.045)
    assert np.median(distances(paths[0], route)) <= 0.01


def test_a_stop_bar_across_the_line_and_white_lanes_beside_it_do_not_break_the_path(scene_of) -> None:
    route = [[-3.0, 0.0], [3.0, 0.0]]
    scene = scene_of(line(route, 0.10), line([[-3.0, 0.35], [3.0, 0.35]], 0.08, role="marking", rgb=WHITE),
                     line([[-3.0, -0.35], [3.0, -0.35]], 0.08, role="marking", rgb=WHITE),
                     line([[0.45, -0.4], [0.45, 0.4]], 0.15, role="marking", rgb=RED))  # painted over the route
    results, paths = fly(scene, [(0.0, 0.0, 0.0)])
    assert results[0].route.end == "open" and results[0].path[-1][0] >= 0.9
    assert np.all(distances(paths[0], route) <= ON_PAINT_M)


def crossing_scene(scene_of, angle_deg: float = 90.0):
    """The route along +x through the origin area, crossed at (0.5, 0) by a strand at ``angle_deg``."""
    heading = math.radians(angle_deg)
    direction = np.array([math.cos(heading), math.sin(heading)])
    other = [(np.array([0.5, 0.0]) - 2.0 * direction).tolist(), (np.array([0.5, 0.0]) + 2.0 * direction).tolist()]
    return scene_of(line([[-3.0, 0.0], [3.0, 0.0]], 0.10), line(other, 0.10, role="marking"))


@pytest.mark.parametrize("angle_deg", [90.0, 60.0, 120.0])
def test_a_crossing_is_flown_straight_through_by_default(scene_of, angle_deg: float) -> None:
    results, paths = fly(crossing_scene(scene_of, angle_deg), along((-0.3, 0.0), 0.0, 8))
    decided = [r for r in results if r.decision is not None]
    assert len(decided) == 1 and decided[0].decision.choice == "straight"
    assert np.linalg.norm(np.array(decided[0].decision.position) + [decided[0].pose.x_m, 0] - [0.5, 0.0]) <= 0.06
    assert all(r.branch_count == (0 if i < results.index(decided[0]) else 1) for i, r in enumerate(results))
    for path in paths:
        assert np.all(distances(path, [[-3.0, 0.0], [3.0, 0.0]]) <= ON_PAINT_M)


@pytest.mark.parametrize("choice, expected", [("left", [0.5, 2.0]), ("right", [0.5, -2.0]),
                                              ("straight", [3.0, 0.0])])
def test_the_route_plan_picks_the_branch_at_a_crossing(scene_of, choice: str, expected) -> None:
    results, paths = fly(crossing_scene(scene_of), along((-0.3, 0.0), 0.0, 8), plan=(choice,))
    decided = [r for r in results if r.decision is not None]
    assert len(decided) == 1 and decided[0].decision.choice == choice
    branch = [[0.5, 0.0], expected]
    last = paths[-1]
    direction = (np.array(expected) - [0.5, 0.0]) / np.linalg.norm(np.array(expected) - [0.5, 0.0])
    beyond = last[(last - [0.5, 0.0]) @ direction > 0.15]  # past the crossing, the way the branch goes
    assert len(beyond) >= 3 and np.all(distances(beyond, branch) <= ON_PAINT_M)


def test_a_t_junction_from_its_stem_takes_the_left_without_a_plan_and_the_right_when_told(scene_of) -> None:
    bar = [[0.5, -2.0], [0.5, 2.0]]
    scene = scene_of(line([[-3.0, 0.0], [0.5, 0.0], [0.5, 2.0]], 0.10), line([[0.5, 0.0], [0.5, -2.0]], 0.10,
                                                                          role="marking"))
    for plan, side in [((), 1.0), (("right",), -1.0)]:
        results, paths = fly(scene, along((-0.3, 0.0), 0.0, 4), plan=plan)
        decided = [r for r in results if r.decision is not None]
        assert len(decided) == 1 and decided[0].decision.choice == ("left" if side > 0 else "right")
        tail = paths[-1][paths[-1][:, 1] * side > 0.15]
        assert len(tail) >= 3 and np.all(distances(tail, bar) <= ON_PAINT_M)


def test_a_y_junction_takes_the_branch_the_plan_names(scene_of) -> None:
    fork = np.array([0.3, 0.0])
    left = (fork + 1.5 * np.array([math.cos(0.6), math.sin(0.6)])).tolist()
    right = (fork + 1.5 * np.array([math.cos(-0.6), math.sin(-0.6)])).tolist()
    scene = scene_of(line([[-3.0, 0.0], fork.tolist(), left], 0.10), line([fork.tolist(), right], 0.10,
                                                                          role="marking"))
    for plan, target in [(("left",), left), (("right",), right), ((), left)]:  # +-34 deg: no straight branch
        results, paths = fly(scene, along((-0.4, 0.0), 0.0, 5), plan=plan)
        decided = [r for r in results if r.decision is not None]
        assert len(decided) == 1
        tail = paths[-1][paths[-1][:, 0] > fork[0] + 0.2]
        assert len(tail) >= 3 and np.all(distances(tail, [fork.tolist(), target]) <= 0.03)


def test_two_branching_points_use_the_plan_in_order(scene_of) -> None:
    scene = scene_of(line([[-3.0, 0.0], [3.0, 0.0]], 0.10), line([[0.5, -2.0], [0.5, 2.0]], 0.10, role="marking"),
                     line([[1.6, -2.0], [1.6, 2.0]], 0.10, role="marking"))
    results, _ = fly(scene, along((-0.3, 0.0), 0.0, 36), plan=("straight", "left"))
    choices = [r.decision.choice for r in results if r.decision is not None]
    assert choices == ["straight", "left"]
    assert results[-1].branch_count == 2


def test_the_hairpin_leg_beside_the_path_does_not_take_it_over(scene_of) -> None:
    vertex = np.array([0.8, 0.0])
    back = vertex + 2.0 * np.array([math.cos(math.radians(150)), math.sin(math.radians(150))])
    route = [[-3.0, 0.0], vertex.tolist(), back.tolist()]
    _, paths = fly(scene_of(line(route, 0.10)), along((-0.2, 0.0), 0.0, 14))
    for path in paths:
        assert path is not None and np.all(distances(path, route) <= 0.04)
    # Once the vertex is in view, every path goes round it and back along the outgoing leg.
    for path in paths[1:]:
        assert np.linalg.norm(path - vertex, axis=1).min() <= 0.2
        assert path[-1][1] >= 0.2, "the path goes on along the outgoing leg"


def test_frames_without_a_capture_pose_use_the_nominal_camera() -> None:
    scene = Scene([line([[-3.0, 0.0], [3.0, 0.0]], 0.10)])
    try:
        result = detector().process(scene.render(0.0, 0.0, 1.0), 0, 0, None)
    finally:
        scene.close()
    assert result.path is not None and np.all(np.abs(result.path[:, 1]) <= ON_PAINT_M)
    message = result.line_message(0)
    assert message.odom_pose is None and message.path_end == "open" and message.path_state is not None


@pytest.mark.parametrize("turn_deg, width_m", [(158, 0.095), (165, 0.05), (-162, 0.08), (170, 0.07)])
def test_a_sharp_hairpin_is_a_way_round_its_vertex_not_an_end(scene_of, turn_deg: float, width_m: float) -> None:
    """Near a sharp hairpin's vertex both legs lie side by side in one stripe of paint, whose skeleton runs between
    them and ends at the vertex like the end of the line. Flown up to 5 cm short of the vertex and turned there on
    the spot, every path goes to the vertex on the near leg and back along the other (within half the line's width
    of its centre), never ends there, and counts no branching point."""
    vertex = np.array([0.8, 0.0])
    heading = math.radians(turn_deg)
    back = vertex + 2.0 * np.array([math.cos(heading), math.sin(heading)])
    route = [[-3.0, 0.0], vertex.tolist(), back.tolist()]
    poses = along((-0.2, 0.0), 0.0, 20) + [(0.75, 0.0, math.radians(k * 15.0 * np.sign(turn_deg))) for k in range(11)]
    results, paths = fly(scene_of(line(route, width_m)), poses)
    for k, (result, path) in enumerate(zip(results, paths)):
        assert path is not None, f"frame {k}: no path"
        assert result.route.end != "end", f"frame {k} at {poses[k]}: the vertex taken for the end of the line"
        assert np.all(distances(path, route) <= width_m / 2), f"frame {k}: off the paint"
        outgoing = (path - vertex) @ (back - vertex) / np.linalg.norm(back - vertex)
        assert outgoing.max() >= 0.15, f"frame {k}: the path does not go back along the outgoing leg"
        assert result.branch_count == 0, f"frame {k}: the vertex counted as a branching point"


@pytest.mark.parametrize("helper, numpys", [(lower_quartile, lambda values: np.quantile(values, 0.25)),
                                             (median, np.median)], ids=["lower_quartile", "median"])
def test_order_statistics_are_numpys_to_the_bit(helper, numpys) -> None:
    rng = np.random.default_rng(3)
    for dtype in (np.float32, np.float64):
        for _ in range(2000):
            values = (rng.random(int(rng.integers(1, 300))) * 0.05).astype(dtype)
            if rng.random() < 0.3:
                values = (np.round(values * 400) / 400).astype(dtype)  # ties, as on a grid's distances
            assert helper(values) == float(numpys(values))


def test_polyline_helpers_are_numpys_to_the_bit() -> None:
    # The helpers that replace np.linalg.norm, np.diff + np.cumsum and np.gradient on small arrays give their values.
    rng = np.random.default_rng(9)
    for _ in range(3000):
        points = rng.normal(size=(int(rng.integers(2, 120)), 2)) * rng.choice([1e-3, 1.0, 1e3])
        if rng.random() < 0.5:
            points = points[::-1]  # a reversed view, as the traces walk chains backwards
        assert np.array_equal(norms(points), np.linalg.norm(points, axis=1))
        others = rng.normal(size=points.shape)
        assert np.array_equal(row_dots(points, others), np.einsum("ij,ij->i", points, others))
        assert np.array_equal(arc_lengths(points),
                              np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]))
        assert np.array_equal(row_gradient(points), np.gradient(points, axis=0))
        assert vector_length(points[0] - points[-1]) == float(np.linalg.norm(points[0] - points[-1]))
    assert np.array_equal(arc_lengths(np.zeros((1, 2))), [0.0])


def test_arrival_heading_is_the_heading_over_the_last_15_cm() -> None:
    rng = np.random.default_rng(10)
    for _ in range(3000):
        tail = np.cumsum(rng.normal(size=(int(rng.integers(1, 60)), 2)) * rng.choice([0.001, 0.01, 0.05]), axis=0)
        expected = _heading(tail, at_end=True, reach_m=0.15) if _length(tail) > 0.03 else 1.25
        assert _arrival_heading(tail, 1.25) == expected


def test_skeleton_neighbour_counts_by_a_box_filter_are_filter2d_counts() -> None:
    # build_graph counts each pixel's skeleton neighbours with an unnormalised box filter: filter2D's sums.
    rng = np.random.default_rng(14)
    for _ in range(500):
        pixels = (rng.random(tuple(int(n) for n in rng.integers(1, 80, 2))) < rng.uniform(0.05, 0.9)).astype(np.uint8)
        box = cv2.boxFilter(pixels, -1, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT)
        assert np.array_equal(box, cv2.filter2D(pixels, -1, np.ones((3, 3), np.float32),
                                                borderType=cv2.BORDER_CONSTANT))


def test_chains_are_smoothed_as_by_a_convolution_of_each() -> None:
    # _smoothed averages all chains in one pass: the values of np.convolve on each chain's padded columns.
    rng = np.random.default_rng(6)
    points = rng.normal(size=(400, 2))
    for _ in range(300):
        chains = [rng.choice(400, int(rng.integers(1, 40)), replace=False).tolist() for _ in range(rng.integers(1, 6))]
        for ordered, got in zip(chains, _smoothed(points, chains)):
            chain = points[ordered]
            if len(chain) > 5:
                padded = np.vstack([chain[:1], chain[:1], chain, chain[-1:], chain[-1:]])
                expected = np.column_stack([np.convolve(padded[:, i], np.ones(5) / 5, mode="valid") for i in range(2)])
                expected[0], expected[-1] = chain[0], chain[-1]
            else:
                expected = chain
            assert np.array_equal(got, expected)


def random_patch_paint(rng: np.random.Generator, low: float, high: float) -> np.ndarray:
    """A (3-60, 3-60) bool grid with random paint (a cell painted with a chance in [low, high)) in a random box of it,
    at the grid's edge too."""
    rows, cols = (int(n) for n in rng.integers(3, 60, 2))
    paint = np.zeros((rows, cols), bool)
    r0, c0 = int(rng.integers(0, rows)), int(rng.integers(0, cols))
    r1, c1 = int(rng.integers(r0, rows + 1)), int(rng.integers(c0, cols + 1))
    paint[r0:r1, c0:c1] = rng.random((r1 - r0, c1 - c0)) < rng.uniform(low, high)
    return paint


def test_skeleton_of_the_closed_paints_window_is_the_whole_grids() -> None:
    # build_graph thins the closed paint on its own window (margin PIECES_MARGIN_CELLS): skeleton() of the whole grid.
    rng = np.random.default_rng(15)
    for _ in range(500):
        paint = random_patch_paint(rng, 0.2, 0.95)
        if not paint.any():
            continue
        (row0, row1, col0, col1), closed = _closed_paint(BirdsEye(paint, np.ones_like(paint), 0.3, 0.2, 0.01))
        whole = np.zeros_like(paint)
        whole[row0:row1, col0:col1] = skeletonize(closed.astype(bool))
        assert np.array_equal(whole, skeleton(paint))


def test_pieces_on_the_paints_window_are_the_whole_grids_labels() -> None:
    # _pieces labels the closed paint on its bounding box (even offsets): the whole grid's labels, in its order.
    rng = np.random.default_rng(5)
    for _ in range(1000):
        paint = random_patch_paint(rng, 0.1, 0.9)
        rows, cols = paint.shape
        closed = cv2.morphologyEx(paint.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
        count, labels = cv2.connectedComponents(closed, connectivity=8)
        view = BirdsEye(paint, np.ones_like(paint), 0.3, 0.2, 0.01)
        got_count, padded = _pieces(view)
        assert got_count == count and np.array_equal(padded, np.pad(labels, 2))
        # Each point's label: its cell's, else the first of its edge neighbours' that has one (off the grid: none).
        cells = np.column_stack([rng.integers(-3, rows + 3, 60), rng.integers(-3, cols + 3, 60)])
        expected = []
        for r, c in cells:
            found = 0
            for dr, dc in ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)):
                if not found and 0 <= r + dr < rows and 0 <= c + dc < cols:
                    found = int(labels[r + dr, c + dc])
            expected.append(found)
        assert _piece_labels(view, view.to_floor(cells.astype(float))).tolist() == expected


def test_painted_is_the_paint_at_each_cell_on_the_grid() -> None:
    rng = np.random.default_rng(16)
    paint = rng.random((30, 40)) < 0.4
    view = BirdsEye(paint, np.ones_like(paint), 0.3, 0.2, 0.01)
    cells = np.column_stack([rng.integers(-50, 80, 3000), rng.integers(-50, 90, 3000)])
    expected = [bool(0 <= r < 30 and 0 <= c < 40 and paint[r, c]) for r, c in cells]
    assert _painted(view, cells).tolist() == expected


def test_radius_along_takes_the_widest_paint_next_to_each_point() -> None:
    rng = np.random.default_rng(4)
    paint = np.zeros((30, 40), bool)
    paint[10:20, 5:35] = True
    view = BirdsEye(paint, np.ones_like(paint), 0.3, 0.2, 0.01)
    cells = np.column_stack([rng.uniform(-1.4, 30.4, 500), rng.uniform(-1.4, 40.4, 500)])
    distance = view.paint_distance_m
    expected = []
    for r, c in np.rint(cells).astype(int):
        patch = distance[max(r - 1, 0):min(r + 2, 30), max(c - 1, 0):min(c + 2, 40)]
        expected.append(float(patch.max()) if patch.size else 0.0)
    assert np.array_equal(_radius_along(view, view.to_floor(cells)), np.array(expected))


def t_junction_scene(scene_of, width_m: float = 0.09):
    """A T at the origin: the stem along +x up to the bar along y, the route on to the left (+y)."""
    return scene_of(line([[-3.0, 0.0], [0.0, 0.0], [0.0, 2.0]], width_m),
                    line([[0.0, 0.0], [0.0, -2.0]], width_m, role="marking"))


# The first T of `mavline track generate --kind t-junction --seed 3 --length-m 10` (its stem from the origin) and
# where the vehicle was, braking over it at 1 m/s, when the skeleton's fork at the cut swallowed the stem.
SEED3_T = np.array([-0.3262, -1.76])
SEED3_LINES = ([[0.0, 0.0], SEED3_T.tolist(), [1.2568, -2.0534]], [SEED3_T.tolist(), [-1.4078, -1.5596]])
SEED3_POSE = (-0.3005, -1.6323, 1.0013, -0.1044, -0.1024, -1.4564)  # x, y, z, roll, pitch, yaw


@pytest.mark.parametrize("case", ["braking over a T", "an arm cut by the side border"])
def test_a_t_cut_by_the_border_of_the_view_keeps_its_three_branches(scene_of, case: str) -> None:
    """Braking pitches the view forward until its near edge cuts the T's stem a few centimetres behind the bar;
    a stripe cut square by the view's border ends in a skeleton fork. That fork is no branching point: the T has one
    node with three chains (the stem among them, leaving the view by its near edge), and no node lies at a cut."""
    if case == "braking over a T":
        scene = scene_of(line(SEED3_LINES[0], 0.09), line(SEED3_LINES[1], 0.09, role="marking"))
        x, y, z, roll, pitch, yaw = SEED3_POSE
        junction, stem_heading = SEED3_T, np.array(SEED3_T) / np.linalg.norm(SEED3_T)
    else:
        scene = t_junction_scene(scene_of)
        x, y, z, roll, pitch, yaw = -0.12, 0.0, 1.0, math.radians(3.0), math.radians(-6.0), math.radians(8.0)
        junction, stem_heading = np.zeros(2), np.array([1.0, 0.0])
    settings = DetectorSettings()
    view = floor.birds_eye(line_mask(scene.render(x, y, z, roll, pitch, yaw)), CAMERA,
                           floor.CapturePose(z, roll, pitch, x, y, yaw), settings.grid_spec())
    graph = build_graph(view, settings.path_params())
    nodes_world = to_world(graph.nodes, x, y, yaw)
    assert [len(chains) for chains in graph.node_chains] == [3], f"nodes at {nodes_world.round(3).tolist()}"
    assert np.linalg.norm(nodes_world[0] - junction) <= 0.04, "the node is the T's"
    stem = [graph.chains[c] for c, _ in graph.node_chains[0]
            if float(np.min((to_world(graph.chains[c].points, x, y, yaw) - junction) @ stem_heading)) < -0.04]
    assert len(stem) == 1, "one chain runs back along the stem"
    free_end = stem[0].points[-1] if stem[0].end == FREE else stem[0].points[0]
    # (as near the border as the graph's own test for a branch leaving the view: the skeleton stops short of a cut)
    assert not view.seen_at(free_end[None, :], margin_cells=BORDER_TRIM_CELLS + 2)[0], "the stem leaves the view"


def test_a_decided_t_stays_decided_when_braking_hides_its_stem(scene_of) -> None:
    """Flown up the stem of a T (route plan: left), then braking hard just short of the bar (nose up 14 degrees:
    the view's near edge passes the bar, the stem is out of view). The bar alone, seen from its middle, runs across
    the way the remembered path went, and the trace from under the vehicle crosses it and ends at its far edge; the
    remembered path goes on along the left arm over paint the camera sees, so it, not the end, is the way on."""
    scene = t_junction_scene(scene_of)
    poses = along((-1.0, 0.0), 0.0, 16) + [(-0.2 + 0.01 * k, 0.0, 0.0, 1.0, 0.0, math.radians(-14.0))
                                           for k in range(4)]
    results, paths = fly(scene, poses, plan=("left",))
    assert [r.decision.choice for r in results if r.decision is not None] == ["left"]
    for k in range(16, len(poses)):
        assert results[k].route.end == "open", f"frame {k}: {results[k].route.end}"
        tail = paths[k][paths[k][:, 1] > 0.15]
        assert len(tail) >= 3 and np.all(distances(tail, [[0.0, 0.0], [0.0, 2.0]]) <= ON_PAINT_M), f"frame {k}"


@pytest.mark.parametrize("spread_deg, width_m, dash_m", [(36.0, 0.05, (0.28, 0.15)), (29.0, 0.085, (0.4, 0.2)),
                                                         (30.0, 0.05, None)])
def test_a_narrow_y_is_flown_straight_when_the_plan_says_straight(scene_of, spread_deg: float, width_m: float,
                                                                  dash_m) -> None:
    # Where a branch parts from the line at a narrow angle the skeleton forks off the line's middle, and the few
    # centimetres either side of the node point 15-25 degrees off the line: judged there, "straight" was the branch
    # (mix-s91363: a dashed 5 cm line, a Y of 36 degrees). Over a longer base the line's own way is straight on.
    fork = np.array([0.3, 0.0])
    angle = -math.radians(spread_deg)
    branch_end = (fork + 1.3 * np.array([math.cos(angle), math.sin(angle)])).tolist()
    scene = scene_of(line([[-3.0, 0.0], [3.0, 0.0]], width_m, dash_m=dash_m),
                     line([fork.tolist(), branch_end], width_m, role="marking", dash_m=dash_m))
    results, paths = fly(scene, along((-0.6, 0.0), 0.0, 12), plan=("straight",))
    decided = [r.decision.choice for r in results if r.decision is not None]
    assert decided == ["straight"]
    # Beyond where the two stripes overlap (their width over the sine of the spread: up to 0.18 m here) the path is
    # on the line; the branch is 0.2-0.4 m to the right there.
    tail = paths[-1][paths[-1][:, 0] > fork[0] + 0.3]
    assert len(tail) >= 3 and np.all(np.abs(tail[:, 1]) <= 0.03), f"the path's far end at {paths[-1][-1].round(2)}"
