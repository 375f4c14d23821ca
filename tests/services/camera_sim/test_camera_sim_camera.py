"""The onboard camera: geometry of the default mount, what it sees from 1 m, and that it moves with the body."""

from __future__ import annotations

import math

import numpy as np
import pytest

from camera_sim_helpers import floor_track, make_sim, yellow_mask
from services.camera_sim.camera import CameraSpec, ground_footprint
from services.camera_sim.settings import SimSettings

ALTITUDE_M = 1.0
MAX_ROW_ERR_PX = 2.0


def render_at(sim, x: float, y: float, yaw_rad: float = 0.0, roll_rad: float = 0.0) -> np.ndarray:
    sim.vehicle.reset((x, y, ALTITUDE_M), yaw_rad)
    if roll_rad:
        client = sim.client
        client.resetBasePositionAndOrientation(sim.vehicle.body_id, [x, y, ALTITUDE_M],
                                               client.getQuaternionFromEuler([roll_rad, 0.0, yaw_rad]))
        sim.vehicle.invalidate()
    return sim.render()


def test_default_footprint_from_one_metre() -> None:
    s = SimSettings()
    spec = CameraSpec(s.width, s.height, s.hfov_deg, s.pitch_deg, (0.0, 0.0, -s.camera_drop_m))
    assert spec.vfov_deg == pytest.approx(55.4, abs=0.1)
    fp = ground_footprint(spec, ALTITUDE_M - s.camera_drop_m)
    assert fp.near_m == pytest.approx(-0.13, abs=0.01), "the bottom edge looks just behind the camera"
    assert fp.far_m == pytest.approx(1.04, abs=0.01), "the top edge reaches about 1 m ahead"
    assert fp.centre_m == pytest.approx(0.35, abs=0.01)
    assert fp.near_width_m == pytest.approx(1.19, abs=0.01) and fp.far_width_m == pytest.approx(1.75, abs=0.01)


def test_line_end_lands_on_the_predicted_row() -> None:
    """A line starting d metres ahead ends, at the bottom, on the image row the pinhole model predicts."""
    sim = make_sim(floor_track(dashed=False))
    s = sim.settings
    height = ALTITUDE_M - s.camera_drop_m
    half_v = math.radians(sim.camera.spec.vfov_deg) / 2
    for ahead_m in (0.2, 0.35, 0.6, 0.9):
        yellow = yellow_mask(render_at(sim, -ahead_m, 0.0))
        rows = np.flatnonzero(yellow.any(axis=1))
        depression = math.atan2(height, ahead_m)
        predicted = s.height / 2 * (1 + math.tan(depression - math.radians(s.pitch_deg)) / math.tan(half_v))
        assert abs(rows.max() + 1 - predicted) <= MAX_ROW_ERR_PX, \
            f"line start {ahead_m} m ahead: expected its edge at row {predicted:.1f}, got {rows.max() + 1}"
        assert rows.min() == 0, "the line runs on to the top of the image"
    sim.close()


def test_line_width_matches_the_horizontal_field_of_view() -> None:
    sim = make_sim(floor_track(dashed=False))
    s = sim.settings
    yellow = yellow_mask(render_at(sim, 0.5, 0.0))
    depth_m = (ALTITUDE_M - s.camera_drop_m) / math.sin(math.radians(s.pitch_deg))  # centre row, along the axis
    m_per_px = 2 * depth_m * math.tan(math.radians(s.hfov_deg) / 2) / s.width
    width_px = int(yellow[s.height // 2].sum())
    assert abs(width_px - 0.10 / m_per_px) <= 1.5, f"0.10 m line: expected {0.1 / m_per_px:.1f} px, got {width_px}"
    sim.close()


@pytest.mark.parametrize("world", ["env1", "env2"])
def test_from_one_metre_over_the_start_the_line_is_lower_middle(world: str) -> None:
    sim = make_sim(world)
    start = sim.track.start
    image = render_at(sim, start.x, start.y, math.radians(start.yaw_deg))
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    yellow = yellow_mask(image)
    rows, cols = np.nonzero(yellow)
    assert yellow.mean() > 0.03, f"expected the line in view, {yellow.mean():.3f} of the image is yellow"
    lower = yellow[120:, 100:220]
    assert lower.mean() > 0.08, "the line enters the lower middle of the image"
    assert abs(cols[rows >= 120].mean() - 160) < 25, f"line centred in the lower half, at col {cols.mean():.0f}"
    assert not yellow[120:, :60].any() and not yellow[120:, 260:].any(), "nothing yellow at the lower sides"
    sim.close()


def test_camera_yaws_and_rolls_with_the_body() -> None:
    sim = make_sim(floor_track(dashed=False))
    # Facing +y, 0.5 m to the right of the route (which runs along x): the line crosses the image left-right.
    yellow = yellow_mask(render_at(sim, 2.0, -0.5, math.pi / 2))
    assert yellow.any(axis=0).mean() > 0.9, "a line across the heading spans the image's width"
    assert np.ptp(np.flatnonzero(yellow.any(axis=1))) < 60, "... in a narrow band of rows"
    # Rolled right wing down (+roll about x), the belly and the camera turn toward +y (left): the line below the
    # vehicle moves right in the image.
    level = np.nonzero(yellow_mask(render_at(sim, 2.0, 0.0)))[1].mean()
    rolled = np.nonzero(yellow_mask(render_at(sim, 2.0, 0.0, roll_rad=math.radians(10))))[1].mean()
    assert level == pytest.approx(160, abs=5) and rolled > level + 30, f"level col {level:.0f}, rolled {rolled:.0f}"
    sim.close()


def test_other_image_sizes_keep_the_view() -> None:
    # Render cost is measured by the benchmarks, not asserted here: these machines are shared and noisy.
    small = make_sim("env1", width=160, height=120)
    image = render_at(small, 0.0, 0.0)
    assert image.shape == (120, 160, 3)
    assert yellow_mask(image)[60:, 60:100].mean() > 0.08, "same view at another size (aspect ratio kept)"
    small.close()
