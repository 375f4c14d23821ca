"""World building: bodies, the painted floor texture, and what a top-down camera sees of it."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pybullet
import pytest
from pybullet_utils.bullet_client import BulletClient

from camera_sim_helpers import floor_track, yellow_mask
from common.track import load_track
from services.camera_sim.camera import CameraSpec, OnboardCamera
from services.camera_sim.world import RACK_RGBA, build_world, paint_floor

TOP_HFOV_DEG = 60.0
TOP_W, TOP_H = 320, 240
FLOOR_BGR = (178, 178, 178)
MAX_COLOUR_ERR = 3  # 0-255 units: the floor renders at its texture colour under the overhead light
MAX_DASH_ERR_TEXELS = 1.5


@pytest.fixture
def client() -> Iterator[BulletClient]:
    c = BulletClient(pybullet.DIRECT)
    yield c
    c.disconnect()


def top_down(client: BulletClient, x: float, y: float, height_m: float) -> tuple[np.ndarray, float]:
    """A straight-down image from (x, y, height) with +x up the image; returns (image, metres per pixel)."""
    camera = OnboardCamera(client, CameraSpec(TOP_W, TOP_H, TOP_HFOV_DEG, 90.0, (0.0, 0.0, 0.0)))
    image = camera.render(np.array([x, y, height_m]), np.eye(3))
    return image, 2.0 * height_m * math.tan(math.radians(TOP_HFOV_DEG) / 2.0) / TOP_W


def pixel_of(x: float, y: float, cx: float, cy: float, m_per_px: float) -> tuple[int, int]:
    """(row, col) of floor point (x, y) in a top_down image centred on (cx, cy): image up = +x, right = -y."""
    col = TOP_W / 2 - (y - cy) / m_per_px - 0.5
    row = TOP_H / 2 - (x - cx) / m_per_px - 0.5
    return int(round(row)), int(round(col))


@pytest.mark.parametrize("world", ["env1", "env2"])
def test_builtin_worlds_build_with_every_body(client: BulletClient, world: str) -> None:
    track = load_track(world)
    built = build_world(client, track)
    assert client.getNumBodies() == 1 + len(track.obstacles), \
        f"expected floor + {len(track.obstacles)} obstacles, got {client.getNumBodies()} bodies"
    for body, obstacle in zip(built.obstacle_ids, track.obstacles):
        (x, y, z), _ = client.getBasePositionAndOrientation(body)
        assert (x, y, z) == pytest.approx((*obstacle.center, obstacle.size[2] / 2)), f"{obstacle} placed at {x, y, z}"
        lo, hi = client.getAABB(body)
        assert hi[2] == pytest.approx(obstacle.size[2], abs=0.01), "obstacles stand on the floor"
    # The floor is a collision plane: a ray from above stops at z = 0 anywhere.
    hit = client.rayTest([2.0, 2.0, 5.0], [2.0, 2.0, -5.0])[0]
    assert hit[0] in (built.floor_id, *built.obstacle_ids)


def test_texture_is_a_map_with_x_right_and_y_up() -> None:
    floor = paint_floor(floor_track(dashed=False))
    image = floor.image_bgr
    assert floor.m_per_texel == 0.005
    row, col = floor.texel_of(2.0, 0.0)  # on the route
    assert tuple(image[row, col]) == (0, 215, 255), f"expected the route's yellow, got {image[row, col]}"
    row, col = floor.texel_of(2.0, 1.0)  # on the red marking, above the route in the map
    assert tuple(image[row, col]) == (30, 30, 220)
    assert floor.texel_of(2.0, 1.0)[0] < floor.texel_of(2.0, 0.0)[0], "+y must be up the image"
    row, col = floor.texel_of(2.0, -1.0)
    assert tuple(image[row, col]) == FLOOR_BGR
    # Width: 0.10 m is 20 texels (antialiased edges aside).
    _, col = floor.texel_of(2.0, 0.0)
    column = image[:, col]
    painted = np.flatnonzero(np.all(column == (0, 215, 255), axis=1))
    route_rows = painted[np.abs(painted - floor.texel_of(2.0, 0.0)[0]) < 30]
    assert 19 <= len(route_rows) <= 20, f"expected a 20-texel wide line, got {len(route_rows)} solid texels"
    coverage = (column[:, 1].astype(float) - FLOOR_BGR[1]) / (215 - FLOOR_BGR[1])  # green channel: 178 -> 215
    near = np.abs(np.arange(len(column)) - floor.texel_of(2.0, 0.0)[0]) < 30
    assert coverage[near].sum() == pytest.approx(20.0, abs=0.6), "painted area of the line's cross-section"


def test_dashes_have_their_length_along_the_line() -> None:
    floor = paint_floor(floor_track(dashed=True))
    row, _ = floor.texel_of(0.0, 1.0)
    red = (floor.image_bgr[row, :, 2] > 200) & (floor.image_bgr[row, :, 1] < 60)
    edges = np.flatnonzero(np.diff(red.astype(int)))
    starts, ends = edges[0::2] + 1, edges[1::2] + 1
    on_texels = (ends - starts)[:-1]  # the last dash is cut by the line's end
    off_texels = (starts[1:] - ends[:-1])
    assert np.all(np.abs(on_texels - 60) <= MAX_DASH_ERR_TEXELS), f"dashes of 0.30 m = 60 texels, got {on_texels}"
    assert np.all(np.abs(off_texels - 30) <= MAX_DASH_ERR_TEXELS), f"gaps of 0.15 m = 30 texels, got {off_texels}"
    first_x = floor.extent_m[0] + starts[0] * floor.m_per_texel
    assert first_x == pytest.approx(0.0, abs=0.01), "the dash pattern starts with paint at the first point"


def test_top_down_render_shows_the_route_where_it_is(client: BulletClient) -> None:
    track = load_track("env1")
    build_world(client, track)
    # Over the first bend of env1: the route comes along +x at y = 0 and turns 45 degrees left toward +y.
    cx, cy = 2.43, 0.0
    image, m_per_px = top_down(client, cx, cy, 2.0)
    yellow = yellow_mask(image)
    for x, y in [(1.6, 0.0), (2.0, 0.0), (2.75, 0.32), (2.95, 0.52)]:
        row, col = pixel_of(x, y, cx, cy, m_per_px)
        assert yellow[row, col], f"expected yellow at ({x}, {y}) = pixel ({row}, {col})"
        # Mirror images of the same points (if the texture were flipped in y or x) must be grey.
        for mx, my in [(x, -y - 0.3), (2 * cx - x - 0.3, y)]:
            row, col = pixel_of(mx, my, cx, cy, m_per_px)
            assert not yellow[row, col], f"unexpected yellow at ({mx:.2f}, {my:.2f})"
    grey = np.all(np.abs(image.astype(int) - FLOOR_BGR) <= MAX_COLOUR_ERR, axis=2)
    assert grey.mean() > 0.85, f"expected mostly grey floor, got {grey.mean():.2f}"
    assert (grey | yellow).mean() > 0.99, "the floor shows only grey and the line's yellow (plus edge pixels)"
    # The line's rendered width matches its 0.10 m: within 1.5 pixels, since both the texels (5 mm) and the pixels
    # (7.2 mm here) quantise it and where the texel grid falls depends on the floor's extent.
    row, _ = pixel_of(1.8, 0.0, cx, cy, m_per_px)
    width_px = int(yellow[row].sum())
    assert abs(width_px - 0.10 / m_per_px) <= 1.5, f"line {width_px * m_per_px:.3f} m wide in the image"


def test_top_down_render_shows_dashes_as_gaps(client: BulletClient) -> None:
    build_world(client, floor_track(dashed=True))
    cx, cy = 0.9, 1.0
    image, m_per_px = top_down(client, cx, cy, 2.0)  # sees x from 0.03 to 1.77 m
    red = (image[:, :, 2] > 180) & (image[:, :, 1] < 80)
    for dash in range(4):
        start = dash * 0.45
        row, col = pixel_of(start + 0.15, 1.0, cx, cy, m_per_px)  # middle of a dash
        assert red[row, col], f"expected paint in the middle of dash {dash} (x = {start + 0.15:.2f})"
        row, col = pixel_of(start + 0.375, 1.0, cx, cy, m_per_px)  # middle of the gap after it
        assert not red[row, col], f"expected a gap at x = {start + 0.375:.3f}"
        assert np.all(np.abs(image[row, col].astype(int) - FLOOR_BGR) <= MAX_COLOUR_ERR)


def test_obstacles_render_in_their_colours(client: BulletClient) -> None:
    build_world(client, floor_track(dashed=False, obstacles=[
        {"kind": "rack", "center": [1.0, -1.0], "size": [0.6, 0.6, 1.0]},
        {"kind": "box", "center": [1.0, 1.0], "size": [0.4, 0.4, 0.4]},
    ]))
    rack_bgr = np.array(RACK_RGBA[2::-1]) * 255
    image, _ = top_down(client, 1.0, -1.0, 3.0)  # straight above each one: the centre pixel is its top face
    top = image[TOP_H // 2, TOP_W // 2].astype(float)
    assert np.abs(top - rack_bgr).max() < 4, f"rack top is {top}, expected {rack_bgr}"
    image, _ = top_down(client, 1.0, 1.0, 3.0)
    b, g, r = (int(v) for v in image[TOP_H // 2, TOP_W // 2])
    assert r > g > b and not yellow_mask(image)[TOP_H // 2, TOP_W // 2], f"box top: cardboard brown, got {b, g, r}"
