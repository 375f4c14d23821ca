"""tools/ab_flights.py: arms parsed, flown alternately with their own environment, pooled per arm, and refused with one
line when the command line is wrong. ``fly`` is replaced by synthetic run folders: flying is the bench's own tests'."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from services.bench.flights import FlightResult
from support.bench_flights import synthetic_flight

TOOL = Path(__file__).resolve().parents[1] / "tools" / "ab_flights.py"


@pytest.fixture(scope="module")
def tool() -> ModuleType:
    spec = importlib.util.spec_from_file_location("ab_flights", TOOL)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is made
    spec.loader.exec_module(module)
    return module


def test_an_arm_is_a_name_and_its_environment(tool: ModuleType) -> None:
    assert tool.parse_arm("shipped") == tool.Arm("shipped", {})
    assert tool.parse_arm("settle0:MAVLINE_CAMERA_SIM_REALTIME_SETTLE_S=0,X_Y=a=b") == tool.Arm(
        "settle0", {"MAVLINE_CAMERA_SIM_REALTIME_SETTLE_S": "0", "X_Y": "a=b"})
    assert tool.parse_arm("empty:VAR=") == tool.Arm("empty", {"VAR": ""})


@pytest.mark.parametrize("text, problem", [
    (":A=1", "its name must be"),
    ("has space", "its name must be"),
    ("a:X", "'X' is not VAR=VALUE"),
    ("a:1X=2", "'1X=2' is not VAR=VALUE"),
    ("a:,", "nothing after ':'"),
])
def test_a_bad_arm_says_what_is_wrong(tool: ModuleType, text: str, problem: str) -> None:
    with pytest.raises(tool.UsageError, match=problem):
        tool.parse_arm(text)


def test_arm_names_must_differ(tool: ModuleType) -> None:
    with pytest.raises(tool.UsageError, match="repeat"):
        tool.parse_arms(["a", "b:X=1", "a:X=2"])


def test_rounds_alternate_the_order(tool: ModuleType) -> None:
    arms = tool.parse_arms(["a", "b", "c"])
    assert [[arm.name for arm in tool.round_order(arms, k)] for k in (1, 2, 3)] == [
        ["a", "b", "c"], ["c", "b", "a"], ["a", "b", "c"]]


def test_wins_count_only_rounds_with_both_figures(tool: ModuleType) -> None:
    assert tool.wins([20.0, 25.0, None, 22.0], [19.0, 26.0, 10.0, 21.0], "realtime") == (2, 3)
    assert tool.wins([3.0, 3.5], [3.2, 3.4], "lockstep") == (1, 2)  # higher is better there


def test_an_arms_line_pools_its_flights_frames(tool: ModuleType, tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    first, second = list(rng.uniform(5.0, 30.0, 300)), list(rng.uniform(8.0, 22.0, 200))
    flights = [synthetic_flight(tmp_path / "1", first, 30.0, 29.0),
               synthetic_flight(tmp_path / "2", second, 29.8, 27.0)]
    line = tool.arm_line(tool.Arm("a"), flights, ["--world", "env1"], "realtime")
    pooled = first + second
    assert f"p99 {np.percentile(pooled, 99):.1f} ms over 500 frames" in line
    assert f"median {np.median(pooled):.1f}" in line
    assert f"p99 each {np.percentile(first, 99):.1f}, {np.percentile(second, 99):.1f}" in line
    late = 100.0 * sum(v > 20.0 for v in pooled) / 500
    assert f"{late:.1f} % over 20 ms" in line
    assert "worst mean 29.8 min 27" in line and "completed all" in line


def test_lockstep_arms_give_sim_seconds_per_wall_second(tool: ModuleType, tmp_path: Path) -> None:
    flights = [synthetic_flight(tmp_path / str(k), [7.0, 8.0], 30.0, 30.0, realtime_factor=factor)
               for k, factor in enumerate((3.0, 3.5))]
    assert tool.arm_line(tool.Arm("a"), flights, [], "lockstep").endswith("sim s per wall s 3.00, 3.50  (mean 3.25)")


@pytest.mark.parametrize("argv, problem", [
    (["a", "--rounds", "0"], "--rounds 0: must be at least 1"),
    (["a", "--busy", "-1"], "--busy -1: must be 0 or more"),
    (["a", "a"], "arm names repeat"),
    (["a", "b:X"], "'X' is not VAR=VALUE"),
])
def test_bad_command_lines_exit_2_with_one_line_and_fly_nothing(tool: ModuleType, monkeypatch: pytest.MonkeyPatch,
                                                                capsys: pytest.CaptureFixture[str], argv: list[str],
                                                                problem: str) -> None:
    monkeypatch.setattr(tool, "fly", lambda *args: pytest.fail("flew despite a bad command line"))
    assert tool.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and problem in err[0]


def test_flights_alternate_carry_each_arms_environment_and_pool(tool: ModuleType, monkeypatch: pytest.MonkeyPatch,
                                                                capsys: pytest.CaptureFixture[str],
                                                                tmp_path: Path) -> None:
    flown: list[tuple[list[str], str, dict[str, str]]] = []
    p99_of = {"base": [25.0, 24.0, 26.0], "lever": [22.0, 25.0, 21.0]}

    def fake_fly(up_args: list[str], runs_dir: Path, name: str, env: dict[str, str] | None = None) -> FlightResult:
        flown.append((up_args, name, dict(env or {})))
        arm, round_number = name.rsplit("-", 1)
        peak = p99_of[arm][int(round_number) - 1]
        return synthetic_flight(runs_dir / name, [10.0] * 99 + [peak], 30.0, 30.0)

    monkeypatch.setattr(tool, "fly", fake_fly)
    code = tool.main(["base", "lever:MAVLINE_X=1", "--rounds", "3", "--runs-dir", str(tmp_path), "--",
                      "--placement", "shared"])
    assert code == 0
    assert [name for _, name, _ in flown] == ["base-1", "lever-1", "lever-2", "base-2", "base-3", "lever-3"]
    assert all(env == ({"MAVLINE_X": "1"} if name.startswith("lever") else {}) for _, name, env in flown)
    assert all(args == ["--world", "env1", "--clock", "realtime", "--placement", "shared"] for args, _, _ in flown)
    out = capsys.readouterr().out
    assert "[6/6] round 3 lever" in out
    assert "lever beat base in 2 of 3 rounds" in out


def test_a_refused_up_command_stops_at_the_first_flight(tool: ModuleType, monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    calls: list[Any] = []

    def refused(up_args: list[str], runs_dir: Path, name: str, env: dict[str, str] | None = None) -> FlightResult:
        calls.append(name)
        return FlightResult(2, {}, {}, 0.1, [0.0] * 3, [0.0] * 3, ["mavline up: error: unrecognized arguments: --x"],
                            None)

    monkeypatch.setattr(tool, "fly", refused)
    assert tool.main(["a", "b", "--runs-dir", str(tmp_path), "--", "--x"]) == 2
    assert calls == ["a-1"]
    assert "unrecognized arguments: --x" in capsys.readouterr().err


def test_ctrl_c_sums_up_the_flights_that_landed(tool: ModuleType, monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    landed: list[str] = []

    def fly_until_interrupted(up_args: list[str], runs_dir: Path, name: str,
                              env: dict[str, str] | None = None) -> FlightResult:
        if len(landed) == 2:
            raise KeyboardInterrupt  # Ctrl-C during the third flight
        landed.append(name)
        return synthetic_flight(runs_dir / name, [12.0] * 100, 30.0, 30.0)

    monkeypatch.setattr(tool, "fly", fly_until_interrupted)
    assert tool.main(["a", "b", "--rounds", "2", "--runs-dir", str(tmp_path)]) == 130
    out = capsys.readouterr().out
    assert "stopped after 2 of 4 flights" in out
    assert "p99 each 12.0 | pooled median 12.0 p99 12.0 ms over 100 frames" in out  # each arm's one flight
    assert "b beat a in 0 of 1 rounds" in out
