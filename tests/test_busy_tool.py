"""tools/busy.py: the command's exit code comes through, and no busy process outlives the tool, however it ends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from support.processes import children, gone

REPO = Path(__file__).resolve().parents[1]
BUSY = [sys.executable, str(REPO / "tools" / "busy.py"), "--cores", "2", "--no-measure"]
TIMEOUT_S = 30.0  # generous: these wait for process start-up and exit only


def wait_for(condition, what: str) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not condition():
        assert time.monotonic() < deadline, f"still waiting for {what} after {TIMEOUT_S:.0f} s"
        time.sleep(0.02)


STARTED: list[subprocess.Popen[bytes]] = []


@pytest.fixture(autouse=True)
def no_tool_left_running() -> Iterator[None]:
    """A test that fails before its tool has stopped must not leave it (and its busy processes) spinning."""
    yield
    while STARTED:
        tool = STARTED.pop()
        if tool.poll() is None:
            os.killpg(tool.pid, signal.SIGKILL)  # its own process group: the busy processes and the command too
            tool.wait()


def start(tmp_path: Path, *command: str) -> tuple[subprocess.Popen[bytes], list[int]]:
    """busy.py with ``command``; returns it and its child processes (two busy ones, then the command's, if any)."""
    tool = subprocess.Popen([*BUSY, *command], stdin=subprocess.DEVNULL, stderr=(tmp_path / "busy.log").open("wb"),
                            start_new_session=True)  # a process group of its own, as a terminal gives a job
    STARTED.append(tool)
    wanted = 3 if command else 2
    wait_for(lambda: len(children(tool.pid)) >= wanted or tool.poll() is not None, "the busy processes to start")
    if command:
        wait_for(lambda: "running:" in (tmp_path / "busy.log").read_text(), "the command to start")
    return tool, children(tool.pid)


def test_the_commands_exit_code_comes_through_and_the_busy_processes_go() -> None:
    done = subprocess.run([*BUSY, "--", sys.executable, "-c", "import sys; sys.exit(3)"], capture_output=True,
                          text=True, timeout=TIMEOUT_S)
    assert done.returncode == 3, done.stderr
    assert "2 busy process(es)" in done.stderr and "the command exited with 3" in done.stderr, done.stderr


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT, signal.SIGKILL],
                         ids=lambda s: s.name)
def test_every_way_out_stops_the_busy_processes(tmp_path: Path, stop: signal.Signals) -> None:
    marker, ready = tmp_path / "command-got-the-signal", tmp_path / "command-ready"
    command = ("--", sys.executable, "-c", "import pathlib, signal, sys, time\n"
               "for sig in (signal.SIGTERM, signal.SIGHUP):\n"
               f"    signal.signal(sig, lambda *_: (pathlib.Path({str(marker)!r}).touch(), sys.exit(0)))\n"
               f"pathlib.Path({str(ready)!r}).touch()\n"
               "time.sleep(60)")
    tool, kids = start(tmp_path, *command)
    wait_for(ready.exists, "the command to be ready for signals")
    assert len(kids) == 3, (tmp_path / "busy.log").read_text()
    if stop == signal.SIGINT:  # Ctrl-C: the terminal sends it to the whole job, the command included
        os.killpg(tool.pid, stop)
    else:
        tool.send_signal(stop)
    code = tool.wait(TIMEOUT_S)
    for pid in kids[:2]:
        wait_for(lambda: gone(pid), f"busy process {pid} to go after {stop.name}")
    if stop in (signal.SIGTERM, signal.SIGHUP, signal.SIGKILL):  # passed on (SIGKILL: the kernel sends SIGTERM)
        wait_for(marker.exists, f"the command to get a stop signal after the tool's {stop.name}")
        assert code == (-signal.SIGKILL if stop == signal.SIGKILL else 0)  # the command's own exit code
    else:  # the command's KeyboardInterrupt: Python ends by SIGINT, which the tool gives as 128 + 2
        assert code == 128 + signal.SIGINT, (tmp_path / "busy.log").read_text()
    wait_for(lambda: gone(kids[2]), "the command to end")


def test_without_a_command_it_is_busy_until_stopped(tmp_path: Path) -> None:
    tool, kids = start(tmp_path)
    assert len(kids) == 2
    os.killpg(tool.pid, signal.SIGINT)
    assert tool.wait(TIMEOUT_S) == 128 + signal.SIGINT
    for pid in kids:
        wait_for(lambda: gone(pid), f"busy process {pid} to go")


def test_a_bad_command_line_is_one_line_and_exit_2() -> None:
    done = subprocess.run([*BUSY[:2], "--cores", "0"], capture_output=True, text=True, timeout=TIMEOUT_S)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "--cores 0" in done.stderr, done.stderr
    done = subprocess.run([*BUSY, "--", str(REPO / "no-such-command")], capture_output=True, text=True,
                          timeout=TIMEOUT_S)
    assert done.returncode == 2 and "cannot run" in done.stderr, done.stderr
