"""The enumerations that messages carry: the flight phase, the detector's command, the requests to the simulator.

They belong to the message schema (``common/messages.py`` re-exports them, and their values are wire values: never
give an old value a new meaning), but live apart from it with no msgpack or Zenoh import, so that a pure core, such
as the detector's ``direction.py``, can use them without the wire format.
"""

from __future__ import annotations

import enum


class Phase(enum.StrEnum):
    """Flight phase reported by the simulator."""

    TAKEOFF = "takeoff"  # climbing to the target altitude
    FOLLOW = "follow"  # at altitude, tracking cmd_vel
    HOVER = "hover"  # holding position (failsafe, or waiting to land)
    LANDING = "landing"  # descending
    LANDED = "landed"  # on the floor, rotors idle: the flight is over
    CRASHED = "crashed"  # hit an obstacle or the floor hard: the flight is over


class Command(enum.StrEnum):
    """What the detector tells the navigator to do (the paper's four directions plus the end of the line)."""

    FORWARD = "forward"  # line centred: fly forward
    LEFT = "left"  # line left of centre: yaw left
    RIGHT = "right"  # line right of centre: yaw right
    SEARCH = "search"  # line lost: hover and look for it
    END = "end"  # line runs out ahead: end of the route


class Request(enum.StrEnum):
    """Requests to the simulator's flight manager."""

    LAND = "land"
