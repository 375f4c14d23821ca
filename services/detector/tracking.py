"""Kalman filtering of the line's centroid across frames, with dt taken from the frames' own stamps.

State (cx, cy, vx, vy): centroid in pixels (image frame, x right, y down) and its velocity in pixels per second,
with a constant-velocity model driven by white acceleration noise (filterpy's ``Q_discrete_white_noise``).
Measurements are raw centroids (cx, cy) in pixels. A frame without a measurement only predicts; after
``max_predict_frames`` such frames in a row the track is lost and the filter restarts at the next measurement.

The equations are filterpy's ``KalmanFilter.predict`` and ``update`` (Joseph-form covariance update), written out
for this model: the two axes are independent (diagonal initial P and R, Q block-diagonal per axis) and, measured at
the same instants, share one 2 x 2 covariance, so a frame costs a few float operations instead of about 80 us of
small-matrix numpy calls (the filter was the detector's dearest stage after Hough). The tests check it against
``filterpy.kalman.KalmanFilter`` step by step.
"""

from __future__ import annotations

from dataclasses import dataclass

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


@dataclass
class AxisState:
    """One axis of the filter's state: position (px) and velocity (px/s)."""

    position_px: float
    velocity_px_s: float


@dataclass
class AxisCovariance:
    """The 2 x 2 covariance of (position, velocity) shared by both axes: p_pp px^2, p_pv px^2/s, p_vv px^2/s^2."""

    p_pp: float
    p_pv: float
    p_vv: float


class CentroidTracker:
    """Constant-velocity Kalman filter over the line centroid; call ``update`` once per frame, in stamp order."""

    def __init__(self, params: TrackerParams) -> None:
        self.params = params
        self._axes: tuple[AxisState, AxisState] | None = None  # None: no track
        self._covariance = AxisCovariance(0.0, 0.0, 0.0)
        self._last_stamp_ns = 0
        self._missed_frames = 0

    def reset(self) -> None:
        """Forget the track; the next measurement starts a new one."""
        self._axes = None
        self._missed_frames = 0

    def update(self, measurement: tuple[float, float] | None, stamp_ns: int) -> TrackEstimate:
        """Advance to ``stamp_ns`` (the frame's capture time) and fold in the measured (cx, cy), if any."""
        dt_s = (stamp_ns - self._last_stamp_ns) / NS_PER_S
        if self._axes is not None and not 0 <= dt_s <= self.params.max_frame_gap_s:
            self.reset()
        if self._axes is None:
            if measurement is None:
                return LOST
            self._start(measurement)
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
        self._correct(measurement)
        self._missed_frames = 0
        return self._estimate(measured=True)

    # -------------------------------------------------------------------------------------------------------------
    def _start(self, measurement: tuple[float, float]) -> None:
        self._axes = (AxisState(float(measurement[0]), 0.0), AxisState(float(measurement[1]), 0.0))
        self._covariance = AxisCovariance(self.params.kalman_measurement_var, 0.0, INITIAL_SPEED_STD_PX_S**2)
        self._missed_frames = 0

    def _predict(self, dt_s: float) -> None:
        """x = F x, P = F P F^T + Q, with F = [[1, dt], [0, 1]] and Q = var [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]."""
        assert self._axes is not None
        for axis in self._axes:
            axis.position_px += dt_s * axis.velocity_px_s
        c, var = self._covariance, self.params.kalman_process_var
        dt2 = dt_s * dt_s
        c.p_pp, c.p_pv, c.p_vv = (c.p_pp + 2.0 * dt_s * c.p_pv + dt2 * c.p_vv + 0.25 * dt2 * dt2 * var,
                                  c.p_pv + dt_s * c.p_vv + 0.5 * dt2 * dt_s * var,
                                  c.p_vv + dt2 * var)

    def _correct(self, measurement: tuple[float, float]) -> None:
        """The update with H = [1, 0]: gain K = P H^T / (H P H^T + R), Joseph form P = (I-KH) P (I-KH)^T + K R K^T."""
        assert self._axes is not None
        c, r = self._covariance, self.params.kalman_measurement_var
        innovation_var = c.p_pp + r
        k_p, k_v = c.p_pp / innovation_var, c.p_pv / innovation_var
        for axis, z in zip(self._axes, measurement):
            residual = float(z) - axis.position_px
            axis.position_px += k_p * residual
            axis.velocity_px_s += k_v * residual
        a, b = 1.0 - k_p, -k_v  # I - K H = [[a, 0], [b, 1]]
        c.p_pp, c.p_pv, c.p_vv = (a * a * c.p_pp + r * k_p * k_p,
                                  a * (b * c.p_pp + c.p_pv) + r * k_p * k_v,
                                  b * b * c.p_pp + 2.0 * b * c.p_pv + c.p_vv + r * k_v * k_v)

    def _estimate(self, measured: bool) -> TrackEstimate:
        assert self._axes is not None
        x, y = self._axes
        return TrackEstimate(
            found=True,
            centroid=(x.position_px, y.position_px),
            velocity=(x.velocity_px_s, y.velocity_px_s),
            measured=measured,
            missed_frames=self._missed_frames,
        )
