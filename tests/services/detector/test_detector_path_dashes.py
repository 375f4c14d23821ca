"""Junctions of dashed lines, on frames rendered by camera_sim's own camera: where the dashes' gaps cut a T or an X
apart (the stem stops short of the bar, the branch meets the route only in a gap of it, the arms of a crossing end a
few centimetres past it), the graph is joined across the gaps, the chooser is asked once, and the path takes the
branch the route plan names."""

from __future__ import annotations

import math

import numpy as np

from rendered_frames import line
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
            assert paths[-1][:, 0].max() >= 1.0, "the path goes on straight past the branch"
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
