"""The hand-drawn tracks of tests/data/hand_tracks/ (features the generator does not make) load, and each has the
route plan its branching points need."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from common.track import load_track

HAND_TRACKS = sorted((Path(__file__).resolve().parents[2] / "data" / "hand_tracks").glob("*.json"))


def test_the_set_is_there() -> None:
    assert len(HAND_TRACKS) == 8


@pytest.mark.parametrize("path", HAND_TRACKS, ids=lambda p: p.stem)
def test_a_hand_track_loads_with_its_plan(path: Path) -> None:
    track = load_track(path)
    stored = json.loads(path.read_text())
    assert stored["name"] == path.stem
    # One entry per marking of the route's colour that meets the route (the X's marking crosses it once).
    route_rgb = next(line["rgb"] for line in stored["lines"] if line["role"] == "route")
    own_colour = [line for line in stored["lines"] if line["role"] == "marking" and line["rgb"] == route_rgb
                  and not _closed_box(line)]
    assert len(tuple(getattr(track, "route_plan", ()) or ())) == len(own_colour)


def _closed_box(line: dict) -> bool:
    """A rectangle drawn beside the route (its first point is its last): paint that never meets the route."""
    return line["points"][0] == line["points"][-1]
