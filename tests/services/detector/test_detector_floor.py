"""The floor projection: frames rendered by camera_sim's own camera of lines at known places come back to those
places on the floor (within 2 cm), whatever the vehicle's height, roll and pitch (up to 20 degrees)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from services.detector import floor

from rendered_frames import CAMERA, Scene, line, line_mask, to_world

LINE_A, LINE_B = np.array([-3.0, 0.2]), np.array([3.0, 0.6])  # a straight line crossing the view at an angle
TOLERANCE_M = 0.02
TWENTY_DEG = math.radians(20.0)

POSES = [  # x, y, z, roll, pitch, yaw
    (0.0, 0.0, 1.0, 0.0, 0.0, 0.0),
    (0.3, 0.1, 1.0, TWENTY_DEG, 0.0, 0.2),
    (0.0, 0.5, 1.0, -TWENTY_DEG, 0.0, -0.3),
    (0.0, 0.3, 1.0, 0.0, TWENTY_DEG, 0.1),  # nose down: the camera looks under and behind the vehicle
    (0.0, 0.0, 1.0, 0.0, -TWENTY_DEG, 0.4),  # nose up (braking): it looks further ahead
    (-0.2, 0.0, 0.7, 0.25, -0.25, -0.2),
    (0.0, 0.5, 1.4, -0.25, 0.3, 0.0),
]


@pytest.fixture(scope="module")
def scene():
    scene = Scene([line([LINE_A, LINE_B], width_m=0.10)])
    yield scene
    scene.close()


def _offsets(points_world: np.ndarray) -> np.ndarray:
    """Signed distance (m) of world points from the painted centreline."""
    direction = (LINE_B - LINE_A) / np.linalg.norm(LINE_B - LINE_A)
    normal = np.array([-direction[1], direction[0]])
    return (points_world - LINE_A) @ normal


@pytest.mark.parametrize("pose", POSES, ids=lambda p: "x%.1f,y%.1f,z%.1f,r%.2f,p%.2f,yaw%.1f" % p)
def test_rendered_line_lands_on_its_floor_position(scene: Scene, pose: tuple[float, ...]) -> None:
    x, y, z, roll, pitch, yaw = pose
    mask = line_mask(scene.render(x, y, z, roll, pitch, yaw))
    rows, cols = np.nonzero(mask)
    assert len(rows) > 500, "the line should be in view"
    capture = floor.CapturePose(z, roll, pitch)
    points = to_world(floor.pixels_to_floor(CAMERA, capture, np.column_stack([cols, rows])), x, y, yaw)
    offsets = _offsets(points)
    # The mask spans the painted width: its middle is the centreline, and its edges half a width either side.
    assert abs(float(np.median(offsets))) <= TOLERANCE_M
    assert float(offsets.max()) == pytest.approx(0.05, abs=TOLERANCE_M)
    assert float(offsets.min()) == pytest.approx(-0.05, abs=TOLERANCE_M)
    # Straight stays straight: the mask's middle along the line has no bend (binned along the line; the ends,
    # where the image border cuts the stripe obliquely, left out).
    direction = (LINE_B - LINE_A) / np.linalg.norm(LINE_B - LINE_A)
    along = (points - LINE_A) @ direction
    span = along.max() - along.min()
    bins = np.linspace(along.min() + 0.15 * span, along.max() - 0.15 * span, 7)
    middles = [np.median(offsets[(along >= lo) & (along < hi)]) for lo, hi in zip(bins[:-1], bins[1:])
               if np.count_nonzero((along >= lo) & (along < hi)) > 30]
    assert max(abs(m) for m in middles) <= TOLERANCE_M


@pytest.mark.parametrize("pose", POSES[:4])
def test_birds_eye_grid_puts_the_paint_where_it_is(scene: Scene, pose: tuple[float, ...]) -> None:
    x, y, z, roll, pitch, yaw = pose
    mask = line_mask(scene.render(x, y, z, roll, pitch, yaw))
    view = floor.birds_eye(mask, CAMERA, floor.CapturePose(z, roll, pitch), floor.GridSpec())
    cells = np.argwhere(view.paint)
    assert len(cells) > 300
    offsets = _offsets(to_world(view.to_floor(cells), x, y, yaw))
    assert abs(float(np.median(offsets))) <= TOLERANCE_M
    assert np.all(np.abs(offsets) <= 0.05 + TOLERANCE_M)
    assert view.seen.sum() > view.paint.sum() and not np.any(view.paint & ~view.seen)


def test_pixels_and_floor_points_round_trip() -> None:
    capture = floor.CapturePose(1.1, 0.2, -0.15)
    pixels = np.array([[0.0, 239.0], [160.0, 120.0], [319.0, 100.0], [40.0, 200.0]])
    points = floor.pixels_to_floor(CAMERA, capture, pixels)
    assert not np.isnan(points).any()
    np.testing.assert_allclose(floor.floor_to_pixels(CAMERA, capture, points), pixels, atol=1e-6)


def test_image_centre_of_the_level_camera_is_where_camera_sim_says() -> None:
    # camera_sim's footprint: the lens 0.95 m up, pitched 70 degrees: the image centre is 0.95 / tan(70) ahead.
    centre = floor.pixels_to_floor(CAMERA, floor.CapturePose(1.0), np.array([[159.5, 119.5]]))[0]
    assert centre[0] == pytest.approx(0.95 / math.tan(math.radians(70.0)), abs=1e-9)
    assert centre[1] == pytest.approx(0.0, abs=1e-9)


def test_rays_above_the_horizon_miss_the_floor() -> None:
    camera = floor.CameraModel(320, 240, 70.0, 10.0, (0.0, 0.0, -0.05))  # nearly level: the top rows see the sky
    points = floor.pixels_to_floor(camera, floor.CapturePose(1.0), np.array([[160.0, 0.0], [160.0, 239.0]]))
    assert np.isnan(points[0]).all() and not np.isnan(points[1]).any()


def test_largest_paint_distance_around_each_cell_is_the_3x3_maximum() -> None:
    # paint_distance_max3_m serves the half-width probes of the fold test; it must be the plain 3 x 3 maximum, with
    # cells off the grid counting as bare floor.
    rng = np.random.default_rng(7)
    for _ in range(50):
        rows, cols = (int(n) for n in rng.integers(3, 40, 2))
        paint = rng.random((rows, cols)) < 0.6
        view = floor.BirdsEye(paint, np.ones_like(paint), 1.0, 0.5, 0.01)
        distance = np.pad(view.paint_distance_m, 1)
        expected = np.zeros_like(distance)
        for r in range(rows + 2):
            for c in range(cols + 2):
                expected[r, c] = distance[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2].max()
        assert np.array_equal(view.paint_distance_max3_m, expected)


def random_patch_view(rng: np.random.Generator) -> floor.BirdsEye:
    """A grid of 3-60 cells a side with random paint in a random box of it (at the grid's edge too) and a random
    seen mask."""
    rows, cols = (int(n) for n in rng.integers(3, 60, 2))
    paint = np.zeros((rows, cols), bool)
    r0, c0 = int(rng.integers(0, rows)), int(rng.integers(0, cols))
    r1, c1 = int(rng.integers(r0, rows + 1)), int(rng.integers(c0, cols + 1))
    paint[r0:r1, c0:c1] = rng.random((r1 - r0, c1 - c0)) < rng.uniform(0.3, 1.0)
    return floor.BirdsEye(paint, rng.random((rows, cols)) < 0.9, 1.0, 0.5, 0.01)


def test_paint_distances_on_the_paints_window_are_the_whole_grids() -> None:
    # The distances are computed on the paint's bounding box with a bare margin: the same as on the whole grid.
    rng = np.random.default_rng(11)
    for _ in range(1000):
        view = random_patch_view(rng)
        whole = cv2.distanceTransform(view.paint.astype(np.uint8), cv2.DIST_L2, 5) * np.float32(view.cell_m)
        assert np.array_equal(view.paint_distance_m, whole)
        largest = cv2.dilate(np.pad(whole, 1), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT,
                             borderValue=0)
        assert np.array_equal(view.paint_distance_max3_m, largest)


def test_nearest_cells_are_the_rounded_cell_coordinates() -> None:
    rng = np.random.default_rng(13)
    view = floor.BirdsEye(np.zeros((50, 70), bool), np.ones((50, 70), bool), 1.23, 0.47, 0.01)
    points = rng.uniform(-1.0, 2.0, size=(5000, 2))
    cells = view.nearest_cells(points)
    assert cells.dtype == np.int64 and np.array_equal(cells, np.rint(view.to_cells(points)).astype(int))


def test_seen_at_cells_on_a_window_is_that_slice_of_the_whole_answer() -> None:
    rng = np.random.default_rng(12)
    for _ in range(500):
        view = random_patch_view(rng)
        rows, cols = view.seen.shape
        row0, col0 = int(rng.integers(0, rows)), int(rng.integers(0, cols))
        window = (row0, int(rng.integers(row0, rows + 1)), col0, int(rng.integers(col0, cols + 1)))
        for margin in (0, 1, 3, 6):
            whole = view.seen_at_cells(margin)
            assert np.array_equal(view.seen_at_cells(margin, window),
                                  whole[window[0]:window[1], window[2]:window[3]])


def test_seen_at_with_a_margin_per_point_is_seen_at_with_each_margin() -> None:
    """seen_at's margins given per point answer as one call per margin; a margin is a box of cells all seen."""
    rng = np.random.default_rng(7)
    seen = np.zeros((60, 80), bool)
    seen[5:50, 10:70] = True
    seen[20:30, 30:40] = False  # a hole
    view = floor.BirdsEye(seen.copy(), seen, 0.6, 0.8, 0.01)
    points = view.to_floor(np.vstack([rng.uniform(-2, 82, size=(380, 2)), rng.uniform(-500, 500, size=(20, 2))]))
    margins = rng.integers(0, 7, size=400)
    each = np.array([view.seen_at(p[None, :], margin_cells=int(m))[0] for p, m in zip(points, margins)])
    assert np.array_equal(view.seen_at(points, margin_cells=margins), each)
    cells = np.rint(view.to_cells(points)).astype(int)
    for (r, c), m, answer in zip(cells, margins, each):
        box = seen[max(r - m, 0):r + m + 1, max(c - m, 0):c + m + 1]
        inside = m <= r < seen.shape[0] - m and m <= c < seen.shape[1] - m
        assert answer == (inside and bool(box.all())), f"cell {(r, c)}, margin {m}"
