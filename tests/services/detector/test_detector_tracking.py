"""tracking.py: the Kalman filter fed synthetic centroids from known trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.detector.settings import DetectorSettings
from services.detector.tracking import CentroidTracker, TrackerParams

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
