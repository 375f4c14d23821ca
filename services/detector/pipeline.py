"""The detector's whole per-frame computation in one object: detection, tracking and the direction decision.

``LineDetector.process(image, frame_seq, stamp_ns)`` turns one (H, W, 3) uint8 BGR frame into a
:class:`FrameResult`: every field of a ``LineDetection`` message (except the message's own ``seq``) and the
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
    """The detector's output for one frame: the frame's ``frame_seq`` and ``stamp_ns``, the time spent in
    ``process`` (``proc_ms``), the decision, and the full detection and track estimate. The properties are the
    fields of the LINE message, named as there."""

    frame_seq: int
    stamp_ns: int
    proc_ms: float
    command: Command
    detection: line_detection.Detection
    estimate: TrackEstimate

    @property
    def found(self) -> bool:
        """The line was seen in this frame or is still being predicted."""
        return self.estimate.found

    @property
    def raw(self) -> tuple[float, float] | None:
        """This frame's centroid (cx, cy) px, or None."""
        return self.detection.centroid

    @property
    def filtered(self) -> tuple[float, float] | None:
        """The Kalman centroid (cx, cy) px, or None when the track is lost."""
        return self.estimate.centroid

    @property
    def angle_deg(self) -> float | None:
        """This frame's line direction from the vertical (+ = top leans right), or None."""
        return self.detection.angle_deg

    @property
    def segments(self) -> int:
        """Number of Hough segments in this frame."""
        return len(self.detection.segments)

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
            width=self.detection.width,
            height=self.detection.height,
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
        return FrameResult(frame_seq, stamp_ns, proc_ms, command, detection, estimate)
