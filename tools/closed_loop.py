"""The lockstep loop in one process, for tuning (not part of CI): camera_sim's Simulation, the detector's LineDetector
and the navigator's Controller called in turn, exactly as the services do in lockstep (frame N's command acts from
frame N+1's physics on), but without Zenoh, so that many flights fit in a tuning session.

    python tools/closed_loop.py TRACK.json... [--speed V] [--policy P] [--max-speed-mps V] [--jobs N] [--json FILE]

One line per flight: completed, completion %, end-point error, cross-track RMS / p95 / max (FOLLOW states, against
the route with the monitor's RouteFollower), flight time, crashed. ``mavline eval`` (issue9-tracks) is the product's
evaluation over the real services; this tool is only for iterating fast on the laws.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.messages import CameraImage, Direction  # noqa: E402
from common.track import RouteFollower, TrackError, load_track  # noqa: E402
from services.camera_sim.settings import SimSettings  # noqa: E402
from services.camera_sim.sim import FlightPhase, Simulation, VelocitySetpoint  # noqa: E402
from services.detector.pipeline import Capture, LineDetector  # noqa: E402
from services.detector.settings import DetectorSettings  # noqa: E402
from services.navigator.control import Controller, Mode  # noqa: E402
from services.navigator.settings import NavigatorSettings  # noqa: E402

END_TOLERANCE_M = 0.5  # the monitor's: an open route counts as completed within this of its end


def fly(track_path: str, speed: float | None, policy: str, max_speed_mps: float, max_sim_s: float,
        detector_overrides: dict | None = None, navigator_overrides: dict | None = None,
        trace_file: str | None = None, detector_type: Callable[[DetectorSettings], LineDetector] = LineDetector) -> dict:
    track = load_track(track_path)
    sim_settings = dataclasses.replace(SimSettings(), world=track_path, clock="lockstep", max_speed_mps=max_speed_mps)
    sim = Simulation(track, sim_settings)
    plan = getattr(track, "route_plan", ()) or ()
    detector = detector_type(dataclasses.replace(DetectorSettings(), route_plan=tuple(plan),
                                                **(detector_overrides or {})))
    nav_settings = dataclasses.replace(NavigatorSettings(), policy=policy, speed_mps=speed, **(navigator_overrides or {}))
    controller = Controller(nav_settings)
    route = track.route
    follower = RouteFollower(route)
    xtes: list[float] = []
    progress = 0.0
    frame = sim.advance_to_next_frame()
    rows = []
    wall = time.perf_counter()
    decisions = []
    laps_done = False
    while True:
        state = frame.state
        progress, xte = follower.update(state.position[:2])
        if state.phase == FlightPhase.FOLLOW:
            xtes.append(xte)
        if sim.flight_over or frame.stamp_ns / 1e9 > max_sim_s:
            break
        if route.closed and progress >= route.length_m and not laps_done:
            laps_done = sim.request_land("laps done")  # what the monitor asks once the lap is flown
        next_frame = sim.advance_to_next_frame()
        image = CameraImage.from_array(frame.seq, frame.stamp_ns, frame.image_bgr, sim_settings.hfov_deg,
                                       sim_settings.pitch_deg, pose_xyz_m=state.position, pose_rpy_rad=state.rpy,
                                       velocity_mps=state.velocity,
                                       mount_offset_m=(0.0, 0.0, -sim_settings.camera_drop_m))
        result = detector.process(frame.image_bgr, frame.seq, frame.stamp_ns, Capture.of(image, detector.mount_offset_m))
        line = result.line_message(frame.seq)
        if line.branch_choice is not None:
            decisions.append((frame.seq, line.branch_choice))
        out = controller.update(Direction(frame.seq, frame.seq, frame.stamp_ns, result.command), line)
        if out.land_reason is not None:
            sim.request_land(out.land_reason)
        sim.set_command(VelocitySetpoint(out.vx_mps, out.vy_mps, 0.0, out.yaw_rate_rps))
        if trace_file:
            rows.append([frame.stamp_ns / 1e9, *state.position, state.rpy[2], xte, out.vx_mps, out.vy_mps,
                         out.yaw_rate_rps, len(line.path or ()), line.path_end or "-", out.mode.value])
        frame = next_frame
    sim.close()
    final = frame.state
    completed_progress = route.length_m if route.closed else route.length_m - END_TOLERANCE_M
    end_error = None if route.closed else float(np.linalg.norm(np.array(final.position[:2]) - track.route_end_m))
    xte_arr = np.array(xtes) if xtes else np.zeros(1)
    if trace_file:
        with open(trace_file, "w") as f:
            for row in rows:
                f.write(" ".join(str(round(v, 4)) if isinstance(v, float) else str(v) for v in row) + "\n")
    return {
        "track": Path(track_path).name,
        "completed": final.phase == FlightPhase.LANDED and progress >= completed_progress - 1e-6,
        "completion_pct": round(100.0 * min(progress / route.length_m, 1.0), 1),
        "end_error_m": None if end_error is None else round(end_error, 3),
        "xte_rms_m": round(float(np.sqrt(np.mean(xte_arr**2))), 4),
        "xte_p95_m": round(float(np.percentile(xte_arr, 95)), 4),
        "xte_max_m": round(float(xte_arr.max()), 4),
        "flight_s": round(final.stamp_ns / 1e9, 1),
        "crashed": final.phase == FlightPhase.CRASHED,
        "phase": str(final.phase),
        "end_reason": sim.end_reason,
        "decisions": decisions,
        "wall_s": round(time.perf_counter() - wall, 1),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tracks", nargs="+")
    parser.add_argument("--speed", type=float, default=None)
    parser.add_argument("--policy", default="path")
    parser.add_argument("--max-speed-mps", type=float, default=1.0, help="camera_sim's clamp (raise for > 1 m/s)")
    parser.add_argument("--max-sim-s", type=float, default=400.0)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--json", default=None)
    parser.add_argument("--trace", default=None, help="with one track: write a per-frame trace to this file")
    parser.add_argument("--set", action="append", default=[], help="detector.NAME=VALUE or navigator.NAME=VALUE")
    args = parser.parse_args()
    det, nav = {}, {}
    for item in args.set:
        key, value = item.split("=", 1)
        service, name = key.split(".", 1)
        (det if service == "detector" else nav)[name] = float(value)
    tracks = []
    for name in args.tracks:
        path = Path(name)
        tracks += sorted(str(p) for p in path.glob("*.json")) if path.is_dir() else [name]
    # A folder may hold other JSON (an earlier --json result): say which files are not tracks, fly the rest.
    for name in list(tracks):
        try:
            load_track(name)
        except TrackError as exc:
            print(f"skipped: {exc}", file=sys.stderr)
            tracks.remove(name)
    if not tracks:
        print("closed_loop: no track to fly", file=sys.stderr)
        return 2
    results = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(fly, t, args.speed, args.policy, args.max_speed_mps, args.max_sim_s, det, nav,
                               args.trace if len(tracks) == 1 else None) for t in tracks]
        for future in futures:
            r = future.result()
            results.append(r)
            end = "-" if r["end_error_m"] is None else f"{r['end_error_m']:.3f}"
            print(f"{r['track']:<28} {'yes' if r['completed'] else 'NO ':<4} {r['completion_pct']:6.1f}% end {end:>6} "
                  f"rms {r['xte_rms_m']:.4f} p95 {r['xte_p95_m']:.4f} max {r['xte_max_m']:.4f} "
                  f"t {r['flight_s']:6.1f} s {'CRASH' if r['crashed'] else ''} {r['end_reason']} "
                  f"[{r['wall_s']} s wall]", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
