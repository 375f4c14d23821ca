"""The monitor's pure core: rate meters, metrics, end-of-run logic, frame joining and the run folder's files."""

from __future__ import annotations

import csv
import json
import math
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pytest

from common import config
from common.messages import Command, Direction, LineDetection, Phase, VehicleState, VelocityCommand
from common.track import Route, RouteFollower, load_track
from services.monitor.rates import RateMeter, TopicRates
from services.monitor.record import LINE_COLUMNS, STATE_COLUMNS, RunFolder, auto_run_dir, rates_columns
from services.monitor.settings import MonitorSettings
from services.monitor.shell import DEFAULTS
from services.monitor.stats import EndReason, FlightStats, FrameLog, RunEnd, end_point_error_m, summarize

NS = 1_000_000_000
FRAME_NS = NS // 30


# -- rates ----------------------------------------------------------------------------------------------------
def test_rate_meter_counts_the_window_and_drops_to_zero_when_the_stream_stops() -> None:
    meter = RateMeter(1.0)
    stamps = [i * FRAME_NS for i in range(90)]  # 3 s at 30 Hz
    for t in stamps:
        meter.add(t)
    assert meter.rate_hz(stamps[-1]) == pytest.approx(30.0, abs=1.0)
    assert meter.rate_hz(stamps[-1] + NS // 2) == pytest.approx(15.0, abs=1.0)
    assert meter.rate_hz(stamps[-1] + NS) == 0.0


def test_rate_meter_window_and_out_of_order_events() -> None:
    meter = RateMeter(0.5)
    times = [i * NS // 100 for i in range(100)]  # 100 Hz for 1 s
    for t in reversed(times):  # in reverse: the meter keeps them sorted
        meter.add(t)
    assert meter.rate_hz(times[-1]) == pytest.approx(100.0, abs=2.0)
    with pytest.raises(ValueError):
        RateMeter(0.0)


def test_topic_rates_wall_and_sim_clocks_differ_in_lockstep() -> None:
    rates = TopicRates(["camera", "state"], window_s=1.0)
    # Lockstep at half speed: 30 frames per sim second arrive over two wall seconds.
    for i in range(60):
        rates.add("camera", wall_ns=i * 2 * FRAME_NS, stamp_ns=i * FRAME_NS)
    wall, sim = rates.snapshot(wall_now_ns=59 * 2 * FRAME_NS, sim_now_ns=59 * FRAME_NS)
    assert wall["camera"] == pytest.approx(15.0, abs=1.0)
    assert sim["camera"] == pytest.approx(30.0, abs=1.0)
    assert wall["state"] == sim["state"] == 0.0


# -- summaries and metrics --------------------------------------------------------------------------------------
def test_summarize_known_values() -> None:
    summary = summarize([3.0, -4.0, 0.0, 1.0])
    assert summary.rms == pytest.approx(math.sqrt((9 + 16 + 0 + 1) / 4))
    assert (summary.min, summary.max, summary.mean, summary.count) == (-4.0, 3.0, 0.0, 4)
    assert summarize([]).rms is None and summarize([]).count == 0


def offset_trajectory(route: Route, offsets_m: np.ndarray, corner_clearance_m: float = 0.3) -> np.ndarray:
    """Points beside the route, each offset to the left by the given distance, kept away from the corners."""
    vertices_s = route.cum_s
    candidates = np.arange(0.05, route.length_m - 0.05, 0.02)
    usable = [s for s in candidates if np.min(np.abs(vertices_s - s)) > corner_clearance_m]
    chosen = np.array(usable)[np.linspace(0, len(usable) - 1, len(offsets_m)).astype(int)]
    points = []
    for s, offset in zip(chosen, offsets_m):
        i = int(np.searchsorted(route.cum_s, s, side="right") - 1)
        direction = route.seg_vec[i] / route.seg_len[i]
        normal = np.array([-direction[1], direction[0]])
        points.append(route.point_at(s) + offset * normal)
    return np.array(points)


def test_cross_track_metrics_from_a_synthetic_trajectory_along_env1() -> None:
    route = load_track("env1").route
    rng = np.random.default_rng(7)
    offsets_m = rng.uniform(-0.2, 0.2, 300)
    follower = RouteFollower(route)
    flight = FlightStats(target_altitude_m=1.0)
    for i, xy in enumerate(offset_trajectory(route, offsets_m)):
        _, xte_m = follower.update(xy)
        flight.add_state(i * FRAME_NS, Phase.FOLLOW, 1.0 + 0.01 * math.sin(i), xte_m, i * FRAME_NS)
    flight.add_state(301 * FRAME_NS, Phase.LANDED, 0.0, 5.0, 301 * FRAME_NS)  # not FOLLOW: not counted
    metrics = flight.metrics()
    expected = np.abs(offsets_m)
    assert metrics["xte_rms_m"] == pytest.approx(math.sqrt(np.mean(expected ** 2)), abs=1e-6)
    assert metrics["xte_p95_m"] == pytest.approx(np.percentile(expected, 95), abs=1e-6)
    assert metrics["xte_max_m"] == pytest.approx(expected.max(), abs=1e-6)
    assert metrics["follow_states"] == 300
    assert 0.99 <= metrics["alt_min_m"] < metrics["alt_mean_m"] < metrics["alt_max_m"] <= 1.01
    assert metrics["alt_err_rms_m"] == pytest.approx(0.01 / math.sqrt(2), rel=0.05)


def test_flight_times_lost_events_camera_gaps_and_follow_only_rates() -> None:
    flight = FlightStats()
    flight.add_state(0, Phase.TAKEOFF, 0.0, 0.0, wall_ns=0)
    flight.add_state(2 * NS, Phase.FOLLOW, 1.0, 0.0, wall_ns=4 * NS)
    flight.add_state(12 * NS, Phase.LANDED, 0.0, 0.0, wall_ns=24 * NS)
    flight.end(12 * NS, 24 * NS)
    for found, following in [(True, False), (False, False), (True, True), (False, True), (False, True),
                             (True, True), (False, True)]:
        flight.add_line(found, following)
    for seq in (0, 1, 2, 5, 6, 8):
        flight.add_camera_frame(seq)
    flight.add_rate_sample(False, {"camera": 5.0}, {"camera": 30.0})
    flight.add_rate_sample(True, {"camera": 20.0}, {"camera": 30.0})
    flight.add_rate_sample(True, {"camera": 28.0}, {"camera": 29.0})
    metrics = flight.metrics()
    assert metrics["flight_time_s"] == 10.0 and metrics["sim_time_s"] == 12.0
    assert metrics["wall_time_s"] == 24.0 and metrics["realtime_factor"] == 0.5
    assert metrics["lost_line_events"] == 2
    assert (metrics["camera_frames"], metrics["camera_frames_missed"]) == (6, 3)
    assert (metrics["camera_fps_mean"], metrics["camera_fps_min"], metrics["camera_fps_max"]) == (24.0, 20.0, 28.0)
    assert (metrics["camera_sim_fps_min"], metrics["camera_sim_fps_max"]) == (29.0, 30.0)


def test_end_point_error_is_where_the_flight_ended_against_the_route_end() -> None:
    route = load_track("env1").route  # open; ends at (-3.1809, -6.5318)
    end = route.points[-1]
    flight = FlightStats()
    flight.add_state(0, Phase.FOLLOW, 1.0, 0.0, wall_ns=0, xy_m=(end[0] + 0.3, end[1]))
    flight.add_state(NS, Phase.LANDED, 0.0, 0.0, wall_ns=NS, xy_m=(end[0] - 0.06, end[1] + 0.08))
    flight.end(NS, NS)
    flight.add_state(2 * NS, Phase.LANDED, 0.0, 0.0, wall_ns=2 * NS, xy_m=(9.0, 9.0))  # after the end: not it
    assert flight.metrics()["end_xy_m"] == pytest.approx([end[0] - 0.06, end[1] + 0.08])
    assert end_point_error_m(end, False, flight.end_xy_m) == pytest.approx(0.10)
    assert end_point_error_m(end, True, flight.end_xy_m) is None  # a loop has no end
    assert end_point_error_m(end, False, FlightStats().end_xy_m) is None  # no state: no position
    assert FlightStats().metrics()["end_xy_m"] is None


# -- end of the run ---------------------------------------------------------------------------------------------
def test_closed_route_asks_to_land_once_after_the_laps_then_completes_on_landing() -> None:
    end = RunEnd(route_length_m=10.0, closed=True, laps=2)
    reasons = [end.on_state(Phase.FOLLOW, p, wall_s=p) for p in np.arange(0.0, 21.0, 0.5)]
    asked = [(p, r) for p, r in zip(np.arange(0.0, 21.0, 0.5), reasons) if r is not None]
    assert asked == [(20.0, "laps done")], f"expected one request at 20 m, got {asked}"
    assert not end.ended
    end.on_state(Phase.LANDING, 20.6, wall_s=30)
    end.on_state(Phase.LANDED, 20.6, wall_s=31)
    assert end.ended and end.completed and end.end_reason == EndReason.LANDED
    assert end.completion_pct == 100.0


@pytest.mark.parametrize(("final_progress_m", "completed"), [(9.6, True), (9.4, False)])
def test_open_route_end_tolerance(final_progress_m: float, completed: bool) -> None:
    end = RunEnd(route_length_m=10.0, closed=False, laps=3, end_tolerance_m=0.5)
    assert end.laps == 1 and end.target_m == 10.0  # laps mean nothing on an open route
    for p in np.linspace(0.0, final_progress_m, 20):
        assert end.on_state(Phase.FOLLOW, p, wall_s=0.0) is None  # the navigator lands an open route, not us
    end.on_state(Phase.LANDED, final_progress_m, wall_s=1.0)
    assert end.completed is completed
    assert end.completion_pct == pytest.approx(final_progress_m * 10.0)


def test_crash_ends_the_run_not_completed() -> None:
    end = RunEnd(route_length_m=10.0, closed=False)
    end.on_state(Phase.FOLLOW, 9.9, wall_s=0.0)
    end.on_state(Phase.CRASHED, 9.9, wall_s=0.1)
    assert end.ended and end.crashed and not end.completed and end.end_reason == EndReason.CRASHED


def test_a_landed_state_before_any_flight_does_not_end_the_run() -> None:
    end = RunEnd(route_length_m=10.0, closed=False)
    end.on_state(Phase.LANDED, 0.0, wall_s=0.0)
    assert not end.ended
    end.on_state(Phase.TAKEOFF, 0.0, wall_s=1.0)
    end.on_state(Phase.LANDED, 0.0, wall_s=2.0)
    assert end.ended and not end.completed


def test_timeout_asks_to_land_then_gives_up_after_the_grace_period() -> None:
    end = RunEnd(route_length_m=10.0, closed=True, timeout_s=60.0, land_grace_s=30.0)
    assert end.on_clock(59.0) is None
    assert end.on_clock(60.0) == "timeout"
    assert end.on_clock(61.0) is None  # once
    assert end.on_clock(89.0) is None and not end.ended
    end.on_clock(90.0)
    assert end.ended and end.end_reason == EndReason.NO_LANDING and not end.completed


def test_stop_marks_an_unfinished_run() -> None:
    end = RunEnd(route_length_m=10.0, closed=False)
    end.on_state(Phase.FOLLOW, 9.9, wall_s=0.0)
    end.stop()
    assert end.end_reason == EndReason.STOPPED and not end.completed


# -- joining frames ---------------------------------------------------------------------------------------------
def line(frame: int, found: bool = True) -> LineDetection:
    centroid = (160.0, 120.0) if found else None
    return LineDetection(frame, frame, frame * FRAME_NS, found, centroid, centroid, 0.0 if found else None, 2,
                         320, 240, 0.4)


def test_frame_log_joins_in_order_ages_out_and_ignores_repeats() -> None:
    log = FrameLog(max_age_s=1.0)
    ms = 1_000_000
    for frame in (0, 1, 2):
        log.add_frame(frame, frame * 33 * ms)
    log.add_line(line(1), 40 * ms)  # frame 1 answered first; frame 0 never gets a detection
    log.add_direction(Direction(0, 1, FRAME_NS, Command.FORWARD), 41 * ms)
    log.add_cmd(VelocityCommand(0, 1, FRAME_NS, 0.2, 0.0, 0.0, 0.0), 45 * ms)
    assert log.pop_finished(50 * ms) == []  # frame 1 is complete but waits behind frame 0
    finished = log.pop_finished(1000 * ms)
    assert [r.frame_seq for r in finished] == [0, 1]
    assert finished[0].line is None and finished[1].complete
    assert finished[1].cmd_latency_ms == pytest.approx(45 - 33)
    assert finished[1].cmd_late  # frame 2 had arrived before frame 1's command
    log.add_cmd(VelocityCommand(1, 1, FRAME_NS, 0.2, 0.0, 0.0, 0.0), 1100 * ms)  # a repeat: ignored
    log.add_frame(3, 1500 * ms)
    remaining = log.pop_all(1600 * ms)
    assert [(r.frame_seq, r.cut_off) for r in remaining] == [(2, False), (3, True)]
    flight = FlightStats()
    for record in [*finished, *remaining]:
        flight.add_frame_record(record)
    metrics = flight.metrics()
    # Frame 0 got no detection and frame 2 nothing at all; frame 3 was cut off by the end of the run.
    assert (metrics["frames_without_line"], metrics["frames_without_cmd"]) == (2, 2)
    assert metrics["cmd_late_frames"] == 1
    assert metrics["latency_frame_to_cmd_ms_median"] == pytest.approx(12.0)


def test_a_lockstep_frame_is_late_only_once_a_frame_two_newer_has_arrived() -> None:
    """Lockstep sends frame N+1 before N is answered: N+1 before N's command is the protocol, N+2 is a lag."""
    ms = 1_000_000
    log = FrameLog()
    for seq in range(3):
        log.add_frame(seq, seq * ms, lockstep=True)
    log.add_cmd(VelocityCommand(0, 0, 0, 0.2, 0.0, 0.0, 0.0), 3 * ms)  # frame 2 is there already: late
    log.add_cmd(VelocityCommand(1, 1, FRAME_NS, 0.2, 0.0, 0.0, 0.0), 4 * ms)  # frame 2 only: on time
    log.add_frame(3, 5 * ms, lockstep=True)
    log.add_cmd(VelocityCommand(2, 2, 2 * FRAME_NS, 0.2, 0.0, 0.0, 0.0), 6 * ms)  # frame 3 only: on time
    records = {r.frame_seq: r for r in log.pop_all(10 * ms)}
    assert [records[seq].cmd_late for seq in (0, 1, 2)] == [True, False, False]


# -- the run folder ---------------------------------------------------------------------------------------------
def test_run_folder_files_and_columns(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path / "run", ["camera", "state"], start_wall_ns=10 * NS)
    state = VehicleState(0, 2 * NS, (1.0, 2.0, 1.0), (0.2, 0.0, 0.0), (0.0, 0.0, 0.5), 0.1, Phase.FOLLOW)
    folder.write_state(11 * NS, state, 1.5, 0.02)
    log = FrameLog()
    log.add_frame(3, 0)
    log.add_line(line(3), 1_000_000)
    log.add_direction(Direction(0, 3, 3 * FRAME_NS, Command.LEFT), 0)
    log.add_cmd(VelocityCommand(0, 3, 3 * FRAME_NS, 0.0, 0.0, 0.0, 0.4), 2_000_000)
    log.add_line(line(4, found=False), 0)
    for record in log.pop_all(0):
        folder.write_line(record)
    folder.write_rates(12 * NS, 2 * NS, {"camera": 30.0, "state": 29.0}, {"camera": 30.0, "state": 30.0})
    folder.write_metrics({"completed": True, "nan": float("nan")})
    folder.close()

    with (tmp_path / "run" / "state.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == STATE_COLUMNS
    assert rows[0]["wall_s"] == "1.0" and rows[0]["sim_s"] == "2.0" and rows[0]["phase"] == "follow"
    assert float(rows[0]["yaw"]) == 0.5 and float(rows[0]["xte_m"]) == 0.02
    with (tmp_path / "run" / "line.csv").open() as f:
        lines = list(csv.DictReader(f))
    assert tuple(lines[0]) == LINE_COLUMNS
    assert lines[0]["command"] == "left" and float(lines[0]["cmd_yaw_rate"]) == 0.4
    assert float(lines[0]["cmd_latency_ms"]) == 2.0 and lines[0]["found"] == "1"
    assert lines[1]["found"] == "0" and lines[1]["raw_x"] == "" and lines[1]["command"] == ""
    with (tmp_path / "run" / "rates.csv").open() as f:
        rates = list(csv.DictReader(f))
    assert tuple(rates[0]) == rates_columns(["camera", "state"])
    assert float(rates[0]["state_hz"]) == 29.0 and float(rates[0]["camera_sim_hz"]) == 30.0
    assert json.loads((tmp_path / "run" / "metrics.json").read_text()) == {"completed": True, "nan": None}


def test_auto_run_dir_name(tmp_path: Path) -> None:
    when = datetime(2026, 12, 14, 5, 6, 7, tzinfo=timezone.utc)
    first = auto_run_dir(tmp_path, "env2", when)
    assert first == tmp_path / "20261214T050607Z-env2"
    first.mkdir()
    assert auto_run_dir(tmp_path, "tracks/my.json", when).name == "20261214T050607Z-my"
    assert auto_run_dir(tmp_path, "env2", when).name == "20261214T050607Z-env2-2"


# -- settings ---------------------------------------------------------------------------------------------------
def test_default_yaml_matches_the_dataclass() -> None:
    assert config.load_settings(MonitorSettings, "monitor", env={}, defaults_file=DEFAULTS) == MonitorSettings()


@pytest.mark.parametrize("bad", [
    {"world": "env9"}, {"laps": 0}, {"policy": " "}, {"speed_mps": 0.0}, {"timeout_s": -1.0},
    {"end_tolerance_m": -0.1}, {"target_altitude_m": 0.0}, {"rate_window_s": 0.0}, {"land_grace_s": 0.0},
])
def test_settings_validation(bad: dict) -> None:
    with pytest.raises(ValueError):
        MonitorSettings(**bad).validate()


def test_settings_from_the_environment() -> None:
    env = {"MAVLINE_MONITOR_TIMEOUT_S": "120", "MAVLINE_MONITOR_EXIT_ON_END": "false", "MAVLINE_MONITOR_RUN_DIR": "x"}
    settings = config.load_settings(MonitorSettings, "monitor", env=env, defaults_file=DEFAULTS)
    assert (settings.timeout_s, settings.exit_on_end, settings.run_dir) == (120.0, False, "x")


def test_fleet_metrics_add_up_the_vehicles() -> None:
    from services.monitor.stats import FLEET_FORMAT, fleet_metrics

    one = {"completed": True, "crashed": False, "camera_frames": 900, "camera_fps_mean": 30.0,
           "rates_mean_hz": {"line": 29.5, "cmd_vel": 30.0}, "realtime_factor": 1.0}
    two = {**one, "completed": False, "camera_fps_mean": 25.0, "rates_mean_hz": {"line": 24.0, "cmd_vel": 25.0},
           "realtime_factor": 0.8}
    metrics = fleet_metrics("env1", {"mav0": one, "mav1": two}, 12.5)
    assert metrics["format"] == FLEET_FORMAT and metrics["vehicle_ids"] == ["mav0", "mav1"]
    assert not metrics["completed"] and metrics["completed_count"] == 1 and not metrics["crashed"]
    assert metrics["totals"]["camera_fps_mean"] == pytest.approx(55.0)
    assert metrics["totals"]["line_hz_mean"] == pytest.approx(53.5)
    assert metrics["totals"]["camera_frames"] == 1800
    assert metrics["totals"]["realtime_factor_min"] == pytest.approx(0.8)
    assert metrics["vehicles"]["mav1"] is two
    assert fleet_metrics("env1", {"mav0": one}, 1.0)["completed"]


def test_a_fleet_vehicle_sees_its_own_processes_in_launch_json() -> None:
    from services.monitor.run_info import vehicle_launch

    launch = {"format": "mavline-launch/1", "command": ["mavline", "up", "--vehicles", "2"],
              "services": {"camera_sim/mav0": {"argv": ["a"]}, "camera_sim/mav1": {"argv": ["b"]},
                           "detector/mav1": {"argv": ["c"]}, "monitor": {"argv": ["m"]}}}
    mine = vehicle_launch(launch, "mav1")
    assert mine["services"] == {"camera_sim": {"argv": ["b"]}, "detector": {"argv": ["c"]}, "monitor": {"argv": ["m"]}}
    assert mine["command"] == launch["command"] and mine["fleet_vehicle"] == "mav1"
