"""``mavline bench [--quick] [--json FILE]``: the benchmark suite, printed as a table and written as JSON.

Sections (every one is in the JSON; a section that did not run holds ``{"skipped": why}``):

    machine       cores, CPU model, platform, versions, commit, date, load average at the start
    detector      per-frame time (median, p99) of the shipped pipeline and of the paper baseline on rendered
                  warehouse frames at each size, their ratio, and the median cost of each stage
    render        the onboard camera's render cost per frame at each size, and the frame rate one core can render
    physics       full simulation ticks and bare stepSimulation calls per second
    transport     one-way Zenoh latency of a 320x240 frame between two processes, peer to peer, via a router, and
                  via a router over mutual TLS
    equivalence   the floor-warp renderer against TinyRenderer on seeded poses: line-mask IoU, centroid shift
    closed_loop   all four services: real time (camera FPS, frame -> command latency; also beside --busy spinning
                  processes), lockstep (sim s per wall s; the serial loop and the render process), and the peer
                  simulator's bare simulation (PyFlyt, if installed) alternated with our serial lockstep flights,
                  and the ratio
    fleet         --vehicles 1, 2, 4 in lockstep: frames per second per vehicle and in all, CPU used; 4 also with
                  TinyRenderer (the renderer before issue 12), the pair flown twice, alternated, and the ratio
    security      mavline up as shipped (mutual TLS, access policy) against --insecure, lockstep, alternated:
                  camera FPS and frame -> command latency median/p99 of each, and their ratio
    targets       where each figure stands against the issue's targets (the run never fails on them)

``--only PART[,PART]`` (micro, transport, equivalence, closed_loop, fleet, security) runs some parts only, to take
noisy figures again. ``--busy N`` also flies real time beside N busy processes (the machine made slower), as shipped
and then with every process placed by the OS; ``--busy-flights K`` flies that pair K times, alternated, and pools
their frames (the p99 of one flight spreads by a few ms); ``--lockstep-flights K`` (3 unless --quick) flies the serial
lockstep flight K times, with a peer run before the first and after each, and compares their means;
``--peer-python PY`` names the Python that has PyFlyt (default: MAVLINE_BENCH_PEER_PYTHON, the project's .venv-peer
made by ``./dev.sh peer``, or this one if it has PyFlyt; without any, the peer is skipped with one line).
``--quick`` (about a minute) shortens the micro-benchmarks, flies lockstep for 15 wall seconds only and skips the
real-time flight and the fleet; the full run takes about ten minutes. Benchmarks print figures; they never fail on
timing: the exit code is 0 unless the suite itself broke.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common import config
from common.track import TrackError, load_track
from services.bench.stats import load_average, machine

PAPER_FPS = 2.8  # Soh & Ho's system, frames per second
FORMAT = "mavline-bench/1"
DEFAULT_SIZES = ((160, 120), (320, 240), (640, 480))
SECURITY_PAIRS = 3
PARTS = ("micro", "transport", "equivalence", "closed_loop", "fleet", "security")  # what --only may name
REALTIME_P99_MS = 20.0  # the real-time target: frame -> command p99 under this (issue 12)


@dataclass(frozen=True)
class BenchPlan:
    """How much of the suite to run and how long each part takes (the test runs a tiny plan)."""

    quick: bool = False
    world: str = "env1"
    micro: bool = True  # detector, render and physics
    sizes: tuple[tuple[int, int], ...] = DEFAULT_SIZES
    frames_per_size: int = 30  # distinct rendered frames (and render timings) per size
    detector_repeats: int = 600  # frames processed by each detector per size
    physics_s: float = 1.5  # wall seconds of each physics measurement
    transport_frames: int = 300  # frames sent over each route, at 30 Hz
    realtime_flight: bool = True
    lockstep_flight: bool = True
    lockstep_timeout_s: float | None = None  # None: the whole flight
    fleet_counts: tuple[int, ...] = (1, 2, 4)
    fleet_wall_s: float = 40.0
    fleet_baseline_count: int | None = 4  # this fleet also flown with TinyRenderer, as the baseline
    fleet_baseline_pairs: int = 2  # that pair flown this many times, alternated (ours, tiny, tiny, ours, ...)
    equivalence_poses_per_world: int = 50  # 0: skip the renderer equivalence
    render_process_too: bool = True  # lockstep also with the render process on
    busy: int = 0  # real time also beside this many busy processes
    busy_flights: int = 1  # alternated pairs (split, shared) of busy flights, their frames pooled
    lockstep_flights: int = 3  # serial lockstep flights, each followed by a peer run (the first one preceded by one)
    peer_python: str | None = None  # the Python that has PyFlyt (None: none found, the peer is skipped)
    peer_sim_s: float = 20.0  # sim seconds of each peer run
    security_pairs: int = 0  # pairs of alternated flights with and without TLS (a full `mavline bench`: SECURITY_PAIRS)
    security_wall_s: float = 30.0
    runs_dir: Path | None = None  # where the flights' run folders go (None: a temporary folder, removed after)

    @classmethod
    def quick_plan(cls, **overrides: Any) -> BenchPlan:
        values: dict[str, Any] = dict(quick=True, frames_per_size=8, detector_repeats=200, physics_s=0.5,
                                      transport_frames=90, realtime_flight=False, lockstep_timeout_s=15.0,
                                      fleet_counts=(), equivalence_poses_per_world=5, render_process_too=False,
                                      lockstep_flights=1, peer_sim_s=5.0, security_pairs=0)
        values.update(overrides)
        return cls(**values)


def run_suite(plan: BenchPlan, progress: Any = print) -> dict[str, Any]:
    """Every section of the results, as plain JSON-ready data."""
    from services.bench.micro import run_micro
    from services.bench.transport import run_transport

    results: dict[str, Any] = {"format": FORMAT, "quick": plan.quick, "machine": machine(), "world": plan.world}
    if plan.micro:
        progress(f"micro-benchmarks: render, physics, detector at {', '.join(f'{w}x{h}' for w, h in plan.sizes)} ...")
        results.update(run_micro(plan.world, plan.sizes, plan.frames_per_size, plan.detector_repeats, plan.physics_s))
    else:
        results.update({name: {"skipped": "not asked for (--only)"} for name in ("detector", "render", "physics")})
    if plan.transport_frames:
        progress(f"Zenoh transport: {plan.transport_frames} frames peer to peer, through a router, through it over "
                 "mutual TLS ...")
        results["transport"] = run_transport(plan.transport_frames)
    else:
        results["transport"] = {"skipped": "not asked for (--only)"}
    if plan.equivalence_poses_per_world:
        from services.bench.equivalence import run_equivalence

        progress(f"renderer equivalence: {plan.equivalence_poses_per_world} poses per world, both renderers ...")
        result = run_equivalence(poses_per_world=plan.equivalence_poses_per_world)
        results["equivalence"] = {**result["summary"], "load": load_average()}
    else:
        results["equivalence"] = {"skipped": "not asked for"}
    flights_wanted = plan.realtime_flight or plan.lockstep_flight or plan.fleet_counts or plan.security_pairs
    if flights_wanted:
        from services.bench.flights import (peer_runner, run_closed_loop, run_fleet, run_security_cost,
                                            temporary_runs_dir)

        runs_dir = plan.runs_dir or temporary_runs_dir()
        try:
            if plan.realtime_flight or plan.lockstep_flight:
                progress(f"closed loop: {'a whole real-time flight, then ' if plan.realtime_flight else ''}"
                         f"lockstep {'(whole flight)' if plan.lockstep_timeout_s is None else f'for {plan.lockstep_timeout_s:g} s'}"
                         f" over {plan.world} ...")
                if plan.peer_python is None:
                    progress("peer: PyFlyt is not installed (./dev.sh peer, or --peer-python): skipping the peer")
                peer = None if plan.peer_python is None else peer_runner(plan.peer_python, plan.peer_sim_s)
                results["closed_loop"] = run_closed_loop(runs_dir, plan.world, plan.realtime_flight,
                                                         plan.lockstep_timeout_s, plan.busy, plan.render_process_too,
                                                         peer, plan.busy_flights, plan.lockstep_flights)
                if peer is None:
                    results["closed_loop"]["peer"] = {"skipped": "PyFlyt is not installed (./dev.sh peer, or "
                                                                 "--peer-python PYTHON)"}
            else:
                results["closed_loop"] = {"skipped": "not asked for"}
            if plan.fleet_counts:
                progress(f"fleet: --vehicles {', '.join(map(str, plan.fleet_counts))} in lockstep, "
                         f"{plan.fleet_wall_s:g} s each ...")
                results["fleet"] = run_fleet(runs_dir, plan.world, list(plan.fleet_counts), plan.fleet_wall_s,
                                             plan.fleet_baseline_count, plan.fleet_baseline_pairs)
            else:
                results["fleet"] = {"skipped": "--quick: three fleet flights take about three minutes"
                                    if plan.quick else "not asked for"}
            if plan.security_pairs:
                progress(f"security: {plan.security_pairs} pairs of lockstep flights with and without TLS, "
                         f"{plan.security_wall_s:g} s each, alternated ...")
                results["security"] = run_security_cost(runs_dir, plan.world, plan.security_pairs,
                                                        plan.security_wall_s)
            else:
                results["security"] = {"skipped": "--quick" if plan.quick else "not asked for"}
        finally:
            if plan.runs_dir is None:
                shutil.rmtree(runs_dir, ignore_errors=True)
    else:
        results["closed_loop"] = {"skipped": "not asked for"}
        results["fleet"] = {"skipped": "not asked for"}
        results["security"] = {"skipped": "not asked for"}
    results["machine"]["load_end"] = load_average()
    results["targets"] = evaluate_targets(results)
    return results


# ---------------------------------------------------------------------------------------------------------------
# Targets (issue 6); reported, never enforced


def _get(data: Any, *path: str) -> Any:
    for key in path:
        if not isinstance(data, dict) or key not in data:
            return None
        data = data[key]
    return data


def _target(name: str, value: Any, goal: str, met: bool | None, figure: str) -> dict[str, Any]:
    return {"target": name, "goal": goal, "value": value, "figure": figure,
            "status": "not measured" if met is None else ("met" if met else "missed")}


def _ok(value: Any, test: Any) -> bool | None:
    return None if value is None else bool(test(value))


def realtime_targets(name: str, key: str, flight: dict[str, Any]) -> list[dict[str, Any]]:
    """The three real-time targets of one real-time flight's figures (``closed_loop.<key>``)."""
    fps_mean, fps_min = flight.get("camera_fps_mean"), flight.get("camera_fps_min")
    p99 = flight.get("latency_frame_to_cmd_ms_p99")
    return [
        _target(f"{name}: camera FPS mean", fps_mean, ">= 29", _ok(fps_mean, lambda v: v >= 29.0),
                f"closed_loop.{key}.camera_fps_mean"),
        _target(f"{name}: camera FPS min", fps_min, ">= 25", _ok(fps_min, lambda v: v >= 25.0),
                f"closed_loop.{key}.camera_fps_min"),
        _target(f"{name}: frame -> command p99", p99, f"< {REALTIME_P99_MS:g} ms",
                _ok(p99, lambda v: v < REALTIME_P99_MS),
                f"closed_loop.{key}.latency_frame_to_cmd_ms_p99"),
    ]


def evaluate_targets(results: dict[str, Any]) -> list[dict[str, Any]]:
    shipped = _get(results, "detector", "320x240", "shipped", "median_ms")
    baseline = _get(results, "detector", "320x240", "baseline", "median_ms")
    realtime = _get(results, "closed_loop", "realtime") or {}
    busy = _get(results, "closed_loop", "realtime_busy") or {}
    lockstep = _get(results, "closed_loop", "lockstep") or {}
    fleet4 = _get(results, "fleet", "4", "fps_total")
    fleet4_vs_tiny = _get(results, "fleet", "4", "vs_tiny")
    vs_peer = _get(results, "closed_loop", "peer", "ours_vs_peer")
    iou_min = _get(results, "equivalence", "iou_min")
    shift_max = _get(results, "equivalence", "centroid_shift_px_max")

    whole = lockstep.get("whole_flight")
    factor = lockstep.get("realtime_factor")

    ok = _ok
    return [
        _target("detector 320x240 median", shipped, "<= 1 ms", ok(shipped, lambda v: v <= 1.0),
                "detector.320x240.shipped.median_ms"),
        _target("detector 320x240 vs baseline", None if not (shipped and baseline) else baseline / shipped,
                "baseline median / shipped median >= 1", ok(shipped and baseline, lambda _: baseline >= shipped),
                "detector.320x240.speedup_vs_baseline"),
        *realtime_targets("real time", "realtime", realtime),
        _target("lockstep: whole env1 flight", factor, ">= 2 x real time",
                None if factor is None or not whole else factor >= 2.0, "closed_loop.lockstep.realtime_factor"),
        _target("fleet of 4: frames per second in all", fleet4, ">= 80", ok(fleet4, lambda v: v >= 80.0),
                "fleet.4.fps_total"),
        _target("fleet of 4: vs TinyRenderer", fleet4_vs_tiny, ">= 2 x the fps in all", ok(fleet4_vs_tiny,
                lambda v: v >= 2.0), "fleet.4.vs_tiny"),
        _target("lockstep vs PyFlyt bare simulation", vs_peer, ">= 2 x", None if vs_peer is None or not whole
                else vs_peer >= 2.0, "closed_loop.peer.ours_vs_peer"),
        *realtime_targets("real time, busy", "realtime_busy", busy),
        _target("renderer: line-mask IoU min", iou_min, ">= 0.95", ok(iou_min, lambda v: v >= 0.95),
                "equivalence.iou_min"),
        _target("renderer: centroid shift max", shift_max, "<= 2 px", ok(shift_max, lambda v: v <= 2.0),
                "equivalence.centroid_shift_px_max"),
    ]


# ---------------------------------------------------------------------------------------------------------------
# The table


def _f(value: Any, digits: int = 2, unit: str = "") -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        return f"{value:.{digits}f}{unit}"
    return str(value)


def _load(load: Any) -> str:
    return "load " + "/".join(f"{v:.1f}" for v in load) if load else ""


def _measured(results: dict[str, Any], section: str) -> dict[str, Any]:
    """A section's figures, or {} when it is missing or was skipped."""
    data = results.get(section) or {}
    return {} if "skipped" in data else data


def _cores(cpu: dict[str, Any]) -> str:
    flying = cpu.get("while_flying") or {}
    return f"{_f(flying.get('cores_used'), 2)} cores while flying ({_f(cpu.get('cores_used'), 2)} over the whole run)"


def format_table(results: dict[str, Any]) -> str:
    m = results["machine"]
    v = m["versions"]
    lines = [
        f"mavline bench{' --quick' if results.get('quick') else ''}  {m['date_utc']}  commit {m.get('git') or '?'}",
        f"machine: {m['cores']} cores, {m['cpu_model']}; {m['platform']}",
        f"versions: Python {v.get('python')}, eclipse-zenoh {v.get('eclipse-zenoh')}, opencv "
        f"{v.get('opencv-python-headless')}, pybullet {v.get('pybullet')}, numpy {v.get('numpy')}",
        f"load average (1/5/15 min): start {'/'.join(map(str, m['load_start']))}, "
        f"end {'/'.join(map(str, m.get('load_end', [])))}",
        "",
        f"1. Detector per frame, rendered {results.get('world')} frames (ms)",
        "   size       shipped median   p99 | baseline median   p99 | baseline/shipped | line found shipped/baseline",
    ]
    detector, render = _measured(results, "detector"), _measured(results, "render")
    if not detector:
        lines.append("   skipped")
    for size, d in detector.items():
        s, b = d["shipped"], d["baseline"]
        lines.append(f"   {size:<9}  {_f(s['median_ms'], 3):>14} {_f(s['p99_ms'], 3):>5} | {_f(b['median_ms'], 3):>15}"
                     f" {_f(b['p99_ms'], 3):>5} | {_f(d['speedup_vs_baseline'], 2):>16} | "
                     f"{_f(100 * s['found_frac'], 0)} % / {_f(100 * b['found_frac'], 0)} %   {_load(d.get('load'))}")
    lines.append("   stage medians (ms)   threshold  morphology  canny  hough  filter")
    for size, d in detector.items():
        for name in ("shipped", "baseline"):
            st = d[name]["stages_median_ms"]
            lines.append(f"   {size:<9} {name:<9} {_f(st['threshold'], 3):>10} {_f(st['morphology'], 3):>11} "
                         f"{_f(st['canny'], 3):>6} {_f(st['hough'], 3):>6} {_f(st['filter'], 3):>7}")
    lines.append("   colour threshold (ms) vs today's (the yellow band alone), and the whole pipeline shipped/band-only")
    for size, d in detector.items():
        c = d.get("colour")
        if c:
            presets = "  ".join(f"{name} {_f(c['threshold_median_ms'][name], 3)} ({_f(r, 2)}x)"
                                for name, r in c["threshold_ratio_vs_band"].items())
            lines.append(f"   {size:<9} band {_f(c['threshold_median_ms']['band'], 3)}  {presets}  pipeline "
                         f"{_f(c['pipeline_ratio_vs_band'], 2)}x")
    lines += ["", "2. Onboard camera render (floor_warp, the default, and TinyRenderer, taking turns per frame) and physics",
              "   size       renderer     median ms   p99 ms   frames/s one core can render   tiny/floor_warp"]
    if not render:
        lines.append("   skipped")
    for size, by_renderer in render.items():
        for renderer in ("floor_warp", "tiny"):
            r = by_renderer.get(renderer) or {}
            ratio = _f(by_renderer.get("tiny_vs_floor_warp"), 1) if renderer == "floor_warp" else ""
            lines.append(f"   {size:<9}  {renderer:<11} {_f(r.get('median_ms'), 2):>9} {_f(r.get('p99_ms'), 2):>8}   "
                         f"{_f(r.get('max_fps_one_core'), 1):>6}   {ratio:>28}   {_load(by_renderer.get('load'))}")
    eq = _measured(results, "equivalence")
    if eq:
        lines.append(f"   the same picture: {eq['poses']} poses ({eq['poses_with_paint_in_view']} with paint in view), "
                     f"line-mask IoU min {_f(eq['iou_min'], 4)} mean {_f(eq['iou_mean'], 4)}, centroid shift max "
                     f"{_f(eq['centroid_shift_px_max'], 2)} px mean {_f(eq['centroid_shift_px_mean'], 2)} px "
                     f"(within 2 px on {eq.get('centroid_within_target', '-')} of {eq.get('centroid_compared', '-')}), "
                     f"frames identical {eq['frames_identical']}/{eq['poses']} (python -m services.bench.equivalence: "
                     f"per pose)")
    ph = _measured(results, "physics")
    if ph:
        lines.append(f"   physics: {_f(ph['ticks_per_s'], 0)} full ticks/s ({_f(ph['tick_ms_per_frame'], 2)} ms per "
                     f"frame of {ph['physics_hz'] // 30} ticks), bare stepSimulation {_f(ph['bare_steps_per_s'], 0)}"
                     f"/s   {_load(ph.get('load'))}")
    tr = _measured(results, "transport")
    lines += ["", f"3. Zenoh transport, one way, {tr.get('frame', '(skipped)')} at 30 Hz, two processes",
              "   route       median ms   p99 ms   max ms   received"]
    for route in ("peer", "router", "router_tls"):
        t = tr.get(route)
        if t:
            lines.append(f"   {route:<10}  {_f(t['median_ms'], 3):>9} {_f(t['p99_ms'], 3):>8} {_f(t['max_ms'], 2):>8}"
                         f"   {t['received']}/{t['sent']}   {_load(t.get('load'))}")
    lines += ["", "4. Closed loop, all four services"]
    cl = results.get("closed_loop", {})
    if "skipped" in cl:
        lines.append(f"   skipped: {cl['skipped']}")
    rt = cl.get("realtime", {})
    if "skipped" in rt:
        lines.append(f"   real time: skipped ({rt['skipped']})")
    elif rt:
        lines.append(f"   real time: camera fps mean/min/max {_f(rt.get('camera_fps_mean'), 1)}/"
                     f"{_f(rt.get('camera_fps_min'), 0)}/{_f(rt.get('camera_fps_max'), 0)} (paper: {PAPER_FPS}); "
                     f"frame -> command median {_f(rt.get('latency_frame_to_cmd_ms_median'), 1)} ms, p99 "
                     f"{_f(rt.get('latency_frame_to_cmd_ms_p99'), 1)} ms; completed {_f(rt.get('completed'))}; "
                     f"CPU {_cores(rt['cpu'])}   load {_load(rt['load']['before'])[5:]} -> "
                     f"{_load(rt['load']['after'])[5:]}")
    for key, placed in (("realtime_busy", ""), ("realtime_busy_shared", ", every process placed by the OS")):
        rb = cl.get(key, {})
        if not rb:
            continue
        flights = rb.get("flights", [])
        several = len(flights) > 1
        lines.append(f"   real time beside {rb['busy_processes']} busy process(es){placed}"
                     f"{f', {len(flights)} flights pooled' if several else ''}: camera fps mean/min/max "
                     f"{_f(rb.get('camera_fps_mean'), 1)}/{_f(rb.get('camera_fps_min'), 0)}/"
                     f"{_f(rb.get('camera_fps_max'), 0)}{' (the worst flight)' if several else ''}; frame -> command "
                     f"median {_f(rb.get('latency_frame_to_cmd_ms_median'), 1)} ms, p99 "
                     f"{_f(rb.get('latency_frame_to_cmd_ms_p99'), 1)} ms; completed {_f(rb.get('completed'))}   "
                     f"load {_load(rb['load']['before'])[5:]} -> {_load(rb['load']['after'])[5:]}")
        if several:
            late = rb.get("frames_over_ms", {})
            each = ", ".join(_f(flight.get("latency_frame_to_cmd_ms_p99"), 1) for flight in flights)
            lines.append(f"      p99 of each flight: {each} ms; {_f(late.get('pct'), 1)} % of "
                         f"{rb.get('frames_pooled')} frames over {_f(late.get('limit_ms'), 0)} ms")
        if rb.get("p99_vs_quiet") is not None:
            lines.append(f"      p99 against the quiet flight above: {_f(rb['p99_vs_quiet'], 2)} x (the busy processes "
                         f"leave the flight software half the CPU)")
    for key, name in (("lockstep", "lockstep"), ("lockstep_render_process", "lockstep, render process")):
        ls = cl.get(key, {})
        span = "whole flight" if ls.get("whole_flight") else "first part of the flight (--quick)"
        if "flights" in ls:
            flights = ls["flights"]
            each = ", ".join(_f(flight.get("realtime_factor"), 2) for flight in flights)
            cpu = ", ".join(_f((flight["cpu"].get("while_flying") or {}).get("cores_used"), 2) for flight in flights)
            lines.append(f"   {name} ({span}), {len(flights)} flights: {_f(ls.get('realtime_factor'), 2)} sim s per "
                         f"wall s on average ({each}); camera {_f(ls.get('camera_fps_mean'), 1)} fps; frame -> "
                         f"command median {_f(ls.get('latency_frame_to_cmd_ms_median'), 1)} ms; completed "
                         f"{_f(ls.get('completed'))}; CPU while flying {cpu} cores   load "
                         f"{_load(ls['load']['before'])[5:]} -> {_load(ls['load']['after'])[5:]}")
        elif ls:
            lines.append(f"   {name} ({span}): {_f(ls.get('realtime_factor'), 2)} sim s per wall s "
                         f"({_f(ls.get('sim_time_s'), 1)} sim s in {_f(ls.get('wall_time_s'), 1)} wall s); camera "
                         f"{_f(ls.get('camera_fps_mean'), 1)} fps; frame -> command median "
                         f"{_f(ls.get('latency_frame_to_cmd_ms_median'), 1)} ms; completed {_f(ls.get('completed'))}; "
                         f"CPU {_cores(ls['cpu'])}   load {_load(ls['load']['before'])[5:]} -> "
                         f"{_load(ls['load']['after'])[5:]}")
    peer = cl.get("peer", {})
    if "skipped" in peer:
        lines.append(f"   peer (PyFlyt): skipped: {peer['skipped']}")
    elif peer:
        runs = ", ".join(_f(run.get("sim_s_per_wall_s"), 2) for run in peer["runs"])
        each = peer.get("ours_vs_peer_each") or []
        around = ("before and after our lockstep flight" if len(each) < 2 else
                  f"before our first lockstep flight and after each of the {len(each)}")
        lines.append(f"   peer (PyFlyt {peer['runs'][0].get('versions', {}).get('PyFlyt')}, one quadrotor, down camera "
                     f"320x240 at 30 fps, bare simulation), {around}: {runs} sim s per wall s; ours / peer "
                     f"{_f(peer.get('ours_vs_peer'), 2)}")
        if len(each) > 1:
            lines.append(f"      each flight of ours against the peer runs on either side: "
                         f"{', '.join(_f(ratio, 2) for ratio in each)}")
    lines += ["", "5. Fleet, lockstep, each vehicle its own camera_sim, detector and navigator; one monitor"]
    fl = results.get("fleet", {})
    if "skipped" in fl:
        lines.append(f"   skipped: {fl['skipped']}")
    else:
        lines.append("   N   fps per vehicle (each)          fps in all   CPU cores while flying (camera_sim/detector/"
                     "navigator/monitor)")
        for count, f in fl.items():
            if count.endswith("_pairs"):
                continue  # the alternated pairs: one line after the table
            count = count.replace("_tiny", " tiny")
            each = "/".join(_f(x.get("camera_fps_mean"), 1) for x in f["vehicles"].values())
            flying = f["cpu"].get("while_flying") or {}
            by = flying.get("cores_by_service", {})
            split = "/".join(_f(by.get(s), 2) for s in ("camera_sim", "detector", "navigator", "monitor"))
            vs = f" ({_f(f['vs_tiny'], 2)} x tiny)" if f.get("vs_tiny") else ""
            lines.append(f"   {count:<6} {_f(f['fps_per_vehicle_mean'], 1):>5} ({each:<22}) "
                         f"{_f(f['fps_total'], 1):>8}{vs}   {_f(flying.get('cores_used'), 2)} ({split})   load "
                         f"{_load(f['load']['before'])[5:]} -> {_load(f['load']['after'])[5:]}")
        for key, pairs in fl.items():
            if key.endswith("_pairs"):
                count = key.removesuffix("_pairs")
                ours = ", ".join(_f(value, 1) for value in pairs["fps_total"])
                tiny = ", ".join(_f(value, 1) for value in pairs["fps_total_tiny"])
                lines.append(f"   {count} against tiny, {len(pairs['fps_total'])} alternated pairs (ours, tiny, tiny, "
                             f"ours, ...): {ours} against {tiny} frames per second in all: "
                             f"{_f(fl[count].get('vs_tiny'), 2)} x")
    lines += ["", "6. The cost of security: mavline up (mutual TLS, access policy) vs --insecure, lockstep, alternated"]
    sec = results.get("security", {})
    if "skipped" in sec or not sec:
        lines.append(f"   skipped: {sec.get('skipped', 'not run')}")
    else:
        lines.append("   kind       camera fps   frame -> command median ms   p99 ms   (medians of the flights)")
        for kind in ("tls", "insecure"):
            med = sec["median"][kind]
            lines.append(f"   {kind:<9}  {_f(med['camera_fps_mean'], 1):>10}   "
                         f"{_f(med['latency_frame_to_cmd_ms_median'], 2):>26}   {_f(med['latency_frame_to_cmd_ms_p99'], 1):>6}")
        ratio = sec["tls_over_insecure"]
        loads = [f["load"]["before"][0] for kind in sec["flights"].values() for f in kind]
        lines.append(f"   tls / insecure: fps {_f(ratio['camera_fps_mean'], 3)}, latency median "
                     f"{_f(ratio['latency_frame_to_cmd_ms_median'], 3)}, p99 {_f(ratio['latency_frame_to_cmd_ms_p99'], 3)}"
                     f"   ({sec['pairs']} pairs, load {_f(min(loads), 1)}-{_f(max(loads), 1)})")
    lines += ["", "Targets (reported, never enforced)"]
    for t in results.get("targets", []):
        value = t["value"]
        lines.append(f"   {t['status']:<12} {t['target']:<38} {_f(value, 2):>8}  (goal {t['goal']})")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = config.CommandLineParser(
        prog="mavline bench",
        description="Benchmarks: the detector against the paper's pipeline, render cost, Zenoh latency, the closed "
                    "loop and a fleet; a table on stdout (progress on stderr), optionally JSON. Never fails on timing.")
    parser.add_argument("--quick", action="store_true",
                        help="about a minute: shorter micro-benchmarks, 15 s of lockstep, no real-time or fleet flight")
    parser.add_argument("--json", metavar="FILE", help="also write every figure to FILE as JSON")
    parser.add_argument("--world", default="env1", help="world to render and fly (default env1)")
    parser.add_argument("--only", metavar="PART[,PART]",
                        help=f"run only these parts ({', '.join(PARTS)}), e.g. to take noisy figures again when the "
                             "machine is quieter")
    parser.add_argument("--busy", type=int, default=0, metavar="N",
                        help="also fly real time beside N busy processes (one per core: the machine made twice as slow)")
    parser.add_argument("--busy-flights", type=int, default=1, metavar="K",
                        help="with --busy: fly the busy pair (as shipped, then every process placed by the OS) K "
                             "times, alternated, and pool their frames (one flight's p99 spreads by a few ms)")
    parser.add_argument("--lockstep-flights", type=int, default=None, metavar="K",
                        help=f"fly the serial lockstep flight K times, with a peer run before the first and after "
                             f"each (default {BenchPlan.lockstep_flights}; 1 with --quick): the ratio to the peer is "
                             f"their means'")
    parser.add_argument("--peer-python", metavar="PYTHON",
                        help="the Python that has PyFlyt for the peer (default: MAVLINE_BENCH_PEER_PYTHON, .venv-peer "
                             "made by ./dev.sh peer, or this Python if it has PyFlyt)")
    parser.add_argument("--runs-dir", metavar="DIR",
                        help="keep the flights' run folders in DIR (default: a temporary folder, removed after)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        load_track(args.world)
    except TrackError as exc:
        print(f"mavline bench: error: {exc}", file=sys.stderr)
        return 2
    if args.busy < 0:
        print(f"mavline bench: error: --busy {args.busy}: must be >= 0", file=sys.stderr)
        return 2
    if args.busy_flights < 1 or (args.busy_flights > 1 and not args.busy):
        problem = "must be >= 1" if args.busy_flights < 1 else "needs --busy N (the flights it repeats)"
        print(f"mavline bench: error: --busy-flights {args.busy_flights}: {problem}", file=sys.stderr)
        return 2
    if args.lockstep_flights is not None and args.lockstep_flights < 1:
        print(f"mavline bench: error: --lockstep-flights {args.lockstep_flights}: must be >= 1", file=sys.stderr)
        return 2
    from services.bench.flights import find_peer_python

    overrides: dict[str, Any] = {"world": args.world, "busy": args.busy, "busy_flights": args.busy_flights,
                                 "peer_python": find_peer_python(args.peer_python),
                                 "runs_dir": Path(args.runs_dir) if args.runs_dir else None}
    if args.lockstep_flights is not None:
        overrides["lockstep_flights"] = args.lockstep_flights
    if args.only:
        parts = [part.strip() for part in args.only.split(",") if part.strip()]
        unknown = [part for part in parts if part not in PARTS]
        if unknown or not parts:
            print(f"mavline bench: error: --only {args.only}: choose from {', '.join(PARTS)}", file=sys.stderr)
            return 2
        base = BenchPlan.quick_plan() if args.quick else BenchPlan()
        overrides.update(micro="micro" in parts,
                         transport_frames=base.transport_frames if "transport" in parts else 0,
                         equivalence_poses_per_world=base.equivalence_poses_per_world if "equivalence" in parts else 0,
                         realtime_flight=base.realtime_flight and "closed_loop" in parts,
                         lockstep_flight="closed_loop" in parts,
                         fleet_counts=base.fleet_counts if "fleet" in parts else (),
                         security_pairs=SECURITY_PAIRS if "security" in parts else 0)
    elif not args.quick:
        overrides["security_pairs"] = SECURITY_PAIRS
    plan = BenchPlan.quick_plan(**overrides) if args.quick else BenchPlan(**overrides)

    def progress(text: str) -> None:
        print(f"... {text}", file=sys.stderr, flush=True)

    if plan.quick:
        progress("--quick: micro-benchmarks shortened, lockstep flown for 15 s only (not a whole flight), no "
                 "real-time flight and no fleet")
    results = run_suite(plan, progress)
    print(format_table(results))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
        print(f"\nfigures written to {args.json}")
    return 0
