"""Kalman filtering of the line's centroid across frames (filterpy), with dt taken from the frames' own stamps.

State (cx, cy, vx, vy): centroid in pixels (image frame, x right, y down) and its velocity in pixels per second,
with a constant-velocity model driven by white acceleration noise (``filterpy.common.Q_discrete_white_noise``).
Measurements are raw centroids (cx, cy) in pixels. A frame without a measurement only predicts; after
``max_predict_frames`` such frames in a row the track is lost and the filter restarts at the next measurement.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise, inv_diagonal
from filterpy.kalman import KalmanFilter

NS_PER_S = 1_000_000_000
# A new track knows its position from the first measurement but nothing of its velocity: start the velocity at 0
# with this standard deviation, about the speed of a line sweeping a 320 px image in one second.
INITIAL_SPEED_STD_PX_S = 300.0


@dataclass(frozen=True)
class TrackerParams:
    """kalman_process_var: variance of the centroid's acceleration (px^2/s^4), the Q of the model;
    kalman_measurement_var: variance of a raw centroid along each axis (px^2), the R; max_predict_frames: frames
    without a measurement that are predicted before the track is lost; max_frame_gap_s: a larger gap between two
    frame stamps (or a stamp going backwards) restarts the track, since the old state says nothing any more."""

    kalman_process_var: float
    kalman_measurement_var: float
    max_predict_frames: int
    max_frame_gap_s: float

    def __post_init__(self) -> None:
        for name in ("kalman_process_var", "kalman_measurement_var", "max_frame_gap_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: {getattr(self, name)} must be > 0")
        if self.max_predict_frames < 0:
            raise ValueError(f"max_predict_frames: {self.max_predict_frames} must be >= 0")


@dataclass(frozen=True)
class TrackEstimate:
    """The tracker's answer for one frame.

    found: the track is alive (measured this frame or still being predicted); centroid: filtered (cx, cy) px, or
    None when lost; velocity: (vx, vy) px/s, or None when lost; measured: this frame brought a measurement;
    missed_frames: frames in a row without one (0 when measured).
    """

    found: bool
    centroid: tuple[float, float] | None
    velocity: tuple[float, float] | None
    measured: bool
    missed_frames: int


LOST = TrackEstimate(found=False, centroid=None, velocity=None, measured=False, missed_frames=0)


@functools.lru_cache(maxsize=16)
def motion_model(dt_s: float, process_var: float) -> tuple[np.ndarray, np.ndarray]:
    """F and Q (both (4, 4), read-only) of the constant-velocity model over ``dt_s`` for state (cx, cy, vx, vy).

    Cached: frames come at a steady rate, so a stream needs only one or two dt values (8 physics ticks are
    33333333 or 33333334 ns), and building Q with ``Q_discrete_white_noise`` cost about 17 us of a 50 us filter step.
    """
    transition = np.array([[1.0, 0.0, dt_s, 0.0], [0.0, 1.0, 0.0, dt_s], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    # order_by_dim=False matches the state order (cx, cy, vx, vy) rather than (cx, vx, cy, vy).
    noise = Q_discrete_white_noise(dim=2, dt=dt_s, var=process_var, block_size=2, order_by_dim=False)
    transition.setflags(write=False)  # shared by every tracker and frame with this dt
    noise.setflags(write=False)
    return transition, noise


class CentroidTracker:
    """Constant-velocity Kalman filter over the line centroid; call ``update`` once per frame, in stamp order."""

    def __init__(self, params: TrackerParams) -> None:
        self.params = params
        self._filter: KalmanFilter | None = None
        self._last_stamp_ns = 0
        self._missed_frames = 0

    def reset(self) -> None:
        """Forget the track; the next measurement starts a new one."""
        self._filter = None
        self._missed_frames = 0

    def update(self, measurement: tuple[float, float] | None, stamp_ns: int) -> TrackEstimate:
        """Advance to ``stamp_ns`` (the frame's capture time) and fold in the measured (cx, cy), if any."""
        dt_s = (stamp_ns - self._last_stamp_ns) / NS_PER_S
        if self._filter is not None and not 0 <= dt_s <= self.params.max_frame_gap_s:
            self.reset()
        if self._filter is None:
            if measurement is None:
                return LOST
            self._filter = self._new_filter(measurement)
            self._last_stamp_ns = stamp_ns
            return self._estimate(measured=True)

        if dt_s > 0:  # two frames with one stamp: nothing to predict, just fold in the second measurement
            self._predict(dt_s)
        self._last_stamp_ns = stamp_ns
        if measurement is None:
            self._missed_frames += 1
            if self._missed_frames > self.params.max_predict_frames:
                self.reset()
                return LOST
            return self._estimate(measured=False)
        # z is built as the (2, 1) column filterpy wants; passing H (the filter's own) makes update() take z as it is
        # instead of reshaping it through np.atleast_2d and two shape checks, a few microseconds of a small step.
        self._filter.update(np.array([[measurement[0]], [measurement[1]]]), H=self._filter.H)
        self._missed_frames = 0
        return self._estimate(measured=True)

    # -------------------------------------------------------------------------------------------------------------
    def _new_filter(self, measurement: tuple[float, float]) -> KalmanFilter:
        kalman = KalmanFilter(dim_x=4, dim_z=2)
        kalman.x = np.array([[measurement[0]], [measurement[1]], [0.0], [0.0]])
        kalman.H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
        kalman.R = np.eye(2) * self.params.kalman_measurement_var
        speed_var = INITIAL_SPEED_STD_PX_S**2
        kalman.P = np.diag([self.params.kalman_measurement_var] * 2 + [speed_var] * 2)
        # The two axes never mix: P starts diagonal, and F, Q, H and R each act on x and y apart, so every cx-cy
        # term of P, and hence the off-diagonal of S = H P H' + R, stays exactly 0. filterpy's inv_diagonal then
        # gives exactly what np.linalg.inv gives (1 / S[i, i]), in about a quarter of the time.
        kalman.inv = inv_diagonal
        self._missed_frames = 0
        return kalman

    def _predict(self, dt_s: float) -> None:
        assert self._filter is not None
        self._filter.F, self._filter.Q = motion_model(dt_s, self.params.kalman_process_var)
        self._filter.predict()

    def _estimate(self, measured: bool) -> TrackEstimate:
        assert self._filter is not None
        cx, cy, vx, vy = self._filter.x[:, 0].tolist()  # Python floats, in one call
        return TrackEstimate(
            found=True,
            centroid=(cx, cy),
            velocity=(vx, vy),
            measured=measured,
            missed_frames=self._missed_frames,
        )
