"""detection.py on drawn frames with known answers: where the line is, its angle, what is not a line, geometry."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from detector_frames import (
    BLUE,
    BROWN,
    GREY_DARK,
    GREY_LIGHT,
    RACK_GREY,
    RED,
    WHITE,
    YELLOW_ENV1,
    YELLOW_ENV2,
    Camera,
    Floor,
    image_line,
)
from services.detector import detection
from services.detector.settings import DetectorSettings

PARAMS = DetectorSettings().detection_params()

# Probabilistic Hough sometimes returns one edge of a line twice (a staircase edge votes again), which pulls the
# length-weighted centroid towards that edge by up to about a quarter of the line's width.
MAX_CENTROID_ERR_PX = 8.0
MAX_ANGLE_ERR_DEG = 2.0
ORANGE = (255, 165, 0)  # safety orange, H 19: just outside the shipped hue band


def _point_to_line_px(point: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    """Distance from ``point`` to the infinite image line through a and b."""
    (px, py), (ax, ay), (bx, by) = point, a, b
    return abs((bx - ax) * (ay - py) - (ax - px) * (by - ay)) / math.hypot(bx - ax, by - ay)


# --- image-space lines: exact centroid and angle ------------------------------------------------------------------
CASES = [
    (offset, angle, width)
    for offset in (-100, -40, 0, 40, 100)
    for angle in (-30, -10, 0, 10, 30)
    for width in (8, 12, 30)
    # keep the line crossing the top and bottom borders, so its visible middle is the image's middle row
    if abs(offset) + 120 * math.tan(math.radians(abs(angle))) + width < 155
]


@pytest.mark.parametrize(("offset_px", "angle_deg", "width_px"), CASES)
def test_centroid_and_angle_of_a_drawn_line(offset_px: float, angle_deg: float, width_px: int) -> None:
    found = detection.detect(image_line(offset_px, angle_deg, width_px), PARAMS)
    assert found.found and found.centroid is not None and found.angle_deg is not None
    expected = (159.5 + offset_px, 119.5)
    error = math.dist(found.centroid, expected)
    assert error <= MAX_CENTROID_ERR_PX, f"expected centroid {expected}, got {found.centroid} ({error:.1f} px)"
    assert abs(found.angle_deg - angle_deg) <= MAX_ANGLE_ERR_DEG, f"expected {angle_deg} deg, got {found.angle_deg}"


def test_angle_sign_top_leaning_right_is_positive() -> None:
    assert detection.detect(image_line(0, 20, 12), PARAMS).angle_deg > 0
    assert detection.detect(image_line(0, -20, 12), PARAMS).angle_deg < 0


def test_centroid_and_angle_average_undirected_segments() -> None:
    # The same segment in both orders, and two near-horizontal segments either side of +-90 degrees.
    both_ways = np.array([[0, 10, 10, 0], [10, 0, 0, 10]], np.float32)
    centroid, angle = detection.centroid_and_angle(both_ways)
    assert centroid == pytest.approx((5.0, 5.0)) and angle == pytest.approx(45.0)
    near_horizontal = np.array([[0, 0, 100, 5], [0, 5, 100, 0]], np.float32)
    _, angle = detection.centroid_and_angle(near_horizontal)
    assert abs(angle) == pytest.approx(90.0), f"expected +-90 deg, got {angle}"
    # Longer segments weigh more.
    centroid, _ = detection.centroid_and_angle(np.array([[0, 0, 0, 30], [10, 0, 10, 10]], np.float32))
    assert centroid[0] == pytest.approx(2.5)


# --- perspective frames: the warehouse floor seen by the vehicle's camera --------------------------------------------
@pytest.mark.parametrize("floor_rgb", [GREY_LIGHT, GREY_DARK])
@pytest.mark.parametrize("line_rgb", [YELLOW_ENV1, YELLOW_ENV2])
@pytest.mark.parametrize("width_m", [0.10, 0.19])
@pytest.mark.parametrize("gain", [0.6, 1.0])
def test_line_on_the_floor_is_found_where_it_is(floor_rgb, line_rgb, width_m: float, gain: float) -> None:
    camera = Camera()
    lateral_m = 0.12  # left of the vehicle
    floor = Floor(camera, floor_rgb).line([(-1.0, lateral_m), (3.0, lateral_m)], width_m, line_rgb)
    found = detection.detect(floor.photograph(gain=gain, noise_std=3.0), PARAMS)
    assert found.found and found.centroid is not None
    near, far = camera.project(0.0, lateral_m), camera.project(1.0, lateral_m)
    error = _point_to_line_px(found.centroid, near, far)
    assert error <= MAX_CENTROID_ERR_PX, f"centroid {found.centroid} is {error:.1f} px off the painted centreline"
    assert found.centroid[0] < camera.width / 2, "a line left of the vehicle must appear left of the image centre"


def test_line_width_matches_the_brief() -> None:
    # A 0.10 m line seen from 1 m is about 25-35 px wide at the bottom of a 320x240 image (70 deg HFOV, 70 deg pitch).
    mask = detection.clean(detection.threshold(Floor().line([(-1, 0), (3, 0)]).photograph(), PARAMS), PARAMS)
    bottom_width = int(np.count_nonzero(mask[-1]))
    assert 22 <= bottom_width <= 35, f"expected 22-35 px, got {bottom_width}"


@pytest.mark.parametrize("floor_rgb", [GREY_LIGHT, GREY_DARK])
def test_other_markings_racks_and_boxes_are_not_a_line(floor_rgb) -> None:
    floor = Floor(floor_rgb=floor_rgb)
    floor.line([(0.2, -1.0), (0.2, 1.0)], 0.10, WHITE)
    floor.line([(-0.5, 0.3), (1.5, 0.3)], 0.10, BLUE)
    floor.line([(-0.5, -0.6), (1.5, 0.0)], 0.10, RED)
    floor.line([(0.8, -1.0), (0.8, 1.0)], 0.10, ORANGE)
    floor.rect((0.6, -0.3), (0.5, 0.5), 20.0, BROWN)
    floor.rect((0.9, 0.6), (0.6, 1.5), 0.0, RACK_GREY)
    # No gain above 1: channels clipping at 255 shift hues (overexposed orange turns into yellow, H 25).
    for gain in (0.6, 0.8, 1.0):
        found = detection.detect(floor.photograph(gain=gain, noise_std=3.0), PARAMS)
        assert not found.found, f"gain {gain}: detected {len(found.segments)} segments in a frame with no yellow"
        assert found.mask_coverage < 0.001


def test_line_among_markings_is_still_where_it_is() -> None:
    camera = Camera()
    floor = Floor(camera).line([(-1.0, 0.0), (3.0, 0.0)])
    floor.line([(0.5, -2.0), (0.5, 2.0)], 0.10, WHITE)
    floor.rect((0.8, -0.5), (0.4, 0.4), 20.0, BROWN)
    floor.rect((0.3, 0.6), (0.3, 0.8), 0.0, BLUE)
    found = detection.detect(floor.photograph(noise_std=3.0), PARAMS)
    assert found.found and abs(found.centroid[0] - camera.project(0.0, 0.0)[0]) <= MAX_CENTROID_ERR_PX


def test_blank_floor_finds_nothing() -> None:
    found = detection.detect(Floor().photograph(noise_std=3.0), PARAMS)
    assert not found.found and found.centroid is None and found.angle_deg is None
    assert found.segments.shape == (0, 4) and found.bbox is None and found.top_row is None


# --- geometry for the end-of-line decision ----------------------------------------------------------------------
def _mask_frame(*rectangles: tuple[int, int, int, int]) -> np.ndarray:
    """A grey 320x240 frame with yellow filled rectangles (x0, y0, x1, y1)."""
    image = np.full((240, 320, 3), 178, np.uint8)
    for x0, y0, x1, y1 in rectangles:
        cv2.rectangle(image, (x0, y0), (x1, y1), (0, 215, 255), -1)
    return image


def test_geometry_of_a_line_ending_mid_image() -> None:
    found = detection.detect(_mask_frame((150, 140, 175, 239)), PARAMS)
    assert found.found
    assert (found.top_row, found.bottom_row) == (140, 239)
    assert found.touches_bottom and not (found.touches_top or found.touches_left or found.touches_right)
    assert found.bottom_strands == 1


def test_geometry_of_two_strands_and_borders() -> None:
    found = detection.detect(_mask_frame((0, 100, 30, 239), (200, 0, 230, 239), (290, 50, 319, 60)), PARAMS)
    assert found.touches_left and found.touches_right and found.touches_top and found.touches_bottom
    assert found.bottom_strands == 2


def test_stages_expose_every_intermediate_image() -> None:
    stages = detection.detect_stages(image_line(0, 0, 20), PARAMS)
    for image in (stages.colour_mask, stages.mask, stages.edges):
        assert image.shape == (240, 320) and image.dtype == np.uint8
    assert stages.edges.any() and stages.detection.found


def test_hough_returning_none_means_no_segments(monkeypatch: pytest.MonkeyPatch) -> None:
    # Older OpenCV versions return None instead of an empty array.
    monkeypatch.setattr(detection.cv2, "HoughLinesP", lambda *args, **kwargs: None)
    found = detection.detect(image_line(0, 0, 20), PARAMS)
    assert not found.found and found.segments.shape == (0, 4)


def test_rejects_an_image_that_is_not_bgr() -> None:
    with pytest.raises(ValueError, match="uint8 BGR"):
        detection.detect(np.zeros((240, 320), np.uint8), PARAMS)


def test_second_hue_band_is_or_ed_in() -> None:
    red_line = image_line(0, 0, 20, line_rgb=(220, 20, 30))
    assert not detection.detect(red_line, PARAMS).found
    two_bands = DetectorSettings(hsv_lower2=(170, 100, 100), hsv_upper2=(179, 255, 255)).detection_params()
    assert detection.detect(red_line, two_bands).found
