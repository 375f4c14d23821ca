"""Track files: the built-in worlds load, bad files name the field, and route progress survives crossings."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from common import track


@pytest.mark.parametrize(("world", "closed", "length_m"), [("env1", False, 21.96), ("env2", True, 21.17)])
def test_builtin_worlds(world: str, closed: bool, length_m: float) -> None:
    loaded = track.load_track(world)
    assert loaded.route.closed is closed
    assert loaded.route.length_m == pytest.approx(length_m, abs=0.01)
    assert loaded.obstacles


def good_track() -> dict:
    return json.loads((track.WORLDS_DIR / "env1.json").read_text())


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d.update(format="other/1"), "format"),
        (lambda d: d.pop("start"), "start"),
        (lambda d: d["floor"].update(extent_m=[1, 1, 0, 0]), "floor.extent_m"),
        (lambda d: d["lines"][0].update(role="decor"), "lines[0].role"),
        (lambda d: d["lines"][0].update(width_m=-0.1), "lines[0].width_m"),
        (lambda d: d["lines"][0].update(rgb=[300, 0, 0]), "lines[0].rgb"),
        (lambda d: d["lines"][0]["points"].__setitem__(1, ["a", 0]), "lines[0].points[1][0]"),
        (lambda d: d["lines"][0].update(role="marking"), "lines"),
        (lambda d: d["obstacles"][0].update(kind="tree"), "obstacles[0].kind"),
        (lambda d: d["obstacles"][0].update(size=[1, 1]), "obstacles[0].size"),
        (lambda d: d["lines"][0].update(dash_m=[0.3, 0]), "lines[0].dash_m[1]"),
        (lambda d: d.update(route_plan="left"), "route_plan"),
        (lambda d: d.update(route_plan=["left", "up"]), "route_plan[1]"),
    ],
)
def test_malformed_track_names_file_and_field(tmp_path: Path, mutate, field: str) -> None:
    data = good_track()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(track.TrackError) as info:
        track.load_track(path)
    message = str(info.value)
    assert str(path) in message and f"'{field}'" in message and "\n" not in message


def test_route_plan_is_read_and_optional(tmp_path: Path) -> None:
    assert track.load_track("env1").route_plan == ()
    data = good_track()
    data["route_plan"] = ["left", "straight", "right", "left"]
    path = tmp_path / "planned.json"
    path.write_text(json.dumps(data))
    assert track.load_track(path).route_plan == ("left", "straight", "right", "left")


def test_not_json_and_unknown_world(tmp_path: Path) -> None:
    path = tmp_path / "bad.json"
    path.write_text("{not json")
    with pytest.raises(track.TrackError, match="not valid JSON"):
        track.load_track(path)
    with pytest.raises(track.TrackError, match="unknown world 'env9'"):
        track.load_track("env9")
    with pytest.raises(track.TrackError, match="no such track file"):
        track.load_track(tmp_path / "missing.json")


def test_route_projection() -> None:
    route = track.Route(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]), closed=False)
    assert route.length_m == pytest.approx(4.0)
    s, d = route.project((1.0, 0.3))
    assert s == pytest.approx(1.0) and d == pytest.approx(0.3)
    assert route.point_at(3.0) == pytest.approx([2.0, 1.0])


def figure_eight() -> track.Route:
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    return track.Route(np.c_[2 * np.sin(t), np.sin(t) * np.cos(t) * 2], closed=True)


def test_progress_through_a_self_crossing_route() -> None:
    route = figure_eight()  # crosses itself at the origin
    follower = track.RouteFollower(route)
    for s in np.arange(0.0, 2.5 * route.length_m, 0.05):
        progress, xte = follower.update(route.point_at(s) + [0.0, 0.03])
        assert progress == pytest.approx(s, abs=0.1), f"expected progress {s:.2f}, got {progress:.2f}"
        assert xte < 0.04


def test_floor_grows_to_cover_paint_past_its_extent() -> None:
    env1 = track.load_track("env1")  # its last leg runs past the declared floor rectangle
    x_min, y_min, x_max, y_max = env1.floor_extent_m
    points = env1.route_line.points
    assert (points[:, 0] >= x_min).all() and (points[:, 1] >= y_min).all()
    assert (points[:, 0] <= x_max).all() and (points[:, 1] <= y_max).all()
    assert env1.floor_extent_m[2] == 6.73  # sides the paint stays inside are left alone
    env2 = track.load_track("env2")
    assert env2.floor_extent_m == (-4.0, -2.7, 6.0, 7.3)


@pytest.mark.parametrize(("length_m", "dash_m", "end_x"), [
    (2.0, None, 2.0),  # solid: its last point
    (2.0, (0.3, 0.2), 1.8),  # dashes from 0, 0.5, 1.0, 1.5: the last one ends at 1.8, in the last 0.2 m gap
    (1.9, (0.3, 0.2), 1.8),  # the line ends in a gap, 0.1 m past the last dash
    (1.7, (0.3, 0.2), 1.7),  # ... or in the middle of a dash, which it cuts short
])
def test_the_route_ends_where_its_paint_ends(tmp_path: Path, length_m: float, dash_m, end_x: float) -> None:
    data = good_track()
    data["lines"] = [{"role": "route", "points": [[0.0, 0.0], [length_m / 2, 0.0], [length_m, 0.0]], "closed": False,
                      "width_m": 0.05, "rgb": [255, 215, 0], **({"dash_m": list(dash_m)} if dash_m else {})}]
    path = tmp_path / "line.json"
    path.write_text(json.dumps(data))
    end = track.load_track(str(path)).route_end_m
    assert end == pytest.approx([end_x, 0.0], abs=1e-9)
    assert [s1 for _, s1 in track.dash_intervals(length_m, dash_m)][-1] == pytest.approx(end_x, abs=1e-9)
