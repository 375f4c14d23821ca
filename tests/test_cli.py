"""The mavline command and `mavline up` argument checks (no flight here: see tests/integration)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from services import cli, launcher

PHOTOS = Path(__file__).resolve().parent / "data" / "real_lines"


def run_mavline(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "services.cli", *args], capture_output=True, text=True, timeout=60)


def test_help_lists_every_command() -> None:
    result = run_mavline("--help")
    assert result.returncode == 0
    for command in cli.COMMANDS:
        assert command in result.stdout


def test_unknown_command_is_exit_2() -> None:
    result = run_mavline("fly-to-the-moon")
    assert result.returncode == 2
    assert "unknown command 'fly-to-the-moon'" in result.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--world", "env9"], "unknown world 'env9'"),
        (["--world", "/nonexistent/track.json"], "no such track file"),
        (["--speed", "-1"], "--speed -1.0"),
        (["--laps", "0"], "--laps 0"),
        (["--timeout", "0"], "--timeout 0.0"),
        (["--id", "a/b"], "vehicle id"),
        (["--vehicles", "0"], "--vehicles 0"),
        (["--vehicles", "2", "--id", "a b"], "vehicle id"),
        (["--camera", "/nonexistent/walk.mp4"], "--camera /nonexistent/walk.mp4: no such file"),
        (["--camera", str(PHOTOS / "LICENSE")], "not a video OpenCV can read"),
        (["--camera", str(PHOTOS), "--world", "env2"], "--camera: --world does not apply to a dry run"),
        (["--camera", str(PHOTOS), "--vehicles", "2"], "--vehicles does not apply to a dry run"),
        (["--camera-config", "camera.yaml"], "--camera-config: only with --camera"),
        (["--camera", str(PHOTOS), "--camera-config", "/nonexistent.yaml"], "no such file"),
    ],
)
def test_up_rejects_bad_options_with_one_line(args: list[str], message: str) -> None:
    result = run_mavline("up", *args)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_up_unknown_option_is_exit_2() -> None:
    result = run_mavline("up", "--wrold", "env1")
    assert result.returncode == 2
    assert "unrecognized arguments" in result.stderr


@pytest.mark.parametrize("args", [["router"], ["health", "detector"], ["replay", "flight.mcap"], ["view"], ["detect"],
                                  ["report", "runs/x"]],
                         ids=lambda args: args[0])
def test_unknown_option_is_one_line_and_exit_2(args: list[str]) -> None:
    """The commands with their own parser say it as the services and `mavline up` do: no usage dump."""
    result = run_mavline(*args, "--bogus")
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert result.stderr.splitlines() == [
        f"mavline {args[0]}: error: unrecognized arguments: --bogus (--help lists the options)"], result.stderr


def test_plan_wires_every_service_to_the_router_over_mutual_tls() -> None:
    args = launcher.build_parser().parse_args(["--world", "env2", "--clock", "lockstep", "--speed", "0.1"])
    tls = "tls/127.0.0.1:7999"
    plan = {spec.service: spec for spec in launcher.plan_services(args, Path("r"), Path("creds"), tls)}
    assert set(plan) == {"router", "camera_sim", "detector", "navigator", "monitor"}
    router = plan["router"].args
    assert [router[i + 1] for i, word in enumerate(router) if word == "--listen"] == [launcher.DEFAULT_LISTEN, tls]
    assert router[router.index("--access") + 1] == "observe"
    for name in ("camera_sim", "detector", "navigator", "monitor"):
        args_of = plan[name].args
        assert args_of[args_of.index("--connect") + 1] == tls and args_of[args_of.index("--mode") + 1] == "client"
        assert args_of[args_of.index("--tls-dir") + 1] == str(Path("creds") / name), "each its own certificate"
    assert "0.1" in plan["navigator"].args and "0.1" in plan["monitor"].args


def test_insecure_plan_has_one_plain_endpoint_and_no_access_policy() -> None:
    args = launcher.build_parser().parse_args(["--insecure"])
    plan = {spec.service: spec for spec in launcher.plan_services(args, Path("r"))}
    assert "--access" not in plan["router"].args and "--tls-dir" not in plan["router"].args
    assert all(spec.args[spec.args.index("--connect") + 1] == launcher.DEFAULT_LISTEN
               for name, spec in plan.items() if name != "router")


def test_dry_run_plan_puts_the_camera_in_camera_sims_place() -> None:
    args = launcher.build_parser().parse_args(["--camera", "walk.mp4", "--timeout", "30", "--camera-config", "c.yaml",
                                               "--speed", "0.1"])
    plan = {spec.service: spec for spec in launcher.plan_services(args, run_dir=Path("r"))}
    assert set(plan) == {"camera", "detector", "navigator", "monitor"}, "no simulator"
    camera = plan["camera"].args
    assert camera[camera.index("--listen") + 1] == launcher.DEFAULT_LISTEN
    assert camera[camera.index("--source") + 1] == "walk.mp4" and camera[camera.index("--config") + 1] == "c.yaml"
    assert camera[camera.index("--wait-for") + 1] == "detector,navigator,monitor"
    for name in ("detector", "navigator", "monitor"):
        assert plan[name].args[plan[name].args.index("--connect") + 1] == launcher.DEFAULT_LISTEN
    monitor = plan["monitor"].args
    assert monitor[monitor.index("--dry-run") + 1] == "true" and monitor[monitor.index("--timeout-s") + 1] == "30.0"
    assert "--world" not in monitor and "0.1" in plan["navigator"].args


def test_fleet_plan_gives_each_vehicle_its_own_services_and_one_monitor() -> None:
    args = launcher.build_parser().parse_args(["--vehicles", "3", "--clock", "lockstep"])
    plan = {spec.name: spec for spec in launcher.plan_services(args, Path("r"), Path("c"), "tls/127.0.0.1:7999")}
    assert set(plan) == {f"{service}/mav{i}" for service in ("camera_sim", "detector", "navigator")
                         for i in range(3)} | {"monitor", "router"}
    for name, spec in plan.items():
        if name not in ("monitor", "router"):
            assert spec.args[spec.args.index("--id") + 1] == name.split("/")[1]
            assert spec.args[spec.args.index("--connect") + 1] == "tls/127.0.0.1:7999"
    monitor = plan["monitor"].args
    assert monitor[monitor.index("--vehicles") + 1] == "mav0,mav1,mav2"


def test_fleet_ids_take_the_id_as_prefix() -> None:
    args = launcher.build_parser().parse_args(["--vehicles", "2", "--id", "drone"])
    assert launcher.vehicle_ids(args) == ["drone0", "drone1"]
    assert launcher.vehicle_ids(launcher.build_parser().parse_args([])) == ["mav0"]


def test_placement_splits_one_vehicle_in_real_time_only() -> None:
    def placement(*argv: str) -> str:
        return launcher.placement_of(launcher.build_parser().parse_args(list(argv)))

    assert placement() == launcher.SPLIT
    assert placement("--clock", "lockstep") == launcher.SHARED
    assert placement("--vehicles", "2") == launcher.SHARED
    assert placement("--camera", "walk.mp4") == launcher.SHARED
    assert placement("--clock", "lockstep", "--placement", "split") == launcher.SPLIT
    assert placement("--placement", "shared") == launcher.SHARED


def test_a_split_puts_the_flight_software_on_the_upper_cpus_and_the_rest_on_the_others() -> None:
    args = launcher.build_parser().parse_args(["--view"])
    specs = launcher.plan_services(args, Path("r"), Path("c"), "tls/127.0.0.1:7999")
    two = {spec.service: spec.cpus for spec in launcher.place(specs, launcher.SPLIT, (0, 1))}
    assert two == {"router": (0,), "camera_sim": (0,), "detector": (1,), "navigator": (1,), "monitor": (0,),
                   "view": (0,)}
    five = {spec.service: spec.cpus for spec in launcher.place(specs, launcher.SPLIT, (0, 2, 3, 5, 7))}
    assert five["detector"] == five["navigator"] == (5, 7)
    assert five["camera_sim"] == five["monitor"] == five["router"] == (0, 2, 3)
    assert all(spec.cpus is None for spec in launcher.place(specs, launcher.SHARED, (0, 1)))
    with pytest.raises(ValueError, match="at least 2 CPUs"):
        launcher.place(specs, launcher.SPLIT, (0,))
    assert launcher.describe_placement(launcher.place(specs, launcher.SPLIT, (0, 1))) == \
        "detector, navigator on CPU 1; router, camera_sim, monitor, view on CPU 0"


def test_launch_json_says_where_each_service_runs(tmp_path: Path) -> None:
    args = launcher.build_parser().parse_args([])
    specs = launcher.place(launcher.plan_services(args, tmp_path), launcher.SPLIT, (0, 1))
    launcher.write_launch_file(tmp_path, [], specs)
    services = json.loads((tmp_path / "launch.json").read_text())["services"]
    assert {name: entry["cpus"] for name, entry in services.items()} == {
        "router": [0], "camera_sim": [0], "detector": [1], "navigator": [1], "monitor": [0]}


def test_a_started_service_runs_on_its_cpus_only() -> None:
    cpu = max(os.sched_getaffinity(0))
    probe = subprocess.run([sys.executable, "-c", "import os; print(sorted(os.sched_getaffinity(0)))"],
                           preexec_fn=launcher._child_setup((cpu,)), capture_output=True, text=True, timeout=30)
    assert probe.stdout.strip() == f"[{cpu}]", probe.stderr


def test_up_split_placement_on_one_cpu_is_one_line_and_exit_2() -> None:
    cpu = min(os.sched_getaffinity(0))
    result = subprocess.run([sys.executable, "-m", "services.cli", "up", "--placement", "split"],
                            preexec_fn=lambda: os.sched_setaffinity(0, {cpu}), capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip() == \
        "mavline up: error: --placement split: needs at least 2 CPUs, this process may use 1"


def test_a_service_whose_cpus_are_gone_still_starts() -> None:
    missing = max(os.sched_getaffinity(0)) + 4096  # no such CPU: sched_setaffinity refuses it
    probe = subprocess.run([sys.executable, "-c", "print('started')"], preexec_fn=launcher._child_setup((missing,)),
                           capture_output=True, text=True, timeout=30)
    assert probe.returncode == 0 and probe.stdout.strip() == "started", probe.stderr
