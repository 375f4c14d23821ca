"""Junctions of dashed lines, on frames rendered by camera_sim's own camera: where the dashes' gaps cut a T or an X
apart (the stem stops short of the bar, the branch meets the route only in a gap of it, the arms of a crossing end a
few centimetres past it), the graph is joined across the gaps, the chooser is asked once, and the path takes the
branch the route plan names. And beside the node where a sharp hairpin's legs part, a trace from memory does not
start on the leg the remembered path does not run on."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from rendered_frames import line
from services.detector.floor import BirdsEye
from services.detector.path import FoldCues, build_graph, fold_vertices, trace
from services.detector.settings import DetectorSettings
from test_detector_path import ON_PAINT_M, along, distances, fly, scene_of  # noqa: F401 (scene_of: the fixture)

DASH = (0.25, 0.15)  # on, off (m); a dash starts at each line's first point


def decisions(results) -> list[str]:
    return [r.decision.choice for r in results if r.decision is not None]


def t_across_a_gap(scene_of):
    """A dashed route along +x whose last dash before the bar ends at x = 0.45, turning left at (0.6, 0) into a dashed
    bar; the bar's right arm a dashed marking: the T exists only across the 10 cm gap before the bar."""
    return scene_of(line([[-3.0, 0.0], [0.6, 0.0], [0.6, 2.0]], 0.10, dash_m=DASH),
                    line([[0.6, 0.0], [0.6, -2.0]], 0.10, role="marking", dash_m=DASH))


def test_a_dashed_t_whose_stem_stops_short_of_the_bar_asks_the_chooser(scene_of) -> None:
    scene = t_across_a_gap(scene_of)
    for plan, side in [((), 1.0), (("right",), -1.0), (("left",), 1.0)]:
        results, paths = fly(scene, along((-0.4, 0.0), 0.0, 10), plan=plan)
        assert decisions(results) == ["left" if side > 0 else "right"], f"plan {plan}: {decisions(results)}"
        tail = paths[-1][paths[-1][:, 1] * side > 0.15]
        assert len(tail) >= 3, f"plan {plan}: the path does not go on along the chosen arm of the bar"
        assert np.all(distances(tail, [[0.6, -2.0], [0.6, 2.0]]) <= ON_PAINT_M)


def test_a_branch_that_meets_a_dashed_route_in_a_gap_is_a_branching_point(scene_of) -> None:
    """The route's dash ends at x = 0.25 and the next begins at 0.40; the branch's first dash (centred on x = 0.29)
    touches the end of the first: one L of paint, with the way straight on across the gap."""
    route = [[-3.0, 0.0], [3.0, 0.0]]
    branch = [[0.29, 0.0], [0.29, -2.0]]
    scene = scene_of(line(route, 0.08, dash_m=DASH), line(branch, 0.08, role="marking", dash_m=DASH))
    for plan in [("straight",), ("right",)]:
        results, paths = fly(scene, along((-0.5, 0.0), 0.0, 12), plan=plan)
        assert decisions(results) == list(plan), f"plan {plan}: {decisions(results)}"
        if plan == ("straight",):
            for k, path in enumerate(paths):
                assert path is not None and np.all(distances(path, route) <= 0.03), f"frame {k}: off the route"
            # On across the gap after the branch (0.45-0.60) to the next dash's end at 0.85; the one beyond shows
            # only as a sliver at the view's border, which is trimmed.
            assert paths[-1][:, 0].max() >= 0.8, "the path goes on straight past the branch"
        else:
            tail = paths[-1][paths[-1][:, 1] < -0.15]
            assert len(tail) >= 3 and np.all(distances(tail, branch) <= ON_PAINT_M)


def test_a_crossing_of_dashed_lines_is_flown_straight_through(scene_of) -> None:
    """Dashes of both lines overlap at the crossing and stop a few centimetres past it: the arms there are stubs,
    and the way on lies across the gaps."""
    route = [[-3.0, 0.0], [3.0, 0.0]]
    scene = scene_of(line(route, 0.09, dash_m=(0.3, 0.1)),
                     line([[0.5, -2.0], [0.5, 2.0]], 0.09, role="marking", dash_m=(0.3, 0.1)))
    results, paths = fly(scene, along((-0.4, 0.0), 0.0, 22))
    assert decisions(results) == ["straight"]
    for k, (result, path) in enumerate(zip(results, paths)):
        assert path is not None, f"frame {k}: no path"
        if result.route.end == "junction":
            # Not decided while the dash beyond is out of view: the path stops at the crossing's node, inside it.
            assert np.linalg.norm(path[-1] - [0.5, 0.0]) <= 0.08, f"frame {k}: stops at {path[-1]}"
            path = path[:-1]
        assert np.all(distances(path, route) <= 0.03), f"frame {k}: off the route"
    assert results[-1].route.end == "open" and paths[-1][:, 0].max() >= 1.2


def hairpin_view(half_angle_deg: float, width_m: float = 0.07) -> tuple[BirdsEye, np.ndarray, np.ndarray]:
    """A bird's-eye view (1 cm cells, all seen) of a hairpin with its vertex at (0.5, 0) floor m and its legs
    ``half_angle_deg`` either side of the -x axis: (view, the right leg's far end, the left leg's)."""
    cell, x_top, y_left = 0.01, 1.0, 0.6
    vertex = np.array([0.5, 0.0])
    half = math.radians(half_angle_deg)
    right, left = (vertex + 0.7 * np.array([-math.cos(half), side * math.sin(half)]) for side in (-1.0, 1.0))

    def cell_of(point: np.ndarray) -> tuple[int, int]:  # (col, row), as cv2 draws
        return int(round((y_left - point[1]) / cell - 0.5)), int(round((x_top - point[0]) / cell - 0.5))

    paint = np.zeros((120, 120), np.uint8)
    for end in (right, left):
        cv2.line(paint, cell_of(end), cell_of(vertex), 1, int(round(width_m / cell)))
    return BirdsEye(paint.astype(bool), np.ones(paint.shape, bool), x_top, y_left, cell), right, left


def test_beside_where_a_hairpins_legs_part_a_start_on_the_leg_not_remembered_is_no_start() -> None:
    """A 140-degree hairpin whose legs part at a node 10 cm short of its vertex, the remembered path running out
    along the left leg: a start beside the node, a little nearer the right leg and looking back along neither, took
    the right leg (the one flown in); now it is no start there (the caller starts further on), and a start further
    along the remembered path takes the left leg."""
    view, right, left = hairpin_view(20.0)
    params = DetectorSettings().path_params()
    graph = build_graph(view, params, 0.07)
    parting = [node for node, chains in enumerate(graph.node_chains) if len(chains) == 2]
    assert len(parting) == 1 and np.linalg.norm(graph.nodes[parting[0]] - [0.4, 0.0]) <= 0.03
    vertex = np.array([0.5, 0.0])
    out = (left - vertex) / np.linalg.norm(left - vertex)
    for start in ([0.40, -0.01], [0.36, -0.02]):
        start = np.array(start)
        hint = np.vstack([start, vertex + 0.6 * out])
        assert trace(view, graph, start, math.pi, params, lambda point: None, 0.07, hint) is None, f"start {start}"
        without_memory = trace(view, graph, start, math.pi, params, lambda point: None, 0.07)
        assert without_memory is not None and without_memory.points[-1][1] < -0.1  # the nearer leg: the right
    start = vertex + 0.2 * out
    found = trace(view, graph, start, math.atan2(out[1], out[0]), params, lambda point: None, 0.07,
                  np.vstack([start, vertex + 0.6 * out]))
    assert found is not None and np.all(distances(found.points, [vertex.tolist(), left.tolist()]) <= 0.02)


def test_where_a_hairpins_legs_part_close_to_its_vertex_the_short_way_to_the_vertex_is_the_fold() -> None:
    """A 150-degree hairpin: its legs part 4-5 cm short of where the skeleton ends, less than the line is wide (the
    short way to the vertex is taken for a scrap at the node): the trace goes on round the vertex onto the other
    leg all the same."""
    for width in (0.06, 0.07, 0.085):
        view, right, left = hairpin_view(15.0, width)
        params = DetectorSettings().path_params()
        graph = build_graph(view, params, width)
        vertex = np.array([0.5, 0.0])
        inward = (vertex - right) / np.linalg.norm(vertex - right)
        start = vertex - 0.4 * inward
        found = trace(view, graph, start, math.atan2(inward[1], inward[0]), params, lambda point: None, width)
        assert found is not None, f"{width} m: no trace"
        tail = found.points[found.points[:, 0] < 0.3]  # the part 0.2 m or more back from the vertex
        on_left = distances(tail, [vertex.tolist(), left.tolist()]) <= 0.02
        assert on_left[-3:].all() and found.points[-1][1] > 0.05, f"{width} m: the trace ends at {found.points[-1]}"


def test_over_a_hairpins_vertex_a_trace_round_the_fold_the_memory_cut_short_is_a_start() -> None:
    """Over a 151-degree hairpin's vertex (its tip 18 cm ahead, the view's near border 2 cm ahead), the remembered
    path turns back onto the way out 8 cm short of the tip (it rounds the fold at the node where the legs part). A
    start under the vehicle, beside that node, traces on to the tip and back along the way out: it leaves the
    remembered path by more than 6 cm round the tip, and was refused for it (the next frames' traces ended at the
    tip: hairpin-5 landed there); it is the fold the memory knew, so it is a start."""
    width, heading = 0.057, 0.6
    cell, x_top, y_left = 0.01, 1.2, 0.6
    tip = np.array([0.165, 0.065])
    way_in = np.array([math.cos(heading), math.sin(heading)])
    out_heading = heading - math.radians(151.0)
    way_out = np.array([math.cos(out_heading), math.sin(out_heading)])

    def cell_of(point: np.ndarray) -> tuple[int, int]:  # (col, row), as cv2 draws
        return int(round((y_left - point[1]) / cell - 0.5)), int(round((x_top - point[0]) / cell - 0.5))

    paint = np.zeros((130, 120), np.uint8)
    for end in (tip - way_in, tip + way_out):
        cv2.line(paint, cell_of(end), cell_of(tip), 1, int(round(width / cell)))
    seen = np.repeat((x_top - (np.arange(130) + 0.5) * cell >= 0.02)[:, None], 120, axis=1)
    view = BirdsEye(paint.astype(bool) & seen, seen, x_top, y_left, cell)
    params = DetectorSettings().path_params()
    graph = build_graph(view, params, width)
    assert [len(chains) for chains in graph.node_chains] == [2], "one node, where the legs part"
    start = np.zeros(2)
    hint = np.vstack([start, tip - 0.08 * way_in] + [tip + s * way_out for s in np.arange(0.13, 0.8, 0.05)])
    found = trace(view, graph, start, 0.23, params, lambda point: None, width, hint)
    assert found is not None, "the trace round the fold refused"
    assert found.end != "end"
    assert np.linalg.norm(found.points - tip, axis=1).min() <= 0.02, "the trace goes round the tip"
    out_leg = [tip.tolist(), (tip + way_out).tolist()]
    assert distances(found.points[-2:], out_leg).max() <= ON_PAINT_M, "the trace ends on the way out"
    assert (found.points[-1] - tip) @ way_out >= 0.12, "the trace goes on along the way out"


@pytest.mark.parametrize("dash_cells, gap_cells, count", [(12, 10, 3), (10, 10, 2)])
def test_the_width_of_short_dashes_is_their_width(dash_cells: int, gap_cells: int, count: int) -> None:
    """Short dashes 7 cm wide in view (1 cm cells): the width a fold's wedge is measured against (on the paint's
    ridge) is theirs within a cell, as a long stripe's is. Counted where the skeleton's distance to the edge still
    rises towards a dash's end (as the line's width for the rest of the geometry still is), it comes out at 5.7 cm,
    and ordinary paint looked wider than the line by a fold's margin."""
    paint = np.zeros((120, 80), bool)
    row = 10
    for _ in range(count):
        paint[row:row + dash_cells, 37:44] = True
        row += dash_cells + gap_cells
    view = BirdsEye(paint, np.ones(paint.shape, bool), 1.2, 0.4, 0.01)
    width_m = build_graph(view, DetectorSettings().path_params()).ridge_width_m
    assert abs(width_m - 0.07) <= 0.01, f"{width_m * 100:.1f} cm"


def test_a_stripe_wider_than_the_line_all_along_is_no_fold() -> None:
    """A straight 10 cm stripe ending in view, on a route whose line is 6.5 cm: wider than the line by more than a
    fold's margin all along, but as wide over 0.4 m, not widest only where two legs part. The trace ends at its end;
    taken for a fold's wedge, it went back down the stripe by 0.71 m (a 6.5 cm T's bar read 8 cm all along far in
    the view: t-junction-8), also where the remembered path knows a fold at its end (the lower bar there)."""
    cell, x_top, y_left = 0.01, 1.2, 0.6
    paint = np.zeros((120, 120), bool)
    paint[40:120, 56:66] = True
    view = BirdsEye(paint, np.ones(paint.shape, bool), x_top, y_left, cell)
    tip = np.array([x_top - 40 * cell, y_left - 61 * cell])
    params = DetectorSettings().path_params()
    for cues in (FoldCues(0.0325), FoldCues(0.0325, tip[None, :])):
        graph = build_graph(view, params, 0.065, cues)
        found = trace(view, graph, np.array([0.05, tip[1]]), 0.0, params, lambda point: None, 0.065)
        assert found is not None
        came_back_m = float(found.points[:, 0].max() - found.points[-1, 0])
        assert came_back_m <= 0.02, f"fold vertices {cues.vertices}: the path comes back {came_back_m:.2f} m"
        assert found.points[-1, 0] >= tip[0] - 0.05, "the path runs to the stripe's end"


def v_path(turn_deg: float, spacing_m: float = 0.02, leg_m: float = 0.5) -> np.ndarray:
    """A polyline along +x to (leg_m, 0), then turning left by ``turn_deg`` for leg_m more."""
    steps = np.arange(spacing_m, leg_m + 1e-9, spacing_m)
    way_out = np.array([math.cos(math.radians(turn_deg)), math.sin(math.radians(turn_deg))])
    into = np.column_stack([np.concatenate([[0.0], steps]), np.zeros(len(steps) + 1)])
    return np.vstack([into, np.array([leg_m, 0.0]) + steps[:, None] * way_out])


@pytest.mark.parametrize("turn_deg, is_fold", [(0.0, False), (90.0, False), (110.0, False), (135.0, True),
                                               (157.0, True), (175.0, True)])
def test_a_remembered_folds_vertex_is_where_the_path_turns_back(turn_deg: float, is_fold: bool) -> None:
    """The fold vertices of a remembered path: where it turns back by 120 degrees or more within 10 cm either side
    (a hairpin's), none at a right angle or on a straight, and none at the path's ends."""
    vertices = fold_vertices(v_path(turn_deg))
    if not is_fold:
        assert len(vertices) == 0, f"{turn_deg} degrees: {vertices}"
    else:
        assert len(vertices) >= 1 and np.all(np.linalg.norm(vertices - [0.5, 0.0], axis=1) <= 0.05), vertices
