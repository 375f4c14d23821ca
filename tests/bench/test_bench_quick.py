"""mavline bench on tiny inputs: every section is in the JSON and the numbers are sane (no timing thresholds)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from services.bench.baseline import PaperBaseline
from services.bench.flights import ProcessTreeCpu
from services.bench.micro import COLOUR_PRESETS, STAGES, render_frames
from services.bench.suite import BenchPlan, evaluate_targets, format_table, run_suite

pytestmark = pytest.mark.xdist_group("bench_quick")  # one bench run for the module

SECTIONS = ("format", "quick", "machine", "world", "detector", "render", "physics", "transport", "equivalence",
            "closed_loop", "fleet", "targets")


@pytest.fixture(scope="module")
def results() -> dict:
    plan = BenchPlan(sizes=((80, 60), (160, 120)), frames_per_size=3, detector_repeats=20, physics_s=0.1,
                     transport_frames=15, realtime_flight=False, lockstep_flight=False, fleet_counts=(),
                     equivalence_poses_per_world=2)
    return run_suite(plan, progress=lambda text: None)


def test_every_section_is_there_and_is_json(results: dict) -> None:
    assert set(SECTIONS) <= set(results)
    assert json.loads(json.dumps(results)) == results
    assert results["closed_loop"] == {"skipped": "not asked for"} and "skipped" in results["fleet"]
    machine = results["machine"]
    assert machine["cores"] >= 1 and machine["cpu_model"] and machine["versions"]["eclipse-zenoh"]
    assert len(machine["load_start"]) == 3 and len(machine["load_end"]) == 3


def test_detector_and_render_figures_are_sane(results: dict) -> None:
    assert set(results["detector"]) == {"80x60", "160x120"} == set(results["render"])
    for size, figures in results["detector"].items():
        for name in ("shipped", "baseline"):
            timing = figures[name]
            assert timing["n"] == 20, f"{size} {name}: expected 20 frames timed, got {timing['n']}"
            assert 0 < timing["min_ms"] <= timing["median_ms"] <= timing["p99_ms"] <= timing["max_ms"]
            assert 0.0 <= timing["found_frac"] <= 1.0
            assert set(timing["stages_median_ms"]) == set(STAGES)
            assert all(value > 0 for value in timing["stages_median_ms"].values())
        assert figures["speedup_vs_baseline"] > 0
        colour = figures["colour"]  # the line-colour models against today's band
        assert set(colour["threshold_ratio_vs_band"]) == set(COLOUR_PRESETS)
        assert all(r > 0 for r in colour["threshold_ratio_vs_band"].values()) and colour["pipeline_ratio_vs_band"] > 0
        for renderer in ("floor_warp", "tiny"):
            render = results["render"][size][renderer]
            assert render["n"] == 3 and render["median_ms"] > 0 and render["max_fps_one_core"] > 0
        assert results["render"][size]["tiny_vs_floor_warp"] > 0
    physics = results["physics"]
    assert physics["ticks_per_s"] > 0 and physics["bare_steps_per_s"] > 0


def test_transport_delivers_every_frame_both_ways(results: dict) -> None:
    for route in ("peer", "router"):
        figures = results["transport"][route]
        assert figures["received"] == figures["sent"] == 15, f"{route}: {figures}"
        assert figures["payload_bytes"] == 320 * 240 * 3 + 8
        assert 0 < figures["median_ms"] <= figures["p99_ms"]


def test_targets_and_table_cover_every_goal(results: dict) -> None:
    targets = {t["target"]: t for t in results["targets"]}
    assert len(targets) == 14
    assert targets["real time: camera FPS mean"]["status"] == "not measured"  # no flight in this plan
    assert targets["detector 320x240 median"]["status"] == "not measured"  # 320x240 was not in this plan
    table = format_table(results)
    for heading in ("1. Detector", "2. Onboard camera", "3. Zenoh transport", "4. Closed loop", "5. Fleet", "Targets"):
        assert heading in table
    assert "load average" in table


def test_targets_read_the_flight_figures() -> None:
    results = {"detector": {"320x240": {"shipped": {"median_ms": 0.5}, "baseline": {"median_ms": 0.6}}},
               "closed_loop": {"realtime": {"camera_fps_mean": 29.5, "camera_fps_min": 24.0,
                                            "latency_frame_to_cmd_ms_p99": 12.0},
                               "lockstep": {"realtime_factor": 2.1, "whole_flight": True}},
               "fleet": {"4": {"fps_total": 70.0, "vs_tiny": 2.5}}}
    results["closed_loop"].update(
        peer={"ours_vs_peer": 1.9},
        realtime_busy={"camera_fps_mean": 29.9, "camera_fps_min": 28.0, "latency_frame_to_cmd_ms_p99": 25.0})
    results["equivalence"] = {"iou_min": 0.999, "centroid_shift_px_max": 8.3}
    status = {t["target"]: t["status"] for t in evaluate_targets(results)}
    assert status == {"detector 320x240 median": "met", "detector 320x240 vs baseline": "met",
                      "real time: camera FPS mean": "met", "real time: camera FPS min": "missed",
                      "real time: frame -> command p99": "met", "lockstep: whole env1 flight": "met",
                      "fleet of 4: frames per second in all": "missed", "fleet of 4: vs TinyRenderer": "met",
                      "lockstep vs PyFlyt bare simulation": "missed", "real time, busy: camera FPS mean": "met",
                      "real time, busy: camera FPS min": "met", "real time, busy: frame -> command p99": "missed",
                      "renderer: line-mask IoU min": "met", "renderer: centroid shift max": "missed"}


def test_the_baseline_finds_the_line_in_a_rendered_frame() -> None:
    frames, _ = render_frames("env1", 320, 240, 2)
    baseline = PaperBaseline()
    answers = [baseline.process(frame, k * 33_333_333) for k, frame in enumerate(frames)]
    assert all(a.raw is not None and a.direction in ("forward", "left", "right") for a in answers)
    assert all(0 <= a.filtered[0] < 320 and 0 <= a.filtered[1] < 240 for a in answers)


def test_cpu_of_a_process_tree_is_counted() -> None:
    busy = "import time\nend = time.process_time() + 0.3\nwhile time.process_time() < end: pass\n"
    child = subprocess.Popen([sys.executable, "-c", f"import subprocess, sys; subprocess.run([sys.executable, '-c', "
                                                    f"{busy!r}])"])
    with ProcessTreeCpu(child.pid) as cpu:
        child.wait()
        time.sleep(0.05)
    figures = cpu.result()
    assert figures["processes"] == 2, figures  # the child and its grandchild
    assert all(label for label in figures["cpu_s_by_process"]), "every process keeps a label, exited ones too"
    assert figures["cpu_s_total"] > 0.0 and figures["wall_s"] > 0.0


def test_the_quick_plan_skips_the_long_flights() -> None:
    plan = BenchPlan.quick_plan()
    assert plan.quick and not plan.realtime_flight and plan.fleet_counts == ()
    assert plan.lockstep_timeout_s is not None
    assert np.prod(BenchPlan().sizes[1]) == 320 * 240


def test_only_some_parts_leaves_the_others_marked_skipped() -> None:
    plan = BenchPlan(micro=False, transport_frames=0, realtime_flight=False, lockstep_flight=False, fleet_counts=(),
                     equivalence_poses_per_world=0)
    results = run_suite(plan, progress=lambda text: None)
    for section in ("detector", "render", "physics", "transport", "equivalence", "closed_loop", "fleet"):
        assert "skipped" in results[section], section
    assert all(t["status"] == "not measured" for t in results["targets"])
    assert "skipped" in format_table(results)


def test_the_peer_is_skipped_in_one_line_without_pyflyt(tmp_path) -> None:
    from services.bench.flights import peer_runner, peer_section

    # A Python without PyFlyt: the project's own (PyFlyt lives in .venv-peer, apart) or one made to lack it.
    fake = tmp_path / "python"
    fake.write_text(f"#!/bin/sh\nexec {sys.executable} -S -I \"$@\"\n")
    fake.chmod(0o755)
    run = peer_runner(str(fake), 0.2)()
    assert set(run) == {"skipped"} and "PyFlyt is not installed" in run["skipped"], run
    assert peer_section([run, run], [5.0])["skipped"] == run["skipped"]


def test_the_peer_runs_when_pyflyt_is_there() -> None:
    from services.bench.flights import find_peer_python, peer_runner, peer_section

    python = find_peer_python()
    if python is None:
        pytest.skip("PyFlyt is not installed (./dev.sh peer): the peer is optional")
    run = peer_runner(python, 0.5)()
    assert "skipped" not in run, run
    assert run["sim_s"] >= 0.5 and run["wall_s"] > 0 and run["sim_s_per_wall_s"] > 0
    assert run["camera_frames"] >= 14 and run["resolution"] == [320, 240], run  # 30 fps of sim time
    section = peer_section([run, run], [2.0 * run["sim_s_per_wall_s"]])
    assert section["ours_vs_peer"] == pytest.approx(2.0)
