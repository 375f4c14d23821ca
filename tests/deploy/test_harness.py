"""The deployment tests' own machinery: compose interpolation, the namespace skip reason, the flight timing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import composefile
import stack


@pytest.mark.parametrize(("text", "env", "expected"), [
    ("${A:-x}", {}, "x"),
    ("${A:-x}", {"A": ""}, "x"),       # :- also replaces an empty value
    ("${A-x}", {"A": ""}, ""),         # - only an unset one
    ("${A}", {}, ""),
    ("a${A:-1}b${B-2}c", {"A": "z"}, "azb2c"),
    ("$$HOME", {}, "$HOME"),
    ("${MAVLINE_ROUTER_BIND:-127.0.0.1}:${MAVLINE_ROUTER_PORT:-7447}:7447", {}, "127.0.0.1:7447:7447"),
])
def test_interpolation_follows_compose(text: str, env: dict[str, str], expected: str) -> None:
    assert composefile.interpolate_text(text, env) == expected


def test_bare_dollar_variables_are_refused() -> None:
    with pytest.raises(composefile.ComposeError):
        composefile.interpolate_text("$HOME/x", {})


def test_two_defaults_for_one_variable_are_refused() -> None:
    with pytest.raises(composefile.ComposeError):
        composefile.variables("${A:-1} ${A:-2}")


def test_env_file_reader_takes_comments_blank_lines_and_empty_values(tmp_path: Path) -> None:
    env_file = tmp_path / ".env"
    env_file.write_text("# comment\n\nA=1\nB=\n")
    assert composefile.read_env_file(env_file) == {"A": "1", "B": ""}


def test_namespace_skip_reason_names_what_is_missing(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(stack.shutil, "which", lambda command: None if command == "ss" else f"/usr/bin/{command}")
    assert stack.netns_unavailable_reason() == "the 'ss' command (iproute2) is not installed"
    monkeypatch.setattr(stack.shutil, "which", lambda command: f"/usr/bin/{command}")
    monkeypatch.setattr(stack.os, "geteuid", lambda: 1000)
    assert stack.netns_unavailable_reason() == "network namespaces need root (CI runs as root)"


def test_flight_timing_takes_the_first_sign_of_each_frame_over_the_follow_phase(tmp_path: Path) -> None:
    observation = {
        "phases": [["takeoff", 0.0], ["follow", 1.0], ["landing", 2.0]],
        # frame 10 seen first as its state, frame 20 first as the frame itself; frame 5 is before the follow phase
        "frames": [[5, 0.5], [10, 1.004], [20, 1.100], [30, 1.200]],
        "states": [[5, 0.5], [10, 1.000], [20, 1.102], [30, 1.200]],
        "commands": [[5, 0.51], [10, 1.003], [20, 1.105]],  # frame 30 never answered
    }
    path = tmp_path / "observation.json"
    path.write_text(json.dumps(observation))
    timing = stack.flight_timing(path)
    assert (timing.frames, timing.answered) == (3, 2)
    assert timing.latency_median_ms == pytest.approx(4.0)  # (3 ms + 5 ms) / 2
    assert timing.latency_min_ms == pytest.approx(3.0)
    assert timing.latency_p99_ms == pytest.approx(5.0)
    assert timing.fps == pytest.approx(2 / 0.2)
