"""Zenoh's transmit threads under SCHED_BATCH (common/transmit.py): which threads, and for real, on a thread of this
process and on the threads of a detector and a navigator process answering a test session."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from common import topics
from common.enums import Command
from common.messages import CameraImage, Direction
from common.node import Node
from common.transmit import TransmitBatcher, thread_names, transmit_threads
from support.zenoh_sessions import listening, loopback_endpoint, stop_processes

REPO = Path(__file__).resolve().parents[2]
FRAME_NS = 33_333_333
BLANK = np.zeros((240, 320, 3), np.uint8)
ANSWER_TIMEOUT_S = 30.0
LINUX_ONLY = pytest.mark.skipif(not hasattr(os, "SCHED_BATCH") or not Path("/proc/self/task").is_dir(),
                                reason="SCHED_BATCH and /proc are Linux's")


def test_only_zenoh_transmit_threads_are_chosen() -> None:
    names = {10: "python", 11: "tx-0", 12: "rx-0", 13: "app-1", 14: "tx-12", 15: "net-0", 16: "tx", 17: "xtx-0"}
    assert transmit_threads(names) == [11, 14]
    assert transmit_threads({}) == []


def test_thread_names_skip_what_is_not_a_thread(tmp_path: Path) -> None:
    for tid, name in ((101, "python\n"), (102, "tx-0\n")):
        (tmp_path / str(tid)).mkdir()
        (tmp_path / str(tid) / "comm").write_text(name)
    (tmp_path / "103").mkdir()  # a thread that ended while we looked: its comm is gone
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "comm").write_text("x\n")
    assert thread_names(tmp_path) == {101: "python", 102: "tx-0"}
    assert thread_names(tmp_path / "missing") == {}


@pytest.fixture
def named_thread() -> Iterator[int]:
    """A thread of this process named like a Zenoh transmit thread (``tx-test``); yields its id."""
    release, started = threading.Event(), threading.Event()
    ids: list[int] = []

    def body() -> None:
        ids.append(threading.get_native_id())
        started.set()
        release.wait(30.0)

    thread = threading.Thread(target=body, daemon=True)
    thread.start()
    assert started.wait(5.0)
    tid = ids[0]
    (Path("/proc/self/task") / str(tid) / "comm").write_text("tx-test")  # a process may rename its own threads
    try:
        yield tid
    finally:
        release.set()
        thread.join(5.0)


@LINUX_ONLY
def test_batcher_moves_a_transmit_thread_once_and_nothing_else(named_thread: int) -> None:
    assert os.sched_getscheduler(named_thread) == os.SCHED_OTHER
    batcher = TransmitBatcher()
    assert batcher.apply() >= 1
    assert os.sched_getscheduler(named_thread) == os.SCHED_BATCH
    assert named_thread in batcher.batched
    assert os.sched_getscheduler(threading.get_native_id()) == os.SCHED_OTHER  # this thread is no transmit thread
    assert batcher.apply() == 0  # done already: not asked again


def _transmit_policies(pid: int) -> dict[int, int]:
    """``{thread id: scheduling policy}`` of process ``pid``'s Zenoh transmit threads."""
    tids = transmit_threads(thread_names(Path(f"/proc/{pid}/task")))
    return {tid: os.sched_getscheduler(tid) for tid in tids}


# What makes each service publish, and what it answers with.
PROMPTS = {
    "detector": (topics.CAMERA_IMAGE, lambda seq: CameraImage.from_array(seq, seq * FRAME_NS, BLANK, 70.0, 70.0),
                 topics.LINE),
    "navigator": (topics.DIRECTION, lambda seq: Direction(seq, seq, seq * FRAME_NS, Command.SEARCH), topics.CMD_VEL),
}


def _answers(node: Node, service: str, count: int) -> None:
    """Prompts ``service`` until ``count`` answers have come back (at first not every declaration is in place)."""
    prompt_topic, prompt, answer_topic = PROMPTS[service]
    node.subscribe(answer_topic)
    publisher = node.publisher(prompt_topic)
    deadline = time.monotonic() + ANSWER_TIMEOUT_S
    answered = 0
    for seq in itertools.count():
        assert time.monotonic() < deadline, f"{service}: {answered} of {count} answers within {ANSWER_TIMEOUT_S} s"
        publisher.put(prompt(seq))
        received = node.inbox.get(timeout_s=0.2)
        answered += received is not None and received.name == answer_topic.name
        if answered == count:
            return


@LINUX_ONLY
@pytest.mark.parametrize("service", sorted(PROMPTS))
def test_the_flight_software_sends_from_batched_threads(service: str) -> None:
    """A real detector and navigator, each joined to a test session and answering it: their Zenoh transmit threads
    are SCHED_BATCH, their main threads are not."""
    endpoint = loopback_endpoint()
    with Node(None, listening(endpoint)) as node:
        process = subprocess.Popen([sys.executable, "-m", f"services.{service}", "--connect", endpoint],
                                   cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            assert node.wait_for_service(service, 30.0), f"{service} did not come up"
            # The service moves its threads right after its first put returns, on the loop that then takes the next
            # prompt: once a second answer has come, that is done.
            _answers(node, service, 2)
            transmit = _transmit_policies(process.pid)
            assert transmit, f"{service}: no Zenoh transmit thread found"
            assert set(transmit.values()) == {os.SCHED_BATCH}
            assert os.sched_getscheduler(process.pid) == os.SCHED_OTHER  # the main thread keeps its policy
        finally:
            stop_processes([process])
