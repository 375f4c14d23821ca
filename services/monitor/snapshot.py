"""The one camera frame a report shows (figure 6): chosen as the flight goes, without keeping the whole video.

Pure: frames and detections in, the chosen pair out. The frame chosen is the one, while following, with the largest
distance between the raw and the Kalman-filtered centroid (both present): where the filter visibly does its work.
"""

from __future__ import annotations

import collections
import math

from common.messages import CameraImage, LineDetection


class FrameChooser:
    """Keeps the last ``keep_frames`` camera frames (a detection arrives a few frames after its frame at most) and
    the best (frame, detection) pair so far."""

    def __init__(self, keep_frames: int = 16) -> None:
        self._recent: collections.OrderedDict[int, CameraImage] = collections.OrderedDict()
        self._keep = keep_frames
        self.best: tuple[CameraImage, LineDetection] | None = None
        self._best_gap_px = -1.0

    def add_frame(self, image: CameraImage) -> None:
        self._recent[image.seq] = image
        while len(self._recent) > self._keep:
            self._recent.popitem(last=False)

    def add_line(self, line: LineDetection, following: bool) -> None:
        if not following or line.raw is None or line.filtered is None:
            return
        image = self._recent.get(line.frame_seq)
        if image is None:
            return
        gap_px = math.dist(line.raw, line.filtered)
        if gap_px > self._best_gap_px:
            self.best, self._best_gap_px = (image, line), gap_px
