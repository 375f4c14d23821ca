"""camera_sim: the simulated quadrotor and its onboard camera (see docs/camera_sim.md)."""

from __future__ import annotations

import os
import sys


def _import_pybullet_quietly() -> None:
    """Import pybullet with file descriptor 2 pointed at /dev/null.

    pybullet's C module prints "pybullet build time: ..." on stderr when it is imported; that line came before every
    camera_sim message, one-line configuration errors included. An import error itself is raised after stderr is
    back, so it is still seen.
    """
    if "pybullet" in sys.modules:
        return
    sys.stderr.flush()
    saved_fd = os.dup(2)
    try:
        devnull_fd = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull_fd, 2)
        finally:
            os.close(devnull_fd)
        try:
            import pybullet  # noqa: F401
        finally:
            os.dup2(saved_fd, 2)
    finally:
        os.close(saved_fd)


_import_pybullet_quietly()
