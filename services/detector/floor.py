"""The floor seen by the camera: pixels <-> floor points, and a bird's-eye grid of the line mask.

Frames (all right-handed, metres):

- image: pixel index coordinates, u to the right, v down; the centre of pixel (u, v) is at (u, v).
- camera: OpenCV's, x right, y down, z along the optical axis.
- body: x forward, y left, z up; the camera sits at ``mount_offset_m`` in it, its optical axis in the body's x-z
  plane, ``pitch_deg`` below the body's horizontal (camera_sim's mount, ``services/camera_sim/camera.py``).
- yaw-aligned body frame ("floor frame" here): origin on the floor under the body centre, x forward along the
  heading, y left, z up. The body's attitude in it is R = Ry(pitch) Rx(roll) (pybullet's Euler angles without the
  yaw), and the body centre is at height ``height_m``.

A floor point is where a pixel's ray meets the plane z = 0 of the floor frame. Because the projection takes the
attitude and height of the capture, a straight painted line stays straight whatever the vehicle's roll and pitch.

The camera is a pinhole with square pixels and the principal point at the image centre, the model pybullet renders
with (``computeProjectionMatrixFOV`` with the image's aspect ratio): fx = fy = (width / 2) / tan(hfov / 2).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

NEAR_DEPTH_M = 0.05  # floor points closer than this to the image plane (or behind it) are not seen


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics and mount: image size (px), horizontal field of view, mount pitch below the body's horizontal
    (90 = straight down) and the camera's position in the body frame (m)."""

    width_px: int
    height_px: int
    hfov_deg: float
    pitch_deg: float
    mount_offset_m: tuple[float, float, float]

    @property
    def focal_px(self) -> float:
        return (self.width_px / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def intrinsics(self) -> np.ndarray:
        """K (3, 3): camera coordinates -> homogeneous pixel index coordinates (read-only)."""
        return _intrinsics(self.width_px, self.height_px, self.focal_px)

    @property
    def camera_to_body(self) -> np.ndarray:
        """(3, 3) rotation whose columns are the camera's x (right), y (down) and z (optical axis) in the body
        (read-only)."""
        return _camera_to_body(self.pitch_deg)


# Every frame brings its own CameraModel, nearly always equal to the last one: its matrices are made once.
@functools.lru_cache(maxsize=16)
def _intrinsics(width_px: int, height_px: int, f: float) -> np.ndarray:
    k = np.array([[f, 0.0, width_px / 2.0 - 0.5], [0.0, f, height_px / 2.0 - 0.5], [0.0, 0.0, 1.0]])
    k.flags.writeable = False
    return k


@functools.lru_cache(maxsize=16)
def _camera_to_body(pitch_deg: float) -> np.ndarray:
    pitch = math.radians(pitch_deg)
    forward = np.array([math.cos(pitch), 0.0, -math.sin(pitch)])
    up = np.array([math.sin(pitch), 0.0, math.cos(pitch)])
    right = np.array([0.0, -1.0, 0.0])
    rotation = np.column_stack([right, -up, forward])
    rotation.flags.writeable = False
    return rotation


@dataclass(frozen=True)
class CapturePose:
    """The vehicle at exposure: body centre height above the floor (m), roll and pitch (rad), and, when an odometry
    source gives them, the world position (m) and yaw (rad) of the body; velocity_mps is [vx, vy] in the world."""

    height_m: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    x_m: float | None = None
    y_m: float | None = None
    yaw_rad: float | None = None
    velocity_mps: tuple[float, float] | None = None

    @property
    def has_odometry(self) -> bool:
        return self.x_m is not None and self.y_m is not None and self.yaw_rad is not None

    def tilt(self) -> np.ndarray:
        """(3, 3) body -> floor frame rotation Ry(pitch) Rx(roll)."""
        cr, sr = math.cos(self.roll_rad), math.sin(self.roll_rad)
        cp, sp = math.cos(self.pitch_rad), math.sin(self.pitch_rad)
        roll = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
        pitch = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
        return pitch @ roll


def camera_in_floor_frame(camera: CameraModel, pose: CapturePose) -> tuple[np.ndarray, np.ndarray]:
    """(rotation camera -> floor frame (3, 3), camera position in the floor frame (3,))."""
    tilt = pose.tilt()
    position = np.array([0.0, 0.0, pose.height_m]) + tilt @ np.asarray(camera.mount_offset_m, dtype=float)
    return tilt @ camera.camera_to_body, position


def floor_homography(camera: CameraModel, pose: CapturePose) -> np.ndarray:
    """(3, 3) H with [u, v, 1] ~ H [x, y, 1] for floor points (x, y) of the floor frame."""
    return _homography(camera, *camera_in_floor_frame(camera, pose))


def _homography(camera: CameraModel, rotation: np.ndarray, position: np.ndarray) -> np.ndarray:
    """``floor_homography`` for the camera at ``camera_in_floor_frame``'s (rotation, position)."""
    world_to_camera = rotation.T
    # A floor point X = (x, y, 0) is at world_to_camera (X - position) in camera coordinates.
    columns = np.column_stack([world_to_camera[:, 0], world_to_camera[:, 1], -world_to_camera @ position])
    return camera.intrinsics @ columns


def floor_to_pixels(camera: CameraModel, pose: CapturePose, points_xy: np.ndarray) -> np.ndarray:
    """(N, 2) floor points (m, floor frame) -> (N, 2) pixel index coordinates; NaN for points not in front."""
    points = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    homogeneous = np.column_stack([points, np.ones(len(points))]) @ floor_homography(camera, pose).T
    depth = homogeneous[:, 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        pixels = homogeneous[:, :2] / depth
    pixels[depth[:, 0] <= NEAR_DEPTH_M] = np.nan
    return pixels


def pixels_to_floor(camera: CameraModel, pose: CapturePose, pixels_uv: np.ndarray) -> np.ndarray:
    """(N, 2) pixel index coordinates -> (N, 2) floor points (m, floor frame); NaN where the ray misses the floor."""
    pixels = np.asarray(pixels_uv, dtype=float).reshape(-1, 2)
    rotation, position = camera_in_floor_frame(camera, pose)
    return _rays_to_floor(_camera_rays(camera.intrinsics, pixels), rotation, position)


def _camera_rays(intrinsics: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """(3, N) the rays through the (N, 2) pixels in camera coordinates (K^-1 [u, v, 1])."""
    return np.linalg.solve(intrinsics, np.column_stack([pixels, np.ones(len(pixels))]).T)


def _rays_to_floor(rays_camera: np.ndarray, rotation: np.ndarray, position: np.ndarray) -> np.ndarray:
    """(N, 2) where the (3, N) camera rays of the camera at (rotation, position) meet the floor; NaN for a miss."""
    rays = (rotation @ rays_camera).T  # (N, 3) in the floor frame
    with np.errstate(divide="ignore", invalid="ignore"):
        distance = -position[2] / rays[:, 2]
    points = position[:2] + distance[:, None] * rays[:, :2]
    points[~(distance > 0)] = np.nan
    return points


@dataclass(frozen=True)
class GridSpec:
    """The bird's-eye grid: cell size and the most of the floor frame it may cover (m)."""

    cell_m: float = 0.01
    x_min_m: float = -1.0
    x_max_m: float = 2.0
    y_half_m: float = 1.5

    def __post_init__(self) -> None:
        if not 0.002 <= self.cell_m <= 0.05:
            raise ValueError(f"grid cell_m: {self.cell_m} outside [0.002, 0.05]")
        if not self.x_min_m < 0.0 < self.x_max_m or self.y_half_m <= 0.0:
            raise ValueError("grid extent: need x_min_m < 0 < x_max_m and y_half_m > 0")


@dataclass(frozen=True, eq=False)
class BirdsEye:
    """A mask on the floor: cell (row r, col c) has its centre at x = x_top - (r + 0.5) cell, y = y_left - (c + 0.5)
    cell (the top of the grid is furthest ahead and its left column furthest left, as in the camera image).

    paint: (R, C) bool, line paint; seen: (R, C) bool, the cell is inside the camera's view; cell_m: cell size.
    """

    paint: np.ndarray
    seen: np.ndarray
    x_top_m: float
    y_left_m: float
    cell_m: float

    @functools.cached_property
    def blobs(self) -> tuple[int, np.ndarray]:
        """(count, (R, C) int32 labels) of the paint's connected pieces (8-connected; 0 = no paint)."""
        count, labels = cv2.connectedComponents(self.paint.astype(np.uint8), connectivity=8)
        return count, labels

    def to_floor(self, rows_cols: np.ndarray) -> np.ndarray:
        """(N, 2) float (row, col) -> (N, 2) floor (x, y) m."""
        rc = np.asarray(rows_cols, dtype=float).reshape(-1, 2)
        xy = np.empty_like(rc)
        xy[:, 0] = self.x_top_m - (rc[:, 0] + 0.5) * self.cell_m
        xy[:, 1] = self.y_left_m - (rc[:, 1] + 0.5) * self.cell_m
        return xy

    def to_cells(self, points_xy: np.ndarray) -> np.ndarray:
        """(N, 2) floor (x, y) m -> (N, 2) float (row, col)."""
        xy = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        rc = np.empty_like(xy)
        rc[:, 0] = (self.x_top_m - xy[:, 0]) / self.cell_m - 0.5
        rc[:, 1] = (self.y_left_m - xy[:, 1]) / self.cell_m - 0.5
        return rc

    def nearest_cells(self, points_xy: np.ndarray) -> np.ndarray:
        """(N, 2) floor (x, y) m -> (N, 2) int (row, col) of the cells they lie in (``to_cells`` rounded)."""
        rc = self._top_left - np.asarray(points_xy, dtype=float).reshape(-1, 2)
        rc /= self.cell_m
        rc -= 0.5
        return np.rint(rc, out=rc).astype(int)

    @functools.cached_property
    def _top_left(self) -> np.ndarray:
        return np.array([self.x_top_m, self.y_left_m])

    def seen_at(self, points_xy: np.ndarray, margin_cells: int | np.ndarray = 0) -> np.ndarray:
        """(N,) bool: the floor points lie in a seen cell at least ``margin_cells`` inside the view (every cell
        within ``margin_cells`` rows and columns of it is seen); ``margin_cells``: one for all, or (N,) int."""
        cells = self.nearest_cells(points_xy)
        rows, cols = self.seen.shape
        m = margin_cells
        if not np.ndim(m):
            return self._seen_boxes(cells, int(m))
        inside = (cells[:, 0] >= m) & (cells[:, 0] < rows - m) & (cells[:, 1] >= m) & (cells[:, 1] < cols - m)
        result = np.zeros(len(cells), bool)
        r, c = cells[inside, 0], cells[inside, 1]
        m = m[inside]
        if m.any():
            # The (2m + 1)^2 box around each cell is all seen: its count of seen cells from the summed-area table.
            table = self._seen_sums
            count = table[r + m + 1, c + m + 1] - table[r - m, c + m + 1] - table[r + m + 1, c - m] + table[r - m, c - m]
            result[inside] = count == (2 * m + 1) ** 2
        else:
            result[inside] = self.seen[r, c]
        return result

    def _seen_boxes(self, cells: np.ndarray, m: int) -> np.ndarray:
        """``seen_at`` of the (N, 2) int64 cells with one margin ``m`` for all: each read by one flat gather per
        corner of its box in the summed-area table (a negative index read as unsigned fails the one bound)."""
        rows, cols = self.seen.shape
        if rows <= 2 * m or cols <= 2 * m:
            return np.zeros(len(cells), bool)
        top, left = cells[:, 0] - m, cells[:, 1] - m  # the box's first row and column
        inside = (top.view(np.uint64) < rows - 2 * m) & (left.view(np.uint64) < cols - 2 * m)
        width, k = cols + 1, 2 * m + 1
        corner = np.where(inside, top * width + left, 0)
        table = self._seen_sums.ravel()
        count = table[corner + (k * width + k)] - table[corner + k] - table[corner + k * width] + table[corner]
        inside &= count == k * k
        return inside

    @functools.cached_property
    def _seen_sums(self) -> np.ndarray:
        """(R + 1, C + 1) int32 summed-area table of ``seen``: [r, c] counts the seen cells above and left of (r, c)."""
        return cv2.integral(self.seen.astype(np.uint8), sdepth=cv2.CV_32S)

    def seen_at_cells(self, margin_cells: int, window: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """(R, C) bool: the cells at least ``margin_cells`` inside the view (``seen_at`` for every cell at once); with
        a ``window`` (row0, row1, col0, col1), only its cells (the same as that slice of the whole answer)."""
        m = margin_cells
        rows, cols = self.seen.shape
        row0, row1, col0, col1 = (0, rows, 0, cols) if window is None else window
        if not m:
            return self.seen[row0:row1, col0:col1]
        result = np.zeros((row1 - row0, col1 - col0), bool)
        # The cells whose whole box lies on the grid: rows m .. rows - m - 1, cols likewise (clipped to the window).
        r0, r1, c0, c1 = max(row0, m), min(row1, rows - m), max(col0, m), min(col1, cols - m)
        if r1 > r0 and c1 > c0:
            table, k = self._seen_sums, 2 * m + 1
            # Box of cell (r, c): table rows r - m .. r + m + 1, columns likewise.
            top, bottom, left, right = r0 - m, r1 - m, c0 - m, c1 - m
            count = (table[top + k:bottom + k, left + k:right + k] - table[top:bottom, left + k:right + k]
                     - table[top + k:bottom + k, left:right] + table[top:bottom, left:right])
            result[r0 - row0:r1 - row0, c0 - col0:c1 - col0] = count == k * k
        return result

    @functools.cached_property
    def paint_bounds(self) -> tuple[int, int, int, int] | None:
        """(first row, last row + 1, first col, last col + 1) of the paint's bounding box, or None without paint."""
        rows = np.flatnonzero(self.paint.any(axis=1))
        if len(rows) == 0:
            return None
        cols = np.flatnonzero(self.paint.any(axis=0))
        return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1

    def paint_window(self, margin_cells: int) -> tuple[int, int, int, int] | None:
        """(row0, row1, col0, col1): the paint's bounding box grown by ``margin_cells`` (clipped to the grid), its
        first row and column even; None without paint. Work that reaches no further than the margin (a morphology,
        a distance transform inside the paint) gives on this window what it gives on the whole grid; the even offsets
        keep OpenCV's 2x2-block labelling scan in step with the whole grid's (the same labels, in the same order)."""
        bounds = self.paint_bounds
        if bounds is None:
            return None
        rows, cols = self.paint.shape
        row0, col0 = max(bounds[0] - margin_cells, 0), max(bounds[2] - margin_cells, 0)
        return (row0 - row0 % 2, min(bounds[1] + margin_cells, rows), col0 - col0 % 2,
                min(bounds[3] + margin_cells, cols))

    @functools.cached_property
    def paint_distance_m(self) -> np.ndarray:
        """(R, C) float32: each paint cell's distance to the nearest cell without paint (m; 0 off the paint)."""
        distance = np.zeros(self.paint.shape, np.float32)
        if self._paint_distance_window is not None:
            (row0, row1, col0, col1), inside = self._paint_distance_window
            distance[row0:row1, col0:col1] = inside
        return distance

    @functools.cached_property
    def paint_distance_max3_m(self) -> np.ndarray:
        """(R + 2, C + 2) float32: the largest ``paint_distance_m`` in each cell's 3 x 3 neighbourhood, on the grid
        padded by one cell (cell (r, c) at [r + 1, c + 1]; off the grid counts as 0, as off the paint)."""
        rows, cols = self.paint.shape
        largest = np.zeros((rows + 2, cols + 2), np.float32)
        if self._paint_distance_window is not None:
            # On the paint's window padded by one cell (as the whole grid is): beyond it all is bare floor.
            (row0, row1, col0, col1), inside = self._paint_distance_window
            padded = cv2.copyMakeBorder(inside, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)  # np.pad's, for less
            largest[row0:row1 + 2, col0:col1 + 2] = cv2.dilate(padded, np.ones((3, 3), np.uint8),
                                                               borderType=cv2.BORDER_CONSTANT, borderValue=0)
        return largest

    @functools.cached_property
    def _paint_distance_window(self) -> tuple[tuple[int, int, int, int], np.ndarray] | None:
        """(window, ``paint_distance_m`` on it) for a window of the grid that holds all the paint with a bare margin
        (None without paint): the whole grid's distances there, for a fraction of the cells."""
        window = self.paint_window(DISTANCE_MARGIN_CELLS)
        if window is None:
            return None
        row0, row1, col0, col1 = window
        paint = self.paint[row0:row1, col0:col1].astype(np.uint8)
        return window, cv2.distanceTransform(paint, cv2.DIST_L2, 5) * np.float32(self.cell_m)


# The 5 x 5 distance transform reaches two cells: with that bare margin round the paint (the grid's own edge aside)
# its distances inside the paint are those on the whole grid.
DISTANCE_MARGIN_CELLS = 2


@functools.lru_cache(maxsize=8)
def _image_border(width_px: int, height_px: int) -> np.ndarray:
    """(36, 2) pixel coordinates along the image's outer edge (9 on each side, corners twice); read-only."""
    w, h = width_px, height_px
    border = np.array([[u, v] for u in np.linspace(-0.5, w - 0.5, 9) for v in (-0.5, h - 0.5)]
                      + [[u, v] for u in (-0.5, w - 0.5) for v in np.linspace(-0.5, h - 0.5, 9)])
    border.flags.writeable = False
    return border


@functools.lru_cache(maxsize=8)
def _border_rays(width_px: int, height_px: int, focal_px: float) -> np.ndarray:
    """(3, 36) the camera rays through ``_image_border``: the same for every frame of a camera; read-only."""
    rays = _camera_rays(_intrinsics(width_px, height_px, focal_px), _image_border(width_px, height_px))
    rays.flags.writeable = False
    return rays


def view_extent(camera: CameraModel, pose: CapturePose, grid: GridSpec) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max) m of the floor the image shows, clipped to the grid's limits."""
    return _view_extent(camera, *camera_in_floor_frame(camera, pose), grid)


def _view_extent(camera: CameraModel, rotation: np.ndarray, position: np.ndarray,
                 grid: GridSpec) -> tuple[float, float, float, float]:
    """``view_extent`` for the camera at ``camera_in_floor_frame``'s (rotation, position)."""
    points = _rays_to_floor(_border_rays(camera.width_px, camera.height_px, camera.focal_px), rotation, position)
    missed = np.isnan(points[:, 0])
    # A ray above the horizon sees the floor "at infinity": far ahead, to its side.
    points[missed] = np.array([grid.x_max_m, 0.0])
    x_min = max(float(points[:, 0].min()), grid.x_min_m)
    x_max = min(float(points[:, 0].max()), grid.x_max_m)
    y_min = max(float(points[:, 1].min()), -grid.y_half_m)
    y_max = min(float(points[:, 1].max()), grid.y_half_m)
    if missed.any():
        y_min, y_max = -grid.y_half_m, grid.y_half_m
    return x_min, x_max, y_min, y_max


def birds_eye(mask: np.ndarray, camera: CameraModel, pose: CapturePose, grid: GridSpec) -> BirdsEye:
    """The (H, W) uint8 line mask (0/255) warped onto the floor grid around what the camera sees."""
    rotation, position = camera_in_floor_frame(camera, pose)
    x_min, x_max, y_min, y_max = _view_extent(camera, rotation, position, grid)
    cell = grid.cell_m
    x_top = math.ceil(x_max / cell) * cell
    y_left = math.ceil(y_max / cell) * cell
    rows = max(1, int(math.ceil((x_top - x_min) / cell)))
    cols = max(1, int(math.ceil((y_left - y_min) / cell)))
    # Grid (col, row, 1) -> floor (x, y, 1) -> image (u, v, 1).
    grid_to_floor = np.array([[0.0, -cell, x_top - 0.5 * cell], [-cell, 0.0, y_left - 0.5 * cell], [0.0, 0.0, 1.0]])
    grid_to_image = _homography(camera, rotation, position) @ grid_to_floor
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    paint = cv2.warpPerspective(mask, grid_to_image, (cols, rows), flags=flags, borderValue=0) >= 128
    # Seen: the cell's floor point is in front of the camera and inside the image.
    depth_row = grid_to_image[2]
    # A row of column indices and a column of row indices: broadcast, the same sums as on a full mesh.
    cc, rr = np.arange(cols, dtype=float)[None, :], np.arange(rows, dtype=float)[:, None]
    depth = depth_row[0] * cc + depth_row[1] * rr + depth_row[2]
    seen = depth > NEAR_DEPTH_M
    np.maximum(depth, 1e-9, out=depth)
    for row, limit in ((0, camera.width_px - 0.5), (1, camera.height_px - 0.5)):  # u, then v, in place
        coordinate = grid_to_image[row, 0] * cc + grid_to_image[row, 1] * rr + grid_to_image[row, 2]
        np.divide(coordinate, depth, out=coordinate)
        seen &= coordinate >= -0.5
        seen &= coordinate <= limit
    paint &= seen
    return BirdsEye(paint, seen, x_top, y_left, cell)
