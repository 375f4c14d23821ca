"""Kalman filter (filterpy) on the path's parameters at the vehicle, in floor units.

State x = [offset_m, heading_rad, curvature_1pm]: where the path runs relative to the vehicle, in the floor frame
(yaw-aligned body frame at capture): the signed distance from the vehicle to the path (+ = path to the left), the
path's direction at that point from the vehicle's heading (+ = turned left) and its curvature (+ = bending left).

Prediction: between two frames the vehicle moves by (dx, dy) and turns by dyaw (from the odometry of the two capture
poses; without odometry, from nothing: the path is assumed to stay where it was). The path is taken as a circle arc
through its point at the vehicle: the vehicle's new station on it is dx cos(heading) + dy sin(heading) further on, so
the heading there is heading + curvature * ds - dyaw, and the offset shrinks by the vehicle's motion across the path.
Process noise: curvature changes (a white random walk, ``curvature_rate_std``, per metre flown and per second).

Measurement: offset, heading and curvature fitted to the first ``fit_length_m`` of the frame's path (a quadratic
y(s) in the path's own frame). A measurement far outside the prediction (a corner reached: the heading jumps) restarts
the filter on it, so the filter smooths noise without dragging a corner out. Frames without a measurement only
predict, for at most ``max_predict_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

from services.detector.path import arc_lengths

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class PathFilterParams:
    """offset_std_m, heading_std_rad, curvature_std_1pm: measurement noise; curvature_rate_std: process noise of
    the curvature per sqrt(m) flown (1/m^1.5); offset_rate_std_mps, heading_rate_std_rps: process noise per sqrt(s);
    gate: restart when the measurement's Mahalanobis distance exceeds this; max_predict_s: predicting this long
    without a measurement loses the estimate; fit_length_m: path length fitted."""

    offset_std_m: float
    heading_std_rad: float
    curvature_std_1pm: float
    curvature_rate_std: float
    offset_rate_std_mps: float
    heading_rate_std_rps: float
    gate: float
    max_predict_s: float
    fit_length_m: float

    def __post_init__(self) -> None:
        for name in ("offset_std_m", "heading_std_rad", "curvature_std_1pm", "curvature_rate_std",
                     "offset_rate_std_mps", "heading_rate_std_rps", "gate", "max_predict_s", "fit_length_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"path_{name}: {getattr(self, name)} must be > 0")


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def measure(path: np.ndarray, fit_length_m: float) -> np.ndarray | None:
    """[offset, heading, curvature] of a path (N, 2) starting at its point nearest the vehicle, or None."""
    if len(path) < 3:
        return None
    along = arc_lengths(path)
    keep = along <= fit_length_m
    if np.count_nonzero(keep) < 3:
        keep[:3] = True
    points, s = path[keep], along[keep]
    start = points[0]
    k = min(2, len(points) - 1)
    heading = math.atan2(points[k, 1] - start[1], points[k, 0] - start[0])
    # In the path's own frame at its start: y(s) = a s + c s^2 / 2 gives the heading correction and the curvature.
    c, s_ = math.cos(heading), math.sin(heading)
    local = (points - start) @ np.array([[c, -s_], [s_, c]])
    design = np.column_stack([local[:, 0], 0.5 * local[:, 0] ** 2])
    if s[-1] < 0.05:
        return None
    coeffs, *_ = np.linalg.lstsq(design, local[:, 1], rcond=None)
    heading += math.atan(coeffs[0])
    curvature = float(coeffs[1])
    # Offset: signed distance from the vehicle (origin) to the path, + = path to the left of the vehicle.
    normal = np.array([-math.sin(heading), math.cos(heading)])
    offset = float(start @ normal)
    return np.array([offset, _wrap(heading), curvature])


class PathFilter:
    """The filter of one stream; :meth:`update` once per frame, in stamp order."""

    def __init__(self, params: PathFilterParams) -> None:
        self.params = params
        self._filter: KalmanFilter | None = None
        self._last_ns = 0
        self._measured_ns = 0

    def reset(self) -> None:
        self._filter = None

    @property
    def state(self) -> tuple[float, float, float] | None:
        if self._filter is None:
            return None
        offset, heading, curvature = self._filter.x[:, 0].tolist()
        return offset, heading, curvature

    def update(self, measurement: np.ndarray | None, motion: tuple[float, float, float] | None,
               stamp_ns: int) -> tuple[float, float, float] | None:
        """Predict over the vehicle's ``motion`` (dx, dy m, dyaw rad in the previous frame's floor frame; None =
        unknown: no motion) since the last frame, then fold in ``measurement`` (None: predict only)."""
        dt_s = (stamp_ns - self._last_ns) / NS_PER_S
        self._last_ns = stamp_ns
        if self._filter is not None and not 0.0 <= dt_s <= 1.0:
            self._filter = None
        if self._filter is not None:
            self._predict(motion or (0.0, 0.0, 0.0), dt_s)
            if measurement is None and (stamp_ns - self._measured_ns) / NS_PER_S > self.params.max_predict_s:
                self._filter = None
        if measurement is None:
            return self.state
        self._measured_ns = stamp_ns
        if self._filter is None:
            self._filter = self._new(measurement)
            return self.state
        z = measurement.reshape(3, 1).copy()
        z[1, 0] = self._filter.x[1, 0] + _wrap(z[1, 0] - self._filter.x[1, 0])
        innovation = z - self._filter.x
        s_matrix = self._filter.P + self._filter.R
        distance = (innovation.T @ np.linalg.solve(s_matrix, innovation)).item()
        if distance > self.params.gate**2:
            self._filter = self._new(measurement)  # a corner or a new strand: start again there
        else:
            self._filter.update(z)
        return self.state

    def _new(self, measurement: np.ndarray) -> KalmanFilter:
        p = self.params
        kalman = KalmanFilter(dim_x=3, dim_z=3)
        kalman.x = measurement.reshape(3, 1).astype(float).copy()
        kalman.H = np.eye(3)
        kalman.R = np.diag([p.offset_std_m**2, p.heading_std_rad**2, p.curvature_std_1pm**2])
        kalman.P = kalman.R.copy()
        return kalman

    def _predict(self, motion: tuple[float, float, float], dt_s: float) -> None:
        assert self._filter is not None
        dx, dy, dyaw = motion
        offset, heading, curvature = self._filter.x[:, 0]
        along = dx * math.cos(heading) + dy * math.sin(heading)
        across = -dx * math.sin(heading) + dy * math.cos(heading)
        predicted = np.array([[offset - across + 0.5 * curvature * along**2], [heading + curvature * along - dyaw],
                              [curvature]])
        # Jacobian of the prediction in (offset, heading, curvature).
        jacobian = np.array([[1.0, along, 0.5 * along**2], [0.0, 1.0, along], [0.0, 0.0, 1.0]])
        p = self.params
        distance = abs(along)
        q = np.diag([p.offset_rate_std_mps**2 * dt_s, p.heading_rate_std_rps**2 * dt_s,
                     p.curvature_rate_std**2 * (distance + 0.1 * dt_s)])
        # filterpy's predict computes F x + B u: with B = I and u = f(x) - F x it gives the nonlinear f(x).
        self._filter.predict(u=predicted - jacobian @ self._filter.x, B=np.eye(3), F=jacobian, Q=q)
