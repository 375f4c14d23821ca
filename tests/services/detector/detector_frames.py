"""Synthetic camera frames for the detector tests: paint on a warehouse floor seen through a pitched camera.

Ground frame: metres on the floor, x forward from the point under the camera, y to the left. Paint is given in
world coordinates (metres, x/y on the floor) and the vehicle's ``pose`` (x, y, yaw in degrees counter-clockwise)
places the camera in that world, so a sequence of poses makes a flight. The camera sits at ``altitude_m`` above
the point under the vehicle, looking along its heading, pitched ``pitch_deg`` below the horizontal, with a pinhole of
``hfov_deg`` horizontal field of view. Image frame: pixels, origin top-left, x right, y down (OpenCV's convention,
pixel centres at integer coordinates).

A :class:`Floor` is a top-down raster of the floor (``resolution_m`` per pixel) that the tests paint with cv2
(lines, dashed lines, flat boxes), then warp into the camera with the floor-to-image homography. Everything
painted is flat on the floor, which is all the detector has to handle: racks and boxes only need the right colours.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

YELLOW_ENV1 = (255, 215, 0)  # rgb of the route in env1
YELLOW_ENV2 = (255, 246, 0)  # rgb of the route in env2
GREY_LIGHT = (178, 178, 178)
GREY_DARK = (116, 116, 116)
WHITE = (255, 255, 255)
BLUE = (30, 80, 200)
RED = (200, 30, 30)
BROWN = (140, 100, 60)  # cardboard boxes
RACK_GREY = (90, 90, 95)


@dataclass(frozen=True)
class Camera:
    width: int = 320
    height: int = 240
    hfov_deg: float = 70.0
    pitch_deg: float = 70.0
    altitude_m: float = 1.0

    @property
    def focal_px(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    def ground_to_image(self) -> np.ndarray:
        """3x3 homography taking floor (x, y, 1) in metres to image (u, v, 1) pixels."""
        pitch = math.radians(self.pitch_deg)
        sin, cos = math.sin(pitch), math.cos(pitch)
        f, h = self.focal_px, self.altitude_m
        cu, cv = (self.width - 1) / 2.0, (self.height - 1) / 2.0
        # Camera axes in the ground frame: right = (0, -1, 0), down = (-sin, 0, -cos), forward = (cos, 0, -sin).
        return np.array(
            [
                [cu * cos, -f, cu * h * sin],
                [-f * sin + cv * cos, 0.0, f * h * cos + cv * h * sin],
                [cos, 0.0, h * sin],
            ]
        )

    def project(self, x_m: float, y_m: float) -> tuple[float, float]:
        """Image (u, v) pixels of a floor point."""
        u, v, w = self.ground_to_image() @ np.array([x_m, y_m, 1.0])
        return u / w, v / w

    def ground_x_at_row(self, row: float) -> float:
        """Floor distance ahead (m) seen at image row ``row`` on the centre column."""
        inverse = np.linalg.inv(self.ground_to_image())
        x, _, w = inverse @ np.array([(self.width - 1) / 2.0, row, 1.0])
        return x / w


@functools.cache
def _footprint(camera: Camera, margin_m: float = 0.1) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max) m of the floor the camera sees (in the vehicle's ground frame), plus a margin."""
    inverse = np.linalg.inv(camera.ground_to_image())
    corners = [inverse @ np.array([u, v, 1.0]) for u in (0, camera.width - 1) for v in (0, camera.height - 1)]
    xs = [x / w for x, _, w in corners]
    ys = [y / w for _, y, w in corners]
    return min(xs) - margin_m, max(xs) + margin_m, min(ys) - margin_m, max(ys) + margin_m


NOISE_PATTERNS = 8  # distinct noise frames; a flight cycles through them (drawing fresh noise is the slow part)


@functools.cache
def _blank_canvas(rows: int, cols: int, bgr: tuple[int, int, int]) -> np.ndarray:
    canvas = np.empty((rows, cols, 3), np.uint8)
    canvas[:] = bgr
    canvas.setflags(write=False)
    return canvas


@functools.cache
def _noise(shape: tuple[int, ...], std: float, pattern: int) -> np.ndarray:
    """A fixed frame of Gaussian noise (int16), one of NOISE_PATTERNS per shape and level."""
    noise = np.random.default_rng(pattern).normal(0.0, std, shape).round().astype(np.int16)
    noise.setflags(write=False)
    return noise


class Floor:
    """A floor raster covering what the camera sees, to paint on and then photograph."""

    def __init__(self, camera: Camera = Camera(), floor_rgb: Sequence[int] = GREY_LIGHT,
                 resolution_m: float = 0.004, pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.camera = camera
        self.pose = pose
        self.resolution_m = resolution_m
        self.x_min, self.x_max, self.y_min, self.y_max = _footprint(camera)
        rows = int(math.ceil((self.x_max - self.x_min) / resolution_m))
        cols = int(math.ceil((self.y_max - self.y_min) / resolution_m))
        self.canvas = _blank_canvas(rows, cols, _bgr(floor_rgb)).copy()

    def _fixed(self, points_m: Sequence[tuple[float, float]] | np.ndarray) -> np.ndarray:
        """(N, 2) int32 raster (col, row) of world floor points, with 4 fractional bits (cv2 ``shift=4``), which
        keeps sub-raster-pixel accuracy although cv2 drawing takes integers."""
        points = np.asarray(points_m, float).reshape(-1, 2)
        px, py, yaw_deg = self.pose
        cos, sin = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
        dx, dy = points[:, 0] - px, points[:, 1] - py
        ahead, left = dx * cos + dy * sin, -dx * sin + dy * cos  # in the vehicle's ground frame
        cols = (self.y_max - left) / self.resolution_m - 0.5
        rows = (self.x_max - ahead) / self.resolution_m - 0.5
        return np.round(np.stack([cols, rows], axis=1) * 16).astype(np.int32)

    def _on_canvas(self, fixed_points: np.ndarray) -> np.ndarray:
        """Which of (..., K, 2) fixed-point polygons can overlap the raster: painting a whole track every frame
        is slow, and most of it is out of view."""
        rows, cols = self.canvas.shape[:2]
        low, high = fixed_points.min(axis=-2) / 16, fixed_points.max(axis=-2) / 16
        return (high[..., 0] >= 0) & (high[..., 1] >= 0) & (low[..., 0] < cols) & (low[..., 1] < rows)

    def line(self, points_m: Sequence[tuple[float, float]], width_m: float = 0.10,
             rgb: Sequence[int] = YELLOW_ENV1, dash_m: tuple[float, float] | None = None,
             dash_phase_m: float = 0.0) -> Floor:
        """Paint a polyline of centre points ``width_m`` wide, solid or as dashes [on, off] metres.

        ``dash_phase_m`` shifts the dash pattern along the line (how far the pattern has already run at the first
        point). Each straight piece is a filled quadrilateral (square ends, as paint has); joints where the line
        bends are rounded with a disc so bends have no notches.
        """
        pieces = [np.asarray(points_m, float)] if dash_m is None else _dashes(points_m, dash_m, dash_phase_m)
        colour = _bgr(rgb)
        radius = round(width_m / 2 / self.resolution_m * 16)
        for points in pieces:
            steps = np.diff(points, axis=0)
            lengths = np.hypot(steps[:, 0], steps[:, 1])
            keep = lengths > 0
            starts, ends, steps, lengths = points[:-1][keep], points[1:][keep], steps[keep], lengths[keep]
            if not len(lengths):
                continue
            normals = np.stack([-steps[:, 1], steps[:, 0]], axis=1) / lengths[:, None] * (width_m / 2)
            quads = np.stack([starts + normals, ends + normals, ends - normals, starts - normals], axis=1)
            fixed = self._fixed(quads.reshape(-1, 2)).reshape(-1, 4, 2)
            for quad in fixed[self._on_canvas(fixed)]:
                cv2.fillPoly(self.canvas, [quad], colour, cv2.LINE_AA, shift=4)
            headings = np.arctan2(steps[:, 1], steps[:, 0])
            turns = np.abs(np.degrees(np.remainder(np.diff(headings) + math.pi, 2 * math.pi) - math.pi))
            joints = self._fixed(ends[:-1][turns > 1.0])
            for joint in joints[self._on_canvas(joints[:, None, :])]:
                cv2.circle(self.canvas, (int(joint[0]), int(joint[1])), radius, colour, -1, cv2.LINE_AA, shift=4)
        return self

    def rect(self, center_m: tuple[float, float], size_m: tuple[float, float], yaw_deg: float = 0.0,
             rgb: Sequence[int] = BROWN) -> Floor:
        """Paint a filled rectangle (a box or rack footprint, a painted area) of size (along x, along y)."""
        cx, cy = center_m
        yaw = math.radians(yaw_deg)
        corners = []
        for sx, sy in ((1, 1), (1, -1), (-1, -1), (-1, 1)):
            dx, dy = sx * size_m[0] / 2, sy * size_m[1] / 2
            corners.append((cx + dx * math.cos(yaw) - dy * math.sin(yaw), cy + dx * math.sin(yaw) + dy * math.cos(yaw)))
        cv2.fillPoly(self.canvas, [self._fixed(corners)], _bgr(rgb), cv2.LINE_AA, shift=4)
        return self

    def photograph(self, gain: float = 1.0, noise_std: float = 0.0, seed: int = 0) -> np.ndarray:
        """The camera's (H, W, 3) uint8 BGR view; ``gain`` scales brightness (shade), ``noise_std`` adds noise."""
        cam = self.camera
        raster_to_ground = np.array(
            [
                [0.0, -self.resolution_m, self.x_max - 0.5 * self.resolution_m],
                [-self.resolution_m, 0.0, self.y_max - 0.5 * self.resolution_m],
                [0.0, 0.0, 1.0],
            ]
        )
        image = cv2.warpPerspective(self.canvas, cam.ground_to_image() @ raster_to_ground, (cam.width, cam.height),
                                    flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        if gain != 1.0:
            image = cv2.convertScaleAbs(image, alpha=gain)
        if noise_std > 0:
            noise = _noise(image.shape, noise_std, seed % NOISE_PATTERNS)
            image = np.clip(image.astype(np.int16) + noise, 0, 255).astype(np.uint8)
        return image


def _bgr(rgb: Sequence[int]) -> tuple[int, int, int]:
    return int(rgb[2]), int(rgb[1]), int(rgb[0])


def _dashes(points_m: Sequence[tuple[float, float]] | np.ndarray, dash_m: tuple[float, float],
            phase_m: float, sample_m: float = 0.005) -> list[np.ndarray]:
    """The painted pieces, (K, 2) arrays, of a polyline for a dash pattern [on, off] shifted by ``phase_m``."""
    points = np.asarray(points_m, float)
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    # Sample every sample_m, plus the vertices themselves so that corners stay sharp.
    s = np.unique(np.concatenate([np.arange(0.0, along[-1], sample_m), along]))
    samples = np.stack([np.interp(s, along, points[:, 0]), np.interp(s, along, points[:, 1])], axis=1)
    painted = (phase_m + s) % (dash_m[0] + dash_m[1]) < dash_m[0]
    runs = np.split(np.arange(len(s)), np.flatnonzero(np.diff(painted.astype(np.int8))) + 1)
    return [samples[run] for run in runs if painted[run[0]] and len(run) >= 2]


def arc(center_m: tuple[float, float], radius_m: float, start_deg: float, end_deg: float,
        step_deg: float = 3.0) -> list[tuple[float, float]]:
    """Points of a circular arc on the floor, angles counter-clockwise from +x."""
    count = max(2, int(abs(end_deg - start_deg) / step_deg) + 1)
    return [
        (center_m[0] + radius_m * math.cos(math.radians(a)), center_m[1] + radius_m * math.sin(math.radians(a)))
        for a in np.linspace(start_deg, end_deg, count)
    ]


def image_line(offset_px: float, angle_deg: float, width_px: int, size: tuple[int, int] = (320, 240),
               floor_rgb: Sequence[int] = GREY_LIGHT, line_rgb: Sequence[int] = YELLOW_ENV1) -> np.ndarray:
    """A straight line drawn straight in the image: through (centre + offset_px, centre row), ``angle_deg`` from
    the vertical (+ = top leaning right), ``width_px`` wide, from far above the top to far below the bottom."""
    width, height = size
    image = np.empty((height, width, 3), np.uint8)
    image[:] = _bgr(floor_rgb)
    cx, cy = (width - 1) / 2.0 + offset_px, (height - 1) / 2.0
    dx, dy = math.sin(math.radians(angle_deg)), -math.cos(math.radians(angle_deg))
    reach = 2.0 * (width + height)
    ends = [(cx - dx * reach, cy - dy * reach), (cx + dx * reach, cy + dy * reach)]
    points = np.array([[round(x * 16), round(y * 16)] for x, y in ends], np.int32)
    cv2.polylines(image, [points], False, _bgr(line_rgb), width_px, cv2.LINE_AA, shift=4)
    return image
