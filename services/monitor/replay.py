"""Replay's pure part: which recorded messages to send, when, and how a fresh detector's answers compare with the
recorded ones. No Zenoh, no clock: the shell (``replay_shell.py``) does the sending and the waiting.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass

from common.messages import Direction, LineDetection

# Recorded floats come back exactly (JSON keeps them), so a deterministic detector matches to the last bit; the
# tolerance only absorbs the rounding of a detector run elsewhere (another CPU, another OpenCV build).
DEFAULT_TOLERANCE = 1e-6


class Pace(enum.StrEnum):
    """How fast replay sends the recording."""

    RECORDED = "recorded"  # at the pace it was recorded (its log times: the flight's sim time)
    FAST = "fast"  # as fast as the detector goes: each frame waits for its LineDetection (or a timeout)


class FrameSelection(enum.StrEnum):
    ALL = "all"  # every recorded frame
    DETECTED = "detected"  # only the frames the recorded detector answered (the same input as the original run)


def due_offset_s(log_time_ns: int, first_log_time_ns: int, speed: float) -> float:
    """Seconds after the start of replay at which a message recorded at ``log_time_ns`` is due (RECORDED pace)."""
    return max(0.0, (log_time_ns - first_log_time_ns) / 1e9 / speed)


def _gap(a: tuple[float, float] | None, b: tuple[float, float] | None) -> float | None:
    """Distance between two optional points; None if both are missing, inf if only one is."""
    if a is None and b is None:
        return None
    if a is None or b is None:
        return math.inf
    return math.dist(a, b)


def _max(values: Iterable[float | None]) -> float:
    present = [v for v in values if v is not None]
    return max(present) if present else 0.0


@dataclass(frozen=True)
class Comparison:
    """A fresh detector's LineDetections and Directions against the recorded ones, frame by frame (by frame_seq).

    compared: frames with both a recorded and a fresh detection; missing: recorded frames the fresh detector did not
    answer; extra: fresh answers to frames with no recorded detection. The max_* are over compared frames (inf if
    one side has a centroid or angle the other lacks).
    """

    compared: int
    missing: int
    extra: int
    found_differs: int
    segments_differ: int
    command_differs: int
    max_raw_diff_px: float
    max_filtered_diff_px: float
    max_angle_diff_deg: float
    first_difference_frame: int | None

    def matches(self, tolerance: float = DEFAULT_TOLERANCE) -> bool:
        """Every compared frame agrees within ``tolerance`` (px, deg) and found/segments/command are equal."""
        return (self.compared > 0 and self.found_differs == 0 and self.segments_differ == 0
                and self.command_differs == 0 and self.max_raw_diff_px <= tolerance
                and self.max_filtered_diff_px <= tolerance and self.max_angle_diff_deg <= tolerance)

    def as_dict(self) -> dict[str, object]:
        return {**asdict(self), "matches": self.matches()}

    def summary(self) -> str:
        verdict = "same detections" if self.matches() else "detections differ"
        first = "" if self.first_difference_frame is None else f", first difference at frame {self.first_difference_frame}"
        return (f"{verdict}: {self.compared} frames compared, {self.missing} unanswered, {self.extra} extra; "
                f"found differs {self.found_differs}, segments {self.segments_differ}, command {self.command_differs}; "
                f"max |raw| {self.max_raw_diff_px:.6g} px, |filtered| {self.max_filtered_diff_px:.6g} px, "
                f"|angle| {self.max_angle_diff_deg:.6g} deg{first}")


def compare(recorded_lines: Mapping[int, LineDetection], fresh_lines: Mapping[int, LineDetection],
            recorded_directions: Mapping[int, Direction], fresh_directions: Mapping[int, Direction],
            tolerance: float = DEFAULT_TOLERANCE) -> Comparison:
    """Compare by frame_seq (each mapping is frame_seq -> message)."""
    common = sorted(set(recorded_lines) & set(fresh_lines))
    raw_gaps, filtered_gaps, angle_gaps = [], [], []
    found_differs = segments_differ = command_differs = 0
    first_difference: int | None = None
    for frame_seq in common:
        old, new = recorded_lines[frame_seq], fresh_lines[frame_seq]
        raw_gap, filtered_gap = _gap(old.raw, new.raw), _gap(old.filtered, new.filtered)
        angle_gap = (None if old.angle_deg is None and new.angle_deg is None
                     else math.inf if old.angle_deg is None or new.angle_deg is None
                     else abs(old.angle_deg - new.angle_deg))
        old_command = recorded_directions.get(frame_seq)
        new_command = fresh_directions.get(frame_seq)
        command_differs_here = (old_command is not None and new_command is not None
                                and old_command.command != new_command.command)
        differs = (old.found != new.found or old.segments != new.segments or command_differs_here
                   or any(g is not None and g > tolerance for g in (raw_gap, filtered_gap, angle_gap)))
        found_differs += old.found != new.found
        segments_differ += old.segments != new.segments
        command_differs += command_differs_here
        raw_gaps.append(raw_gap)
        filtered_gaps.append(filtered_gap)
        angle_gaps.append(angle_gap)
        if differs and first_difference is None:
            first_difference = frame_seq
    return Comparison(
        compared=len(common),
        missing=len(set(recorded_lines) - set(fresh_lines)),
        extra=len(set(fresh_lines) - set(recorded_lines)),
        found_differs=found_differs,
        segments_differ=segments_differ,
        command_differs=command_differs,
        max_raw_diff_px=_max(raw_gaps),
        max_filtered_diff_px=_max(filtered_gaps),
        max_angle_diff_deg=_max(angle_gaps),
        first_difference_frame=first_difference,
    )
