"""`mavline router`: a router-mode Zenoh session with the repository's router config, on loopback by default."""

from __future__ import annotations

import argparse
import json
import signal
import socket
import subprocess
import threading
from pathlib import Path

import pytest
import zenoh

from common import config
from services import router

from deploytools import REPO, clean_env, free_port, mavline_argv, open_session, running, stop, wait_until

FRAME_SIZE_B = 320 * 240 * 3  # a camera frame: far above one 64 KB batch, so it must be fragmented


def no_args() -> argparse.Namespace:
    return router.build_parser().parse_args([])


def port_open(port: int) -> bool:
    with socket.socket() as sock:
        return sock.connect_ex(("127.0.0.1", port)) == 0


def test_the_repository_router_file_is_the_default_and_listening_stays_on_loopback() -> None:
    settings = router.router_settings(no_args(), env={})
    assert settings.zenoh.config_file == str(REPO / "config" / "zenoh" / "router.json5")
    # The file listens on every interface (it is meant for the container); the command must not, unless asked.
    file_listen = json.loads(zenoh.Config.from_file(settings.zenoh.config_file).get_json("listen/endpoints"))
    assert file_listen == ["tcp/0.0.0.0:7447"]
    built = config.build_zenoh_config(settings.zenoh)
    assert json.loads(built.get_json("listen/endpoints")) == [router.DEFAULT_LISTEN] == ["tcp/127.0.0.1:7447"]
    assert json.loads(built.get_json("mode")) == "router"
    assert json.loads(built.get_json("scouting/multicast/enabled")) is False


def test_listen_connect_and_config_come_from_the_environment_like_every_service(tmp_path: Path) -> None:
    other_file = tmp_path / "router.json5"
    other_file.write_text('{ mode: "router" }')
    env = {"MAVLINE_ZENOH_LISTEN": "tcp/127.0.0.1:1234,tcp/127.0.0.1:1235",
           "MAVLINE_ZENOH_CONNECT": "tcp/10.0.0.1:7447", "MAVLINE_ZENOH_CONFIG": str(other_file)}
    settings = router.router_settings(no_args(), env=env)
    assert settings.zenoh.listen == ("tcp/127.0.0.1:1234", "tcp/127.0.0.1:1235")
    assert settings.zenoh.connect == ("tcp/10.0.0.1:7447",)
    assert settings.zenoh.config_file == str(other_file)
    cli = router.build_parser().parse_args(["--listen", "tcp/127.0.0.1:9"])
    assert router.router_settings(cli, env=env).zenoh.listen == ("tcp/127.0.0.1:9",)  # the flag beats the variable


def test_it_routes_camera_sized_samples_between_two_clients_and_stops_on_sigterm(tmp_path: Path) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with running(mavline_argv("router", "--listen", endpoint), tmp_path / "router.log") as proc:
        assert wait_until(lambda: port_open(port) or proc.poll() is not None, 20.0) and proc.poll() is None, (
            (tmp_path / "router.log").read_text())
        # Clients talk to nothing but their router, so a sample from one to the other proves it routes.
        with open_session("client", connect=[endpoint]) as subscriber_side, \
                open_session("client", connect=[endpoint]) as publisher_side:
            received: list[bytes] = []
            got_it = threading.Event()

            def on_sample(sample: zenoh.Sample) -> None:
                received.append(sample.payload.to_bytes())
                got_it.set()

            subscriber = subscriber_side.declare_subscriber("mav/test/camera/image", on_sample)
            payload = bytes(range(256)) * (FRAME_SIZE_B // 256)
            # The subscription takes a moment to reach the publisher's side through the router: keep putting.
            assert wait_until(lambda: publisher_side.put("mav/test/camera/image", payload) or got_it.is_set(),
                              10.0, interval_s=0.2)
            assert received[0] == payload
            subscriber.undeclare()
        assert stop(proc) == 0
    log_text = (tmp_path / "router.log").read_text()
    assert f"listening on {endpoint}" in log_text
    assert "stopped" in log_text


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_as_soon_as_it_listens_is_still_a_clean_exit_0(tmp_path: Path, stop_signal: int) -> None:
    # The port opens inside zenoh.open(), before the session exists: a signal then must not kill it half-open.
    port = free_port()
    with running(mavline_argv("router", "--listen", f"tcp/127.0.0.1:{port}"), tmp_path / "router.log") as proc:
        assert wait_until(lambda: port_open(port) or proc.poll() is not None, 20.0)
        proc.send_signal(stop_signal)
        assert proc.wait(15) == 0, (tmp_path / "router.log").read_text()
    assert "stopped" in (tmp_path / "router.log").read_text()


def test_a_port_in_use_is_one_line_and_exit_code_2() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = subprocess.run(mavline_argv("router", "--listen", f"tcp/127.0.0.1:{port}"), capture_output=True,
                                text=True, timeout=60, env=clean_env(), cwd=REPO)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert lines == [f"mavline router: error: cannot listen on tcp/127.0.0.1:{port}: address already in use "
                     "(is another router running?)"]


@pytest.mark.parametrize(("args", "message"), [
    (["--listen", "7447"], "zenoh endpoint '7447': expected PROTO/ADDRESS"),
    (["--zenoh-config", "/nonexistent/router.json5"], "zenoh config file '/nonexistent/router.json5': no such file"),
])
def test_bad_settings_are_one_line_and_exit_code_2(args: list[str], message: str) -> None:
    result = subprocess.run(mavline_argv("router", *args), capture_output=True, text=True, timeout=60,
                            env=clean_env(), cwd=REPO)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert message in result.stderr


def test_a_config_file_that_is_not_json5_is_exit_code_2(tmp_path: Path) -> None:
    broken = tmp_path / "router.json5"
    broken.write_text("{ mode: router, ")
    result = subprocess.run(mavline_argv("router", "--zenoh-config", str(broken), "--listen",
                                         f"tcp/127.0.0.1:{free_port()}"),
                            capture_output=True, text=True, timeout=60, env=clean_env(), cwd=REPO)
    assert result.returncode == 2
    assert result.stderr.startswith(f"mavline router: error: zenoh config file {broken}:")
