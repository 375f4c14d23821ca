"""The detector's whole per-frame computation in one object: detection, tracking and the direction decision.

``LineDetector.process(image, frame_seq, stamp_ns)`` turns one (H, W, 3) uint8 BGR frame into a
:class:`FrameResult` holding every field of a ``LineDetection`` message (except the message's own ``seq``) and the
``Command``. The Zenoh shell, the offline ``mavline detect`` command, benchmarks and replays all use it, so they
all compute exactly the same thing. It does no I/O; the only clock it reads is ``time.perf_counter`` to report
its own processing time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from common.messages import Command, LineDetection
from services.detector import detection as line_detection
from services.detector.direction import DirectionState, decide
from services.detector.settings import DetectorSettings
from services.detector.tracking import CentroidTracker, TrackEstimate


@dataclass(frozen=True, eq=False)
class FrameResult:
    """The detector's output for one frame.

    frame_seq/stamp_ns: those of the frame; found: line seen or still predicted; raw: this frame's centroid (cx, cy)
    px or None; filtered: Kalman centroid (cx, cy) px or None when lost; angle_deg: this frame's line direction from
    the vertical (+ = top leans right) or None; segments: Hough segment count; width/height: image size px;
    proc_ms: time spent in ``process``; command: the decision; detection/estimate: the full intermediate results.
    """

    frame_seq: int
    stamp_ns: int
    found: bool
    raw: tuple[float, float] | None
    filtered: tuple[float, float] | None
    angle_deg: float | None
    segments: int
    width: int
    height: int
    proc_ms: float
    command: Command
    detection: line_detection.Detection
    estimate: TrackEstimate

    def line_message(self, seq: int) -> LineDetection:
        """This result as the LINE topic's message, numbered ``seq``."""
        return LineDetection(
            seq=seq,
            frame_seq=self.frame_seq,
            stamp_ns=self.stamp_ns,
            found=self.found,
            raw=self.raw,
            filtered=self.filtered,
            angle_deg=self.angle_deg,
            segments=self.segments,
            width=self.width,
            height=self.height,
            proc_ms=self.proc_ms,
        )


class LineDetector:
    """Owns the detection parameters, the centroid tracker and the direction state of one camera stream."""

    def __init__(self, settings: DetectorSettings) -> None:
        """Raises ValueError for invalid settings (each parameter set checks itself as it is built)."""
        self.settings = settings
        self._detection_params = settings.detection_params()
        self._direction_params = settings.direction_params()
        self._tracker = CentroidTracker(settings.tracker_params())
        self._direction_state = DirectionState()

    def reset(self) -> None:
        """Forget the track and the end-of-line count (a new stream, or an unrelated image)."""
        self._tracker.reset()
        self._direction_state.reset()

    def process(self, image_bgr: np.ndarray, frame_seq: int, stamp_ns: int) -> FrameResult:
        """Detect, track and decide for one (H, W, 3) uint8 BGR frame captured at ``stamp_ns``."""
        started = time.perf_counter()
        detection = line_detection.detect(image_bgr, self._detection_params)
        estimate = self._tracker.update(detection.centroid, stamp_ns)
        command = decide(estimate, detection, self._direction_params, self._direction_state)
        proc_ms = (time.perf_counter() - started) * 1000.0
        return FrameResult(
            frame_seq=frame_seq,
            stamp_ns=stamp_ns,
            found=estimate.found,
            raw=detection.centroid,
            filtered=estimate.centroid,
            angle_deg=detection.angle_deg,
            segments=len(detection.segments),
            width=detection.width,
            height=detection.height,
            proc_ms=proc_ms,
            command=command,
            detection=detection,
            estimate=estimate,
        )
