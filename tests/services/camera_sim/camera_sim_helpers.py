"""Shared helpers of the camera_sim tests: building simulations, flying them without rendering, reading images."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import cv2
import numpy as np

from common.track import Track, load_track, parse_track
from services.camera_sim.settings import SimSettings
from services.camera_sim.sim import FlightPhase, Simulation, VelocitySetpoint

TAKEOFF_LIMIT_S = 5.0


def make_sim(world: str | Track = "env1", **overrides: Any) -> Simulation:
    track = world if isinstance(world, Track) else load_track(world)
    return Simulation(track, dataclasses.replace(SimSettings(), **overrides))


def fly_to_follow(sim: Simulation, settle_s: float = 0.0) -> float:
    """Tick (no rendering) until the take-off ends, then ``settle_s`` more seconds; returns the take-off time (s)."""
    while sim.phase == FlightPhase.TAKEOFF:
        sim.step()
        assert sim.time_s < TAKEOFF_LIMIT_S, f"expected FOLLOW within {TAKEOFF_LIMIT_S} s, still {sim.phase}"
    takeoff_s = sim.time_s
    run_for(sim, settle_s)
    return takeoff_s


def run_for(sim: Simulation, seconds: float, command: VelocitySetpoint | None = None) -> np.ndarray:
    """Tick for ``seconds`` with ``command`` (None keeps the current one), no rendering.

    Returns an (N, 11) array, one row per tick: t s, x y z m, vx vy vz m/s (world), yaw rad, yaw rate rad/s,
    tilt rad, forward speed m/s (velocity along the heading).
    """
    if command is not None:
        sim.set_command(command)
    rows = []
    for _ in range(round(seconds * sim.settings.physics_hz)):
        sim.step()
        b = sim.body_state()
        yaw = b.rpy_rad[2]
        forward = b.velocity_mps[0] * math.cos(yaw) + b.velocity_mps[1] * math.sin(yaw)
        rows.append((sim.time_s, *b.position_m, *b.velocity_mps, yaw, b.yaw_rate_rps, b.tilt_rad, forward))
    return np.array(rows).reshape(-1, 11)


def yellow_mask(image_bgr: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels in the paper detector's yellow HSV band (OpenCV hue 18-48, S >= 94, V >= 140)."""
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    return cv2.inRange(hsv, (18, 94, 140), (48, 255, 255)) > 0


def floor_track(dashed: bool = True, obstacles: list | None = None) -> Track:
    """A 6 x 4 m floor: a solid yellow route along +x from (0, 0) to (4, 0), and a red marking along y = 1.0 that is
    dashed [0.30 on, 0.15 off] from x = 0 (or solid)."""
    return parse_track({
        "format": "mavline-track/1",
        "name": "test-floor",
        "floor": {"extent_m": [-1.0, -2.0, 5.0, 2.0], "rgb": [178, 178, 178]},
        "lines": [
            {"role": "route", "points": [[0.0, 0.0], [4.0, 0.0]], "width_m": 0.1, "rgb": [255, 215, 0]},
            {"role": "marking", "points": [[0.0, 1.0], [4.0, 1.0]], "width_m": 0.1, "rgb": [220, 30, 30],
             **({"dash_m": [0.30, 0.15]} if dashed else {})},
        ],
        "start": {"x": 0.0, "y": 0.0, "yaw_deg": 0.0},
        "obstacles": obstacles or [],
    }, "<test track>")
