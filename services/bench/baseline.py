"""The paper's detector written straight, with the paper's literal parameters and no optimisation: the baseline
that ``mavline bench`` compares the shipped detector with.

Same stage order as the shipped pipeline (``services/detector``), so each stage's cost compares like with like:

    threshold   cv2.cvtColor(BGR -> HSV), cv2.inRange([18, 94, 140], [48, 255, 255])
    morphology  cv2.erode then cv2.dilate, 3 x 3 kernel, one iteration each
    canny       cv2.Canny(75, 150)
    hough       cv2.HoughLinesP(rho 1 px, theta 1 degree, threshold 50, maxLineGap 50)
    filter      centroid of the segments' midpoints (a Python loop), a constant-velocity Kalman filter written out
                in numpy matrices (rebuilt every frame), and the direction from the filtered centroid's offset

Nothing here is reused by the service; it exists only to be timed. Images are (H, W, 3) uint8 BGR arrays, pixels
in the image frame (x right, y down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

# The paper's parameters (Soh & Ho), as literally as it gives them.
PAPER_HSV_LOWER = (18, 94, 140)
PAPER_HSV_UPPER = (48, 255, 255)
PAPER_KERNEL_PX = 3
PAPER_CANNY_LOW, PAPER_CANNY_HIGH = 75, 150
PAPER_HOUGH_RHO_PX = 1
PAPER_HOUGH_THETA_RAD = math.pi / 180.0
PAPER_HOUGH_THRESHOLD = 50
PAPER_HOUGH_MAX_LINE_GAP_PX = 50
# Not in the paper: the same noise figures and dead band the shipped detector started from, so both filters do the
# same amount of arithmetic.
BASELINE_PROCESS_VAR = 1.0e6  # px^2/s^4
BASELINE_MEASUREMENT_VAR = 16.0  # px^2
BASELINE_DEAD_BAND_FRAC = 0.1
NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class BaselineResult:
    """What the baseline says about one frame: the raw centroid (px) or None, the filtered one, and the direction
    (forward, left, right or search)."""

    raw: tuple[float, float] | None
    filtered: tuple[float, float] | None
    direction: str
    segments: int


class PaperBaseline:
    """The paper's pipeline, one method per stage; ``process`` runs them all for one frame."""

    def __init__(self) -> None:
        self.state: np.ndarray | None = None  # (4, 1): cx, cy px, vx, vy px/s
        self.covariance: np.ndarray | None = None  # (4, 4)
        self.last_stamp_ns = 0

    def threshold(self, image_bgr: np.ndarray) -> np.ndarray:
        hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
        return cv2.inRange(hsv, np.array(PAPER_HSV_LOWER, np.uint8), np.array(PAPER_HSV_UPPER, np.uint8))

    def morphology(self, mask: np.ndarray) -> np.ndarray:
        kernel = np.ones((PAPER_KERNEL_PX, PAPER_KERNEL_PX), np.uint8)
        eroded = cv2.erode(mask, kernel, iterations=1)
        return cv2.dilate(eroded, kernel, iterations=1)

    def canny(self, mask: np.ndarray) -> np.ndarray:
        return cv2.Canny(mask, PAPER_CANNY_LOW, PAPER_CANNY_HIGH)

    def hough(self, edge_map: np.ndarray) -> list[tuple[float, float, float, float]]:
        lines = cv2.HoughLinesP(edge_map, PAPER_HOUGH_RHO_PX, PAPER_HOUGH_THETA_RAD, PAPER_HOUGH_THRESHOLD,
                                maxLineGap=PAPER_HOUGH_MAX_LINE_GAP_PX)
        segments = []
        if lines is not None:
            for line in lines:
                x1, y1, x2, y2 = (float(v) for v in np.ravel(line))
                segments.append((x1, y1, x2, y2))
        return segments

    def filter(self, segments: list[tuple[float, float, float, float]], width: int, stamp_ns: int) -> BaselineResult:
        raw = None
        if segments:
            sum_x = sum_y = 0.0
            for x1, y1, x2, y2 in segments:
                sum_x += (x1 + x2) / 2.0
                sum_y += (y1 + y2) / 2.0
            raw = (sum_x / len(segments), sum_y / len(segments))
        filtered = self._kalman(raw, stamp_ns)
        if filtered is None:
            direction = "search"
        else:
            offset = (filtered[0] - width / 2.0) / width
            direction = "left" if offset < -BASELINE_DEAD_BAND_FRAC else (
                "right" if offset > BASELINE_DEAD_BAND_FRAC else "forward")
        return BaselineResult(raw, filtered, direction, len(segments))

    def process(self, image_bgr: np.ndarray, stamp_ns: int) -> BaselineResult:
        mask = self.threshold(image_bgr)
        cleaned = self.morphology(mask)
        edge_map = self.canny(cleaned)
        segments = self.hough(edge_map)
        return self.filter(segments, image_bgr.shape[1], stamp_ns)

    def _kalman(self, measurement: tuple[float, float] | None, stamp_ns: int) -> tuple[float, float] | None:
        """Predict to ``stamp_ns`` and fold in the measurement; None while there is no track."""
        if self.state is None:
            if measurement is None:
                return None
            self.state = np.array([[measurement[0]], [measurement[1]], [0.0], [0.0]])
            self.covariance = np.diag([BASELINE_MEASUREMENT_VAR] * 2 + [300.0**2] * 2)
            self.last_stamp_ns = stamp_ns
            return measurement
        assert self.covariance is not None
        dt = (stamp_ns - self.last_stamp_ns) / NS_PER_S
        self.last_stamp_ns = stamp_ns
        transition = np.array([[1.0, 0.0, dt, 0.0], [0.0, 1.0, 0.0, dt], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        # Discrete white-noise acceleration, per axis [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] x variance.
        q = BASELINE_PROCESS_VAR
        noise = np.array([[dt**4 / 4, 0.0, dt**3 / 2, 0.0], [0.0, dt**4 / 4, 0.0, dt**3 / 2],
                          [dt**3 / 2, 0.0, dt**2, 0.0], [0.0, dt**3 / 2, 0.0, dt**2]]) * q
        self.state = transition @ self.state
        self.covariance = transition @ self.covariance @ transition.T + noise
        if measurement is not None:
            observe = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
            measurement_noise = np.eye(2) * BASELINE_MEASUREMENT_VAR
            innovation = np.array([[measurement[0]], [measurement[1]]]) - observe @ self.state
            innovation_cov = observe @ self.covariance @ observe.T + measurement_noise
            gain = self.covariance @ observe.T @ np.linalg.inv(innovation_cov)
            self.state = self.state + gain @ innovation
            self.covariance = (np.eye(4) - gain @ observe) @ self.covariance
        return float(self.state[0, 0]), float(self.state[1, 0])
