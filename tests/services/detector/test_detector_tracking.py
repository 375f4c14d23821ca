"""tracking.py: the Kalman filter fed synthetic centroids from known trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from services.detector.settings import DetectorSettings
from services.detector.tracking import (
    INITIAL_SPEED_STD_PX_S,
    LOST,
    NS_PER_S,
    CentroidTracker,
    TrackerParams,
    TrackEstimate,
    motion_model,
)

PARAMS = DetectorSettings().tracker_params()
FRAME_NS = 33_333_333  # 30 Hz
NOISE_PX = 5.0


def _track(tracker: CentroidTracker, measurements: np.ndarray, stamps_ns: np.ndarray) -> np.ndarray:
    return np.array([tracker.update((float(x), float(y)), int(t)).centroid for (x, y), t in zip(measurements, stamps_ns)])


@pytest.mark.parametrize(
    "trajectory",
    [
        lambda t: np.c_[160 + 80 * np.sin(2 * np.pi * t / 2.0), 120 + 20 * np.cos(2 * np.pi * t / 2.0)],  # weaving
        lambda t: np.c_[100 + 20 * t, 120 + 0 * t],  # drifting at 20 px/s
        lambda t: np.c_[160 + 0 * t, 150 + 0 * t],  # still
    ],
    ids=["weave", "drift", "still"],
)
def test_filter_reduces_the_error_of_noisy_centroids(trajectory) -> None:
    stamps_ns = np.arange(180) * FRAME_NS
    truth = trajectory(stamps_ns / 1e9)
    measured = truth + np.random.default_rng(7).normal(0.0, NOISE_PX, truth.shape)
    filtered = _track(CentroidTracker(PARAMS), measured, stamps_ns)
    settle = 15  # the first half second, while the velocity is still unknown
    raw_error = np.linalg.norm(measured - truth, axis=1)[settle:].mean()
    filtered_error = np.linalg.norm(filtered - truth, axis=1)[settle:].mean()
    assert filtered_error < 0.8 * raw_error, f"raw {raw_error:.2f} px, filtered {filtered_error:.2f} px"


def test_first_update_is_the_measurement() -> None:
    estimate = CentroidTracker(PARAMS).update((100.0, 50.0), 0)
    assert estimate.found and estimate.measured and estimate.centroid == pytest.approx((100.0, 50.0))


def test_no_measurement_predicts_then_loses_the_track() -> None:
    tracker = CentroidTracker(PARAMS)
    for i in range(30):  # moving right at 300 px/s
        tracker.update((100.0 + 10.0 * i, 120.0), i * FRAME_NS)
    last_x = tracker.update((400.0, 120.0), 30 * FRAME_NS).centroid[0]
    for missed in range(1, PARAMS.max_predict_frames + 1):
        estimate = tracker.update(None, (30 + missed) * FRAME_NS)
        assert estimate.found and not estimate.measured and estimate.missed_frames == missed
        assert estimate.centroid[0] > last_x, "a prediction keeps moving with the estimated velocity"
        last_x = estimate.centroid[0]
    lost = tracker.update(None, (31 + PARAMS.max_predict_frames) * FRAME_NS)
    assert not lost.found and lost.centroid is None
    # After a loss the next measurement starts afresh, with no memory of the old velocity.
    restart = tracker.update((50.0, 60.0), (40 + PARAMS.max_predict_frames) * FRAME_NS)
    assert restart.centroid == pytest.approx((50.0, 60.0)) and restart.velocity == (0.0, 0.0)


def test_dt_comes_from_the_frame_stamps() -> None:
    def predicted_after(gap_ns: int) -> float:
        tracker = CentroidTracker(PARAMS)
        for i in range(20):
            tracker.update((100.0 + 5.0 * i, 120.0), i * FRAME_NS)  # 150 px/s
        return tracker.update(None, 19 * FRAME_NS + gap_ns).centroid[0]

    one_frame, three_frames = predicted_after(FRAME_NS) - 195.0, predicted_after(3 * FRAME_NS) - 195.0
    assert three_frames == pytest.approx(3 * one_frame, rel=0.05), (one_frame, three_frames)
    assert one_frame == pytest.approx(5.0, abs=1.0)


def test_a_stamp_going_back_or_a_long_gap_restarts_the_track() -> None:
    tracker = CentroidTracker(PARAMS)
    tracker.update((100.0, 100.0), 10 * FRAME_NS)
    tracker.update((110.0, 100.0), 11 * FRAME_NS)
    assert tracker.update((200.0, 50.0), 5 * FRAME_NS).centroid == pytest.approx((200.0, 50.0))
    gap_ns = int((PARAMS.max_frame_gap_s + 0.5) * 1e9)
    assert tracker.update((10.0, 20.0), 5 * FRAME_NS + gap_ns).centroid == pytest.approx((10.0, 20.0))


def test_duplicate_stamp_is_folded_in_without_a_prediction() -> None:
    tracker = CentroidTracker(PARAMS)
    tracker.update((100.0, 100.0), 0)
    estimate = tracker.update((104.0, 100.0), 0)
    assert 100.0 < estimate.centroid[0] < 104.0 and all(math.isfinite(v) for v in estimate.velocity)


def test_reset_forgets_the_track() -> None:
    tracker = CentroidTracker(PARAMS)
    tracker.update((100.0, 100.0), 0)
    tracker.reset()
    assert not tracker.update(None, FRAME_NS).found


@pytest.mark.parametrize(
    "bad",
    [
        {"kalman_process_var": 0.0},
        {"kalman_measurement_var": -1.0},
        {"max_predict_frames": -1},
        {"max_frame_gap_s": 0.0},
    ],
)
def test_bad_tracker_parameters_are_refused(bad: dict) -> None:
    values = {"kalman_process_var": 1.0, "kalman_measurement_var": 1.0, "max_predict_frames": 1, "max_frame_gap_s": 1.0}
    with pytest.raises(ValueError, match=next(iter(bad))):
        TrackerParams(**{**values, **bad})


class ReferenceTracker:
    """CentroidTracker as it was before its filter took filterpy's inv_diagonal, z without reshape_z and the
    estimate through tolist (commit e8c58fd), verbatim but for the names: the exact answers to reproduce."""

    def __init__(self, params: TrackerParams) -> None:
        self.params = params
        self._filter: KalmanFilter | None = None
        self._last_stamp_ns = 0
        self._missed_frames = 0

    def reset(self) -> None:
        self._filter = None
        self._missed_frames = 0

    def update(self, measurement: tuple[float, float] | None, stamp_ns: int) -> TrackEstimate:
        dt_s = (stamp_ns - self._last_stamp_ns) / NS_PER_S
        if self._filter is not None and not 0 <= dt_s <= self.params.max_frame_gap_s:
            self.reset()
        if self._filter is None:
            if measurement is None:
                return LOST
            kalman = KalmanFilter(dim_x=4, dim_z=2)
            kalman.x = np.array([[measurement[0]], [measurement[1]], [0.0], [0.0]])
            kalman.H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
            kalman.R = np.eye(2) * self.params.kalman_measurement_var
            kalman.P = np.diag([self.params.kalman_measurement_var] * 2 + [INITIAL_SPEED_STD_PX_S**2] * 2)
            self._filter, self._missed_frames, self._last_stamp_ns = kalman, 0, stamp_ns
            return self._estimate(measured=True)
        if dt_s > 0:
            self._filter.F, self._filter.Q = motion_model(dt_s, self.params.kalman_process_var)
            self._filter.predict()
        self._last_stamp_ns = stamp_ns
        if measurement is None:
            self._missed_frames += 1
            if self._missed_frames > self.params.max_predict_frames:
                self.reset()
                return LOST
            return self._estimate(measured=False)
        self._filter.update(np.array([[measurement[0]], [measurement[1]]]))
        self._missed_frames = 0
        return self._estimate(measured=True)

    def _estimate(self, measured: bool) -> TrackEstimate:
        assert self._filter is not None
        state = self._filter.x[:, 0]
        return TrackEstimate(found=True, centroid=(float(state[0]), float(state[1])),
                             velocity=(float(state[2]), float(state[3])), measured=measured,
                             missed_frames=self._missed_frames)


@pytest.mark.parametrize("seed", range(8))
def test_tracker_gives_exactly_the_reference_answers(seed: int) -> None:
    """Every estimate equal (floats bit for bit) to ReferenceTracker's over a long stream with jittered stamps,
    missed frames, losses, duplicate stamps, stamps going back and long gaps; the filter's state and covariance
    too, and the covariance's cross-axis terms stay exactly 0 (which makes inv_diagonal exact)."""
    rng = np.random.default_rng(seed)
    params = PARAMS if seed % 2 == 0 else TrackerParams(kalman_process_var=float(rng.uniform(1.0, 1e7)),
                                                         kalman_measurement_var=float(rng.uniform(0.1, 100.0)),
                                                         max_predict_frames=int(rng.integers(0, 8)),
                                                         max_frame_gap_s=1.0)
    tracker, reference = CentroidTracker(params), ReferenceTracker(params)
    stamp_ns, position = 0, np.array([160.0, 120.0])
    for step in range(1500):
        event = rng.random()
        if event < 0.01:
            stamp_ns -= int(rng.integers(1, 5 * FRAME_NS))  # back in time
        elif event < 0.02:
            stamp_ns += int(2e9)  # a long gap
        elif event > 0.03:  # else the same stamp again
            stamp_ns += FRAME_NS + int(rng.integers(0, 2)) if event > 0.1 else int(rng.integers(1, 4 * FRAME_NS))
        position += rng.normal(0.0, 3.0, 2)
        measurement = None if rng.random() < 0.15 else (float(position[0] + rng.normal(0, 4)),
                                                        float(position[1] + rng.normal(0, 4)))
        ours, theirs = tracker.update(measurement, stamp_ns), reference.update(measurement, stamp_ns)
        assert ours == theirs, f"step {step}: expected {theirs}, got {ours}"
        assert (tracker._filter is None) == (reference._filter is None)
        if tracker._filter is not None and reference._filter is not None:
            assert np.array_equal(tracker._filter.x, reference._filter.x), f"step {step}: state"
            assert np.array_equal(tracker._filter.P, reference._filter.P), f"step {step}: covariance"
            cross = tracker._filter.P[np.ix_([0, 2], [1, 3])]
            assert not cross.any(), f"step {step}: the axes mixed, P's cross terms {cross}"
