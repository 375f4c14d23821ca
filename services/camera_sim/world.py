"""The warehouse in pybullet, built from a :class:`common.track.Track`.

- The floor: an infinite collision plane at z = 0, and a visual mesh over ``floor_extent_m`` carrying one texture
  into which every painted line (route and markings; solid or dashed; closed lines joined) is drawn with OpenCV.
  The mesh is a grid of tiles of about 1 m: TinyRenderer rasterises each triangle over its bounding box, and one huge
  quad costs about 30 % more per frame than a grid.
- Racks and boxes: static boxes with collision shapes, racks dark grey-brown, boxes cardboard brown.

Texture layout (:func:`paint_floor`): 5 mm per texel by default; column c, row r is the texel whose centre is at
x = x_min + (c + 0.5) * res, y = y_max - (r + 0.5) * res, i.e. the image is the floor seen from above with +x to the
right and +y up. The mesh's uv (0, 0) is (x_min, y_min): pybullet's v runs up the image from its bottom row.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from common.track import Obstacle, PaintedLine, Track, dash_intervals

DEFAULT_M_PER_TEXEL = 0.005
TILE_M = 1.0
RACK_RGBA = (0.33, 0.30, 0.27, 1.0)  # dark grey-brown steel and pallets
BOX_RGBA = (0.63, 0.45, 0.29, 1.0)  # cardboard; hue about 28 deg, under the detector's yellow band
_SUBPIXEL_BITS = 4  # cv2 drawing at 1/16 texel precision


@dataclass(frozen=True)
class FloorTexture:
    """A painted floor: image (H, W, 3) uint8 BGR and the rectangle it covers.

    extent_m: (x_min, y_min, x_max, y_max), metres; slightly larger than the track's floor so that it is a whole
    number of texels. m_per_texel: size of one texel on the floor.
    """

    image_bgr: np.ndarray
    extent_m: tuple[float, float, float, float]
    m_per_texel: float

    def texel_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """(row, col) of the texel under floor point (x, y)."""
        x_min, _, _, y_max = self.extent_m
        return int((y_max - y_m) / self.m_per_texel), int((x_m - x_min) / self.m_per_texel)


@dataclass(frozen=True)
class World:
    """Body ids of the built world."""

    floor_id: int
    obstacle_ids: tuple[int, ...]
    floor: FloorTexture


def _polyline_piece(points: np.ndarray, cum_s: np.ndarray, s0: float, s1: float) -> np.ndarray:
    """(K, 2) points of the polyline between arc lengths s0 and s1 (its vertices inside plus both ends)."""
    def at(s: float) -> np.ndarray:
        i = int(np.clip(np.searchsorted(cum_s, s, side="right") - 1, 0, len(points) - 2))
        seg = cum_s[i + 1] - cum_s[i]
        t = 0.0 if seg <= 0 else (s - cum_s[i]) / seg
        return points[i] + t * (points[i + 1] - points[i])

    inside = points[(cum_s > s0) & (cum_s < s1)]
    return np.vstack([at(s0), inside, at(s1)])


def _draw_stroke(image: np.ndarray, piece_px: np.ndarray, width_px: float, bgr: tuple[int, int, int],
                 round_start: bool, round_end: bool) -> None:
    """Paint one continuous stroke: a rectangle per segment, round joins, square ends unless asked otherwise.

    piece_px: (K, 2) points in texel coordinates (col, row), floats. Square ends keep dashes their true length
    (cv2's thick lines have round caps, which would lengthen every dash by the line's width).
    """
    scale = 1 << _SUBPIXEL_BITS
    # cv2 fills every texel whose centre lies on or inside a polygon, which paints one texel more than the true
    # width; half a texel off each side gives the right coverage.
    half = max(width_px / 2.0 - 0.5, 0.0)
    last = len(piece_px) - 2
    for i, (a, b) in enumerate(zip(piece_px[:-1], piece_px[1:])):
        d = b - a
        length = math.hypot(d[0], d[1])
        if length < 1e-9:
            continue
        along = d / length * 0.5
        a = a + along if i == 0 and not round_start else a
        b = b - along if i == last and not round_end else b
        n = np.array([-d[1], d[0]]) / length * half
        quad = np.array([a + n, b + n, b - n, a - n])
        cv2.fillConvexPoly(image, np.round(quad * scale).astype(np.int32), bgr, cv2.LINE_AA, _SUBPIXEL_BITS)
    joins = list(piece_px[1:-1])
    if round_start:
        joins.append(piece_px[0])
    if round_end:
        joins.append(piece_px[-1])
    for c in joins:
        center = tuple(int(v) for v in np.round(c * scale))
        cv2.circle(image, center, int(round(half * scale)), bgr, -1, cv2.LINE_AA, _SUBPIXEL_BITS)


def paint_line(image: np.ndarray, extent_m: tuple[float, float, float, float], m_per_texel: float,
               line: PaintedLine) -> None:
    """Draw one painted line into a floor image (in place), dashes measured along the line's arc length."""
    x_min, _, _, y_max = extent_m
    points = np.asarray(line.points, dtype=float)
    if line.closed:
        points = np.vstack([points, points[:1]])
    cum_s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    length = float(cum_s[-1])
    # Texel coordinates: x to the right from x_min, y down from y_max; a texel's centre is at +0.5.
    to_px = np.array([1.0, -1.0]) / m_per_texel
    offset = np.array([x_min, y_max])
    bgr = (line.rgb[2], line.rgb[1], line.rgb[0])
    intervals = dash_intervals(length, line.dash_m)
    for s0, s1 in intervals:
        piece_px = (_polyline_piece(points, cum_s, s0, s1) - offset) * to_px - 0.5
        # A solid closed line is joined at its seam; an open line gets square ends like real floor tape.
        seam = line.closed and line.dash_m is None
        _draw_stroke(image, piece_px, line.width_m / m_per_texel, bgr, round_start=seam, round_end=seam)


def paint_floor(track: Track, m_per_texel: float = DEFAULT_M_PER_TEXEL) -> FloorTexture:
    """The floor texture of a track: its colour over its extent, with every line painted on it (in file order)."""
    x_min, y_min, x_max, y_max = track.floor_extent_m
    width = math.ceil((x_max - x_min) / m_per_texel - 1e-9)
    height = math.ceil((y_max - y_min) / m_per_texel - 1e-9)
    extent = (x_min, y_min, x_min + width * m_per_texel, y_min + height * m_per_texel)
    image = np.empty((height, width, 3), np.uint8)
    image[:] = (track.floor_rgb[2], track.floor_rgb[1], track.floor_rgb[0])
    for line in track.lines:
        paint_line(image, extent, m_per_texel, line)
    return FloorTexture(image, extent, m_per_texel)


def floor_mesh(extent_m: tuple[float, float, float, float]) -> tuple[list, list, list]:
    """Vertices (N, 3) m, triangle indices and uvs (N, 2) of a grid of about TILE_M tiles over the extent."""
    x_min, y_min, x_max, y_max = extent_m
    nx = max(1, round((x_max - x_min) / TILE_M))
    ny = max(1, round((y_max - y_min) / TILE_M))
    vertices, uvs, indices = [], [], []
    for j in range(ny + 1):
        for i in range(nx + 1):
            u, v = i / nx, j / ny
            vertices.append([x_min + u * (x_max - x_min), y_min + v * (y_max - y_min), 0.0])
            uvs.append([u, v])
    for j in range(ny):
        for i in range(nx):
            a = j * (nx + 1) + i
            indices += [a, a + 1, a + nx + 2, a, a + nx + 2, a + nx + 1]  # counter-clockwise seen from above
    return vertices, indices, uvs


def _box_mesh(half_m: list[float]) -> tuple[list, list, list, list]:
    """Vertices (24, 3) m, triangle indices, normals (24, 3) and uvs (24, 2) of a box centred on the origin.

    TinyRenderer lights pybullet's own GEOM_BOX visual as if its normals were turned (a top face lit by a light along
    +x), so the boxes are meshes with one outward normal per face instead.
    """
    vertices, normals, indices = [], [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            u, v = [a for a in range(3) if a != axis]
            base = len(vertices)
            for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                corner = [0.0, 0.0, 0.0]
                corner[axis], corner[u], corner[v] = sign * half_m[axis], du * half_m[u], dv * half_m[v]
                vertices.append(corner)
                normals.append([sign if a == axis else 0.0 for a in range(3)])
            # Wind each face counter-clockwise seen from outside (the way the floor's triangles go).
            c0, c1, c2 = (np.array(vertices[base + i]) for i in range(3))
            outward = float(np.cross(c1 - c0, c2 - c0) @ np.array(normals[base])) > 0.0
            quad = [0, 1, 2, 0, 2, 3] if outward else [0, 2, 1, 0, 3, 2]
            indices += [base + i for i in quad]
    return vertices, indices, normals, [[0.0, 0.0]] * len(vertices)


def _add_obstacle(client: BulletClient, obstacle: Obstacle) -> int:
    half = [s / 2.0 for s in obstacle.size]
    rgba = RACK_RGBA if obstacle.kind == "rack" else BOX_RGBA
    collision = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
    vertices, indices, normals, uvs = _box_mesh(half)
    visual = client.createVisualShape(pybullet.GEOM_MESH, vertices=vertices, indices=indices, normals=normals,
                                      uvs=uvs, rgbaColor=list(rgba), specularColor=[0, 0, 0])
    return client.createMultiBody(
        baseMass=0.0,  # static
        baseCollisionShapeIndex=collision,
        baseVisualShapeIndex=visual,
        basePosition=[obstacle.center[0], obstacle.center[1], half[2]],
        baseOrientation=client.getQuaternionFromEuler([0.0, 0.0, math.radians(obstacle.yaw_deg)]),
    )


def build_world(client: BulletClient, track: Track, m_per_texel: float = DEFAULT_M_PER_TEXEL) -> World:
    """Create the floor (collision plane + textured mesh) and the obstacles in ``client``."""
    floor = paint_floor(track, m_per_texel)
    vertices, indices, uvs = floor_mesh(floor.extent_m)
    visual = client.createVisualShape(pybullet.GEOM_MESH, vertices=vertices, indices=indices, uvs=uvs,
                                      normals=[[0.0, 0.0, 1.0]] * len(vertices), rgbaColor=[1, 1, 1, 1],
                                      specularColor=[0, 0, 0])
    plane = client.createCollisionShape(pybullet.GEOM_PLANE)
    floor_id = client.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=plane, baseVisualShapeIndex=visual)
    # pybullet loads textures only from files: write it, load it, and let the file go.
    with tempfile.TemporaryDirectory(prefix="mavline-floor-") as tmp:
        path = Path(tmp) / "floor.png"
        if not cv2.imwrite(str(path), floor.image_bgr):
            raise OSError(f"cannot write the floor texture to {path}")
        texture = client.loadTexture(str(path))
    if texture < 0:
        raise RuntimeError("pybullet could not load the floor texture")
    client.changeVisualShape(floor_id, -1, textureUniqueId=texture)
    obstacle_ids = tuple(_add_obstacle(client, obstacle) for obstacle in track.obstacles)
    return World(floor_id, obstacle_ids, floor)
