"""The per-frame decision: forward, left, right, search or end, from the filtered centroid and the line's geometry.

Steering: the horizontal offset of the filtered centroid from the image centre, divided by the image width, is
compared with a dead band: inside it FORWARD, left of it LEFT (yaw left), right of it RIGHT. A lost track is
SEARCH.

End of the line: a frame "looks like an end" when this frame's detection found the line and all of the line's
pixels lie in the lower part of the image, coming up from below the vehicle and stopping there:

- the topmost line pixel is below ``end_row_frac * height`` (so there is floor without paint ahead of it);
- the lowest line pixel is below ``end_entry_row_frac * height`` (the line comes from under the vehicle; a lone
  yellow patch in mid-image is not the end of the route);
- the mask touches neither the left nor the right border (a corner, a bend or a crossing leaves by a side);
- at most one strand crosses the bottom border (a U-turn shows two: the line comes back).

END is said only after ``end_confirm_frames`` such frames in a row (frames without any detection are skipped, not
counted), so a glitch, a frame of glare or a dash gap cannot trigger it; it then holds while the track lives. Why a dash gap cannot fool the geometry on its own: for the next dash to be out of view, the
gap would have to span from the topmost pixel to beyond the top of the image, which at ``end_row_frac = 0.5`` is
more than half of the visible floor (about 0.7 m at 1 m altitude with the default camera), far more than a 0.15 m
gap.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.enums import Command
from services.detector.detection import Detection
from services.detector.tracking import TrackEstimate


@dataclass(frozen=True)
class DirectionParams:
    """dead_band_frac: |offset| / width below which the command is FORWARD, in (0, 0.5); end_row_frac and
    end_entry_row_frac: fractions of the image height (0 = top, 1 = bottom) described in the module docstring;
    end_confirm_frames: consecutive end-looking frames needed for END (>= 1)."""

    dead_band_frac: float
    end_row_frac: float
    end_entry_row_frac: float
    end_confirm_frames: int

    def __post_init__(self) -> None:
        if not 0.0 < self.dead_band_frac < 0.5:
            raise ValueError(f"dead_band_frac: {self.dead_band_frac} outside (0, 0.5)")
        if not 0.0 < self.end_row_frac < 1.0:
            raise ValueError(f"end_row_frac: {self.end_row_frac} outside (0, 1)")
        if not self.end_row_frac <= self.end_entry_row_frac < 1.0:
            raise ValueError(
                f"end_entry_row_frac: {self.end_entry_row_frac} must be in [end_row_frac, 1) = [{self.end_row_frac}, 1)"
            )
        if self.end_confirm_frames < 1:
            raise ValueError(f"end_confirm_frames: {self.end_confirm_frames} must be >= 1")


@dataclass
class DirectionState:
    """What the decision remembers between frames: how many end-looking frames came in a row."""

    end_frames: int = 0

    def reset(self) -> None:
        self.end_frames = 0


def looks_like_end(detection: Detection, params: DirectionParams) -> bool:
    """Whether this one frame shows the line stopping inside the lower image (see the module docstring)."""
    if not detection.found or detection.top_row is None or detection.bottom_row is None:
        return False
    return (
        detection.top_row >= params.end_row_frac * detection.height
        and detection.bottom_row >= params.end_entry_row_frac * detection.height
        and not detection.touches_left
        and not detection.touches_right
        and detection.bottom_strands <= 1
    )


def steer(centroid_x: float, width: int, dead_band_frac: float) -> Command:
    """FORWARD, LEFT or RIGHT from the centroid's horizontal position (px) in an image ``width`` px wide."""
    offset = (centroid_x - width / 2.0) / width
    if offset < -dead_band_frac:
        return Command.LEFT
    if offset > dead_band_frac:
        return Command.RIGHT
    return Command.FORWARD


def decide(estimate: TrackEstimate, detection: Detection, params: DirectionParams, state: DirectionState) -> Command:
    """The command for one frame; updates ``state`` (call once per frame, in order).

    A frame in which the line was seen either counts towards the end (it looks like one) or resets the count. A
    frame without a detection, which the tracker only predicts, does neither: it brings no evidence, so it can
    neither interrupt a confirmation nor take back an END while the last bit of line passes under the vehicle.
    """
    if not estimate.found or estimate.centroid is None:
        state.reset()
        return Command.SEARCH
    if detection.found:
        state.end_frames = state.end_frames + 1 if looks_like_end(detection, params) else 0
    if state.end_frames >= params.end_confirm_frames:
        return Command.END
    return steer(estimate.centroid[0], detection.width, params.dead_band_frac)
