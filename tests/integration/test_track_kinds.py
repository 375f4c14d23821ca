"""Generated tracks of every kind flown by the four real services over Zenoh, in lockstep, with the default (path)
policy at its default speed: completed, no crash, cross-track error against the route (ground truth from the state
topic, FOLLOW states, as the monitor measures it) RMS <= 0.03 m and max <= 0.10 m, and on an open route the vehicle
lands within 0.10 m of where the route's paint ends (``Track.route_end_m``).

Each track is short (about 7 m of route: some 20-30 s of sim time with the take-off and the end search) so that the
ten flights add a few minutes to the suite; the flights follow sim time and the flight phase, never the wall clock
(the wall-clock limit is only a generous timeout)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from common.messages import LineDetection, Phase
from common.track import RouteFollower, load_track
from services.tracks.generator import generate

from .conftest import LiveSystem, read_metrics

pytestmark = pytest.mark.integration

FLIGHT_TIMEOUT_S = 400.0  # wall seconds: a lockstep flight of about 25 s of sim time takes far less
XTE_RMS_LIMIT_M = 0.03
XTE_MAX_LIMIT_M = 0.10
END_POINT_LIMIT_M = 0.10
LENGTH_M = 7.0
# Seed 3 of every kind, and seed 13 of the hairpins: a sharp hairpin of 159 degrees in a 9.5 cm line, whose legs
# lie side by side in one stripe for the last 25 cm before the vertex (seed 3's turns 146 degrees).
KINDS = [("zigzag", 3), ("hairpin", 3), ("hairpin", 13), ("sbend", 3), ("dashed-loop", 3), ("figure-eight", 3),
         ("t-junction", 3), ("y-junction", 3), ("lanes", 3), ("mix", 3)]


@pytest.mark.parametrize("kind, seed", KINDS, ids=[f"{kind}-s{seed}" for kind, seed in KINDS])
def test_generated_track_flown_over_the_paint(live_system: LiveSystem, tmp_path: Path, kind: str, seed: int) -> None:
    world = tmp_path / f"{kind}.json"
    world.write_text(json.dumps(generate(kind, seed, LENGTH_M)))
    track = load_track(world)
    run_dir = tmp_path / "run"
    plan = ",".join(track.route_plan)
    live_system.start("camera_sim", "--world", str(world), "--clock", "lockstep")
    live_system.start("detector", *(("--route-plan", plan) if plan else ()))
    live_system.start("navigator")
    monitor = live_system.start("monitor", "--world", str(world), "--laps", "1", "--run-dir", str(run_dir))

    phase = live_system.wait_for_phase([Phase.LANDED, Phase.CRASHED], FLIGHT_TIMEOUT_S)
    assert phase is not None, f"no landing within {FLIGHT_TIMEOUT_S} s\n{live_system.all_logs()}"
    assert phase == Phase.LANDED, f"the flight ended {phase}\n{live_system.all_logs()}"
    assert monitor.wait(60) in (0, 1), live_system.log_tail("monitor")

    states = live_system.received["state"]
    route = track.route
    follower = RouteFollower(route)
    progress, xtes = 0.0, []
    for state in states:
        progress, xte = follower.update(state.position[:2])
        if state.phase == Phase.FOLLOW:
            xtes.append(xte)
    xte_rms = math.sqrt(float(np.mean(np.square(xtes))))
    xte_max = float(np.max(xtes))
    summary = f"{kind}: rms {xte_rms:.3f} m, max {xte_max:.3f} m, progress {progress:.2f}/{route.length_m:.2f} m"
    assert xte_rms <= XTE_RMS_LIMIT_M, summary
    assert xte_max <= XTE_MAX_LIMIT_M, summary
    if route.closed:
        assert progress >= route.length_m, summary
    else:
        end_error = float(np.linalg.norm(np.array(states[-1].position[:2]) - track.route_end_m))
        assert end_error <= END_POINT_LIMIT_M, f"{summary}, landed {end_error:.3f} m from the end"
    lines = [m for m in live_system.received["line"] if isinstance(m, LineDetection)]
    choices = [line.branch_choice for line in lines if line.branch_choice is not None]
    expected = list(track.route_plan)
    assert choices[:len(expected)] == expected[:len(choices)], f"branch choices {choices}, route plan {expected}"
    assert len(choices) >= len(track.route_plan), f"only {len(choices)} choices for a plan of {len(track.route_plan)}"
    metrics = read_metrics(run_dir)
    assert metrics["completed"] is True and metrics["crashed"] is False, metrics
    assert metrics["policy"] == "path"
