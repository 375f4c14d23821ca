"""The one config loader: precedence, conversion, and one-line errors."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from common import config


@dataclass(frozen=True)
class ExampleSettings:
    rate_hz: float = 30.0
    size_px: int = 320
    name: str = "env1"
    enabled: bool = False
    hsv_low: tuple[int, int, int] = (18, 94, 140)
    timeout_s: float | None = None
    note: str = field(default="x", metadata={"help": "free text"})

    def validate(self) -> None:
        if self.rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {self.rate_hz}")


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    config.add_common_arguments(parser)
    config.add_settings_arguments(parser, ExampleSettings)
    return parser.parse_args(argv)


def test_defaults() -> None:
    settings = config.load_settings(ExampleSettings, "example", parse([]), env={})
    assert settings == ExampleSettings()


def test_precedence_yaml_env_cli(tmp_path: Path) -> None:
    defaults = tmp_path / "defaults.yaml"
    defaults.write_text("rate_hz: 10\nsize_px: 100\nname: a\n")
    user = tmp_path / "user.yaml"
    user.write_text("size_px: 200\nhsv_low: [1, 2, 3]\n")
    env = {"MAVLINE_EXAMPLE_NAME": "from-env", "MAVLINE_EXAMPLE_ENABLED": "yes"}
    args = parse(["--config", str(user), "--name", "from-cli", "--timeout-s", "2.5"])
    settings = config.load_settings(ExampleSettings, "example", args, env=env, defaults_file=defaults)
    assert settings.rate_hz == 10.0
    assert settings.size_px == 200
    assert settings.hsv_low == (1, 2, 3)
    assert settings.name == "from-cli"
    assert settings.enabled is True
    assert settings.timeout_s == 2.5


def test_tuple_from_cli() -> None:
    settings = config.load_settings(ExampleSettings, "example", parse(["--hsv-low", "5,6,7"]), env={})
    assert settings.hsv_low == (5, 6, 7)


@pytest.mark.parametrize(
    ("argv", "env", "message"),
    [
        (["--rate-hz", "fast"], {}, "--rate-hz: 'fast' is not a valid float"),
        (["--rate-hz", "-1"], {}, "rate_hz must be > 0"),
        (["--rate-hz", "nan"], {}, "not a valid float"),
        (["--size-px", "1.5"], {}, "not a valid int"),
        (["--hsv-low", "1,2"], {}, "expected 3 values"),
        ([], {"MAVLINE_EXAMPLE_ENABLED": "maybe"}, "expected true or false"),
    ],
)
def test_bad_values_are_one_line_errors(argv: list[str], env: dict[str, str], message: str) -> None:
    with pytest.raises(config.ConfigError, match=message) as info:
        config.load_settings(ExampleSettings, "example", parse(argv), env=env)
    assert "\n" not in str(info.value)


def test_unknown_yaml_key_names_file_and_key(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("rate_hz: 5\nspeeed: 3\n")
    with pytest.raises(config.ConfigError, match=r"bad.yaml: unknown setting 'speeed'"):
        config.load_settings(ExampleSettings, "example", parse(["--config", str(path)]), env={})


def test_malformed_yaml(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("rate_hz: [1, 2\n")
    with pytest.raises(config.ConfigError, match="not valid YAML"):
        config.load_settings(ExampleSettings, "example", parse(["--config", str(path)]), env={})


def test_missing_yaml() -> None:
    with pytest.raises(config.ConfigError, match="cannot read"):
        config.load_settings(ExampleSettings, "example", parse(["--config", "/nonexistent.yaml"]), env={})


def test_common_settings_from_env_and_cli() -> None:
    env = {"MAVLINE_ID": "uav2", "MAVLINE_ZENOH_CONNECT": "tcp/127.0.0.1:7447, tcp/127.0.0.1:7448",
           "MAVLINE_ZENOH_MODE": "client"}
    common = config.load_common(parse([]), env)
    assert common.vehicle_id == "uav2"
    assert common.zenoh.mode == "client"
    assert common.zenoh.connect == ("tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448")
    assert common.zenoh.multicast_scouting is False
    common = config.load_common(parse(["--id", "uav3", "--listen", "tcp/127.0.0.1:0"]), env)
    assert common.vehicle_id == "uav3"
    assert common.zenoh.listen == ("tcp/127.0.0.1:0",)


@pytest.mark.parametrize(
    ("env", "message"),
    [
        ({"MAVLINE_ID": "bad/id"}, "vehicle id"),
        ({"MAVLINE_ZENOH_MODE": "satellite"}, "zenoh mode"),
        ({"MAVLINE_ZENOH_CONNECT": "localhost"}, "expected PROTO/ADDRESS"),
        ({"MAVLINE_ZENOH_CONFIG": "/nonexistent.json5"}, "no such file"),
    ],
)
def test_bad_common_settings(env: dict[str, str], message: str) -> None:
    with pytest.raises(config.ConfigError, match=message):
        config.load_common(parse([]), env)


def test_zenoh_config_builds() -> None:
    settings = config.ZenohSettings(mode="client", connect=("tcp/127.0.0.1:7447",))
    text = str(config.build_zenoh_config(settings))
    assert "tcp/127.0.0.1:7447" in text


def test_connect_timeout_from_cli_or_environment() -> None:
    assert config.load_common(parse([]), {}).zenoh.connect_wait_s == config.DEFAULT_CONNECT_WAIT_S
    assert config.load_common(parse([]), {"MAVLINE_ZENOH_CONNECT_TIMEOUT_S": "4"}).zenoh.connect_wait_s == 4.0
    assert config.load_common(parse(["--connect-timeout", "0"]), {}).zenoh.connect_wait_s == 0.0
    for bad in ("-1", "soon", "nan"):
        with pytest.raises(config.ConfigError, match="connect timeout"):
            config.load_common(parse(["--connect-timeout", bad]), {})


def test_client_mode_tries_the_router_for_the_connect_timeout() -> None:
    bounded = config.ZenohSettings(mode="client", connect=("tcp/127.0.0.1:7447",), connect_wait_s=4.0)
    assert '"timeout_ms":4000' in str(config.build_zenoh_config(bounded)).replace(" ", "")
    forever = config.ZenohSettings(mode="client", connect=("tcp/127.0.0.1:7447",), connect_wait_s=0.0)
    assert '"timeout_ms":-1' in str(config.build_zenoh_config(forever)).replace(" ", "")


def test_open_errors_are_one_readable_line() -> None:
    settings = config.ZenohSettings(connect=("tcp/127.0.0.1:1",), listen=("tcp/127.0.0.1:7447",), connect_wait_s=3)
    in_use = Exception("Can not create a new TCP listener bound to tcp/127.0.0.1:7447: [127.0.0.1:7447: Address "
                       "already in use (os error 98) at /root/.cargo/x.rs:61.] at /root/.cargo/y.rs:338.")
    assert config.describe_open_error(in_use, settings) == (
        "cannot listen on tcp/127.0.0.1:7447: address already in use")
    unreachable = Exception("Unable to connect to any of [Single(tcp/127.0.0.1:1)]. Timeout! at /root/z.rs:388.")
    assert config.describe_open_error(unreachable, settings) == (
        "cannot reach tcp/127.0.0.1:1: nothing answered within 3 s (--connect-timeout S waits longer)")
    other = Exception("Something odd at /root/.cargo/w.rs:1.\nsecond line")
    assert config.describe_open_error(other, settings) == "cannot open the Zenoh session: Something odd"


def test_command_line_errors_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    parser = config.CommandLineParser(prog="mavline thing")
    parser.add_argument("--rate", type=float)
    with pytest.raises(SystemExit) as stopped:
        parser.parse_args(["--bogus"])
    assert stopped.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["mavline thing: error: unrecognized arguments: --bogus (--help lists the options)"]


def test_mode_comes_from_the_zenoh_config_file_unless_given(tmp_path: Path) -> None:
    client_file = tmp_path / "client.json5"
    client_file.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7447"] } }')
    assert config.load_common(parse(["--zenoh-config", str(client_file)]), {}).zenoh.mode == "client"
    assert config.load_common(parse(["--zenoh-config", str(client_file), "--mode", "peer"]), {}).zenoh.mode == "peer"
    assert config.load_common(parse([]), {"MAVLINE_ZENOH_CONFIG": str(client_file)}).zenoh.mode == "client"
    plain_file = tmp_path / "plain.json5"
    plain_file.write_text("{}")
    assert config.load_common(parse(["--zenoh-config", str(plain_file)]), {}).zenoh.mode == "peer"


def test_lost_connections_are_retried_at_least_once_a_second() -> None:
    text = str(config.build_zenoh_config(config.ZenohSettings(mode="client", connect=("tcp/127.0.0.1:7447",))))
    assert '"period_max_ms":1000' in text.replace(" ", ""), "Zenoh's own backoff grows to 4 s"
