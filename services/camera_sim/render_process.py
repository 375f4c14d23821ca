"""The onboard camera rendered in a process of its own, so that the simulation's loop goes on while it renders.

TinyRenderer (``renderer: tiny``) holds the GIL for the whole ``getCameraImage`` call (about 15 ms at 320 x 240),
so inside one process nothing else runs meanwhile; the floor warp (the default) takes about 1.3 ms and releases the
GIL in its OpenCV calls, so there the second process saves little (see docs/camera_sim.md for the figures). A :class:`RenderProcess` is a second Python process with a pybullet DIRECT client of its
own, holding the same scene: it builds a :class:`~services.camera_sim.sim.Simulation` from the same track and
settings (the same world, the same vehicle body, the same camera and renderer) and only ever renders in it. Per
frame it is given the pose of a :class:`FrameCapture` (float64, as the simulation has it), sets the vehicle body to
that pose, renders with the same call as the simulation's own camera and leaves the BGR pixels in a buffer both
processes map. The image is the one the simulation's own camera would have rendered, bit for bit (tested, with
either renderer).

Two frames may be in flight: the buffer has two slots (frame seq % 2), and the child takes the next request from
its socket as soon as it is done with one. So when the next frame's pose is sent before the current frame is
finished, the child goes from one render to the next without waiting for the parent to be scheduled (on a busy
2-core machine that wake-up alone can take milliseconds). camera_sim's own loops no longer do that: each asks for a
frame and waits for it (:meth:`RenderProcess.render`), since lockstep publishes each frame as soon as it is rendered
and the next pose needs the answer that it then waits for (docs/camera_sim.md). The parent reads a slot before it asks for the frame that
reuses it, so a slot is never written while it is read.

Protocol: a Unix socket pair with ``multiprocessing.connection`` framing. The parent sends the track and settings
once (pickle); the child answers ``ready`` when its world is built. Then per frame the parent sends a request (seq,
position, quaternion, rotation matrix) and the child answers ``done`` and the seq once the pixels are in the shared
buffer (a memfd, so there is nothing to clean up: the memory goes with the last process that maps it). An exception
in the child is sent back as text (and printed on its stderr, which is the parent's) before it exits; a child that
died is seen as the end of the socket.

Why not ``multiprocessing.Process``: its spawn and forkserver methods also start a resource-tracker process, and
fork would copy a process whose Zenoh threads are already running. Lifetime: the child dies with its parent
(``PR_SET_PDEATHSIG`` = SIGKILL, set first thing, then a check that the parent is still the one that started it), and
leaves its loop at the end of the socket (the parent closed it or died); it ignores SIGINT, so a Ctrl-C on the
terminal's process group stops it through its parent like everything else. :meth:`RenderProcess.close` closes the
socket and waits up to ``STOP_WAIT_S`` for the child before killing it.
"""

from __future__ import annotations

import collections
import ctypes
import logging
import mmap
import os
import pickle
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Sequence
from multiprocessing.connection import Connection

import numpy as np

from common.track import Track
from services.camera_sim.settings import SimSettings
from services.camera_sim.sim import FrameCapture

log = logging.getLogger(__name__)

START_TIMEOUT_S = 60.0  # wall time for the child to import pybullet and build its world (seconds on a loaded machine)
FRAME_TIMEOUT_S = 10.0  # wall time for one frame (about 15 ms when all is well)
STOP_WAIT_S = 1.0
MAX_IN_FLIGHT = 2  # = the number of image slots
_REQUEST = struct.Struct("<q3d4d9d")  # seq, position, quaternion (x, y, z, w), rotation (row-major)
_DONE = struct.Struct("<q")
READY, DONE, ERROR = b"r", b"d", b"e"
PR_SET_PDEATHSIG = 1
PARENT_GONE = (EOFError, BrokenPipeError, ConnectionResetError)  # what the child's socket raises once the parent left


class RenderProcessError(RuntimeError):
    """The render process died, failed or did not answer in time (the message says which)."""


class RenderProcess:
    """Renders the frames of one simulation in a child process: :meth:`start` a capture, later :meth:`finish` it.

    Up to MAX_IN_FLIGHT frames may be started; they are finished in the order they were started. Use as a context
    manager or call :meth:`close`.
    """

    def __init__(self, track: Track, settings: SimSettings, start_timeout_s: float = START_TIMEOUT_S,
                 frame_timeout_s: float = FRAME_TIMEOUT_S) -> None:
        self.shape = (settings.height, settings.width, 3)
        self.start_timeout_s = start_timeout_s
        self.frame_timeout_s = frame_timeout_s
        self._in_flight: collections.deque[int] = collections.deque()
        self._ready = False
        size = MAX_IN_FLIGHT * settings.height * settings.width * 3
        parent_sock, child_sock = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        memfd = os.memfd_create("mavline-render", os.MFD_CLOEXEC)
        try:
            os.ftruncate(memfd, size)
            self._map = mmap.mmap(memfd, size)
            fds = (child_sock.fileno(), memfd)
            self.process = subprocess.Popen(
                [sys.executable, "-m", __name__, str(fds[0]), str(fds[1]), str(os.getpid())],
                pass_fds=fds, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, close_fds=True)
        finally:
            child_sock.close()
            os.close(memfd)
        self._conn = Connection(parent_sock.detach())
        self._pixels = np.ndarray((MAX_IN_FLIGHT, *self.shape), dtype=np.uint8, buffer=self._map)
        self._conn.send_bytes(pickle.dumps((track, settings)))

    def __enter__(self) -> RenderProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def pid(self) -> int:
        return self.process.pid

    def start(self, capture: FrameCapture) -> None:
        """Have the child render ``capture`` after the frames in flight; returns at once (the first call waits until
        the child is ready)."""
        if len(self._in_flight) >= MAX_IN_FLIGHT:
            raise RenderProcessError(f"frames {list(self._in_flight)} are still being rendered")
        if not self._ready:
            self._expect(READY, self.start_timeout_s, "building its world")
            self._ready = True
        request = _REQUEST.pack(capture.seq, *capture.position_m, *capture.orientation_xyzw,
                                *np.asarray(capture.rotation, dtype=float).ravel())
        try:
            self._conn.send_bytes(request)
        except OSError as exc:
            raise self._died(f"could not be sent frame {capture.seq} ({exc})") from None
        self._in_flight.append(capture.seq)

    def finish(self, capture: FrameCapture) -> np.ndarray:
        """Wait for the oldest frame in flight, which must be ``capture``; its image, (H, W, 3) uint8 BGR."""
        if not self._in_flight or self._in_flight[0] != capture.seq:
            raise RenderProcessError(f"frame {capture.seq} is not the next to finish (in flight: "
                                     f"{list(self._in_flight)})")
        body = self._expect(DONE, self.frame_timeout_s, f"rendering frame {capture.seq}")
        self._in_flight.popleft()
        (seq,) = _DONE.unpack(body)
        if seq != capture.seq:
            raise RenderProcessError(f"render process answered frame {seq} for frame {capture.seq}")
        return self._pixels[seq % MAX_IN_FLIGHT].copy()

    def render(self, capture: FrameCapture) -> np.ndarray:
        """:meth:`start` then :meth:`finish`: the image of ``capture``, waited for."""
        self.start(capture)
        return self.finish(capture)

    def close(self) -> None:
        """Stop the child (the end of the socket ends its loop; killed if it is still there after STOP_WAIT_S)."""
        if self._conn.closed:
            return
        self._conn.close()
        try:
            self.process.wait(STOP_WAIT_S)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        del self._pixels
        self._map.close()

    def _expect(self, kind: bytes, timeout_s: float, what: str) -> bytes:
        """The body of the child's next message, which must be ``kind``; RenderProcessError otherwise (``what``: what
        the child is doing meanwhile, for the message)."""
        deadline = time.monotonic() + timeout_s
        try:
            while not self._conn.poll(max(deadline - time.monotonic(), 0.0)):
                if time.monotonic() >= deadline:
                    raise RenderProcessError(f"render process (pid {self.pid}) took more than {timeout_s:g} s "
                                             f"{what}")
            message = self._conn.recv_bytes()
        except (EOFError, OSError):
            raise self._died(f"died while {what}") from None
        if message[:1] == ERROR:
            raise RenderProcessError(f"render process failed: {message[1:].decode(errors='replace')}")
        if message[:1] != kind:
            raise RenderProcessError(f"render process sent {message[:1]!r}, expected {kind!r}")
        return message[1:]

    def _died(self, what: str) -> RenderProcessError:
        try:
            code = self.process.wait(STOP_WAIT_S)
        except subprocess.TimeoutExpired:
            code = None
        how = "is still running" if code is None else (
            f"was killed by signal {-code}" if code < 0 else f"exited with code {code}")
        return RenderProcessError(f"render process (pid {self.pid}) {what}: it {how}")


# -- the child --------------------------------------------------------------------------------------------------

def _die_with_parent(parent_pid: int) -> None:
    """SIGKILL when the parent dies (also if it died before this was set: then exit at once)."""
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent_pid:
        sys.exit(0)


def serve(conn: Connection, shared: mmap.mmap) -> int:
    """The child's loop: build the world, then render every request into ``shared`` until the socket ends."""
    from services.camera_sim.sim import Simulation  # the world and its camera, exactly as the parent's

    track, settings = pickle.loads(conn.recv_bytes())
    pixels = np.ndarray((MAX_IN_FLIGHT, settings.height, settings.width, 3), dtype=np.uint8, buffer=shared)
    sim = Simulation(track, settings)
    try:
        p, body_id, camera = sim.client, sim.vehicle.body_id, sim.camera
        conn.send_bytes(READY)
        while True:
            values = _REQUEST.unpack(conn.recv_bytes())
            seq, position, orientation = values[0], values[1:4], values[4:8]
            rotation = np.array(values[8:17]).reshape(3, 3)
            p.resetBasePositionAndOrientation(body_id, position, orientation)
            np.copyto(pixels[seq % MAX_IN_FLIGHT], camera.render(np.array(position), rotation))
            conn.send_bytes(DONE + _DONE.pack(seq))
    finally:
        del pixels
        sim.close()


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m services.camera_sim.render_process SOCKET_FD MEMFD PARENT_PID``: started by RenderProcess only."""
    sock_fd, memfd, parent_pid = (int(a) for a in (sys.argv[1:] if argv is None else argv))
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    conn = Connection(sock_fd)
    shared = mmap.mmap(memfd, 0)
    os.close(memfd)
    try:
        return serve(conn, shared)
    except PARENT_GONE:  # it closed the socket (it is stopping, maybe before this process was even ready) or died
        return 0
    except Exception as exc:
        try:
            conn.send_bytes(ERROR + f"{type(exc).__name__}: {exc}".encode())
        except OSError:
            pass
        raise
    finally:
        shared.close()


if __name__ == "__main__":
    sys.exit(main())
