"""Helpers of the deployment tests: free ports, in-process Zenoh sessions, processes that are always reaped."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import zenoh

from common import config
from support.zenoh_sessions import free_port  # re-exported: the deploy tests import it from here

REPO = Path(__file__).resolve().parents[2]


def open_session(mode: str = "peer", connect: Sequence[str] = (), listen: Sequence[str] = ()) -> zenoh.Session:
    """A Zenoh session of the test itself, built by the project's one config loader."""
    settings = config.ZenohSettings(mode=mode, connect=tuple(connect), listen=tuple(listen))
    return zenoh.open(config.build_zenoh_config(settings))


def mavline_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "services.cli", *args]


def clean_env(**overrides: str) -> dict[str, str]:
    """The test's environment without any MAVLINE_* setting of the developer's shell, plus ``overrides``."""
    env = {name: value for name, value in os.environ.items() if not name.startswith("MAVLINE_")}
    env.update(overrides)
    return env


@contextlib.contextmanager
def running(argv: Sequence[str], log_path: Path, env: dict[str, str] | None = None,
            cwd: Path | None = None) -> Iterator[subprocess.Popen[bytes]]:
    """Start ``argv``; on leaving, SIGTERM it (then SIGKILL after 10 s) so no process outlives the test."""
    with log_path.open("wb") as log_file:
        proc = subprocess.Popen(list(argv), stdout=log_file, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=env if env is not None else clean_env(), cwd=cwd or REPO)
        try:
            yield proc
        finally:
            stop(proc)


def stop(proc: subprocess.Popen[bytes], grace_s: float = 10.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def wait_until(predicate, timeout_s: float, interval_s: float = 0.1) -> bool:
    """Poll ``predicate`` until it is true or ``timeout_s`` has passed; returns its last value."""
    deadline = time.monotonic() + timeout_s
    while True:
        if predicate():
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(interval_s)
