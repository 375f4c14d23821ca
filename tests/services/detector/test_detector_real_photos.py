"""The detector on 21 real camera frames of a yellow-green line on concrete (motion blur, glare), with labels.

``labels.json`` gives three points on the line's centre (near, middle, far) per file. The centroid error is the
distance from the raw centroid to that polyline; the angle error compares with the near-to-far direction.
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
from pathlib import Path

import cv2
import numpy as np
import pytest

from common.track import Route
from services.detector import detection
from services.detector.direction import looks_like_end
from services.detector.settings import DetectorSettings

PHOTOS = Path(__file__).resolve().parents[2] / "data" / "real_lines"
LABELS: dict[str, list[list[int]]] = json.loads((PHOTOS / "labels.json").read_text())

# Measured with the shipped defaults: centroid error median 3.8 px, max 11.2 px; angle error median 13 deg.
MAX_MEDIAN_CENTROID_ERR_PX = 6.0
MAX_CENTROID_ERR_PX = 15.0
MAX_MEDIAN_ANGLE_ERR_DEG = 20.0

# The paper's literal parameters.
PAPER = dataclasses.replace(
    DetectorSettings(),
    hsv_lower=(18, 94, 140),
    hsv_upper=(48, 255, 255),
    morph_kernel_px=3,
    erode_iterations=1,
    dilate_iterations=1,
    canny_low=75.0,
    canny_high=150.0,
    hough_threshold=50,
    hough_min_line_length_px=0.0,
    hough_max_line_gap_px=50.0,
)


def _photos() -> dict[str, np.ndarray]:
    images = {name: cv2.imread(str(PHOTOS / name)) for name in sorted(LABELS)}
    assert len(images) == 21 and all(image is not None for image in images.values())
    return images


IMAGES = _photos()


def distance_to_polyline(point: tuple[float, float], polyline: list[list[int]]) -> float:
    """Pixels from ``point`` to the labelled polyline (the route geometry of common.track does the same in metres)."""
    return Route(np.asarray(polyline, float), closed=False).project(point)[1]


def labelled_angle_deg(polyline: list[list[int]]) -> float:
    (near_x, near_y), _, (far_x, far_y) = polyline
    return math.degrees(math.atan2(far_x - near_x, -(far_y - near_y)))


def detect_all(settings: DetectorSettings, gain: float = 1.0) -> dict[str, detection.Detection]:
    params = settings.detection_params()
    return {
        name: detection.detect(image if gain == 1.0 else cv2.convertScaleAbs(image, alpha=gain), params)
        for name, image in IMAGES.items()
    }


def test_the_papers_literal_parameters_find_no_line() -> None:
    found = [name for name, result in detect_all(PAPER).items() if result.found]
    assert found == [], f"the paper's parameters were expected to find nothing, found {found}"


def test_shipped_defaults_find_the_line_in_every_photo_close_to_the_label() -> None:
    results = detect_all(DetectorSettings())
    missed = [name for name, result in results.items() if not result.found]
    assert missed == []
    errors = {name: distance_to_polyline(result.centroid, LABELS[name]) for name, result in results.items()}
    assert statistics.median(errors.values()) <= MAX_MEDIAN_CENTROID_ERR_PX, errors
    worst = max(errors, key=errors.get)
    assert errors[worst] <= MAX_CENTROID_ERR_PX, f"{worst}: centroid {errors[worst]:.1f} px from the labelled line"
    angle_errors = [abs(result.angle_deg - labelled_angle_deg(LABELS[name])) for name, result in results.items()]
    assert statistics.median(angle_errors) <= MAX_MEDIAN_ANGLE_ERR_DEG


@pytest.mark.parametrize("gain", [0.7, 1.3])
def test_shipped_defaults_survive_a_darker_and_a_brighter_exposure(gain: float) -> None:
    results = detect_all(DetectorSettings(), gain)
    missed = [name for name, result in results.items() if not result.found]
    assert missed == [], f"gain {gain}: no line in {missed}"
    errors = [distance_to_polyline(result.centroid, LABELS[name]) for name, result in results.items()]
    assert max(errors) <= MAX_CENTROID_ERR_PX * 1.5


def test_no_real_photo_of_a_continuing_line_looks_like_an_end() -> None:
    params = DetectorSettings().direction_params()
    ends = [name for name, result in detect_all(DetectorSettings()).items() if looks_like_end(result, params)]
    assert ends == []
