"""The hand-drawn tracks of tests/data/hand_tracks/ (features the generator does not make) load, and the folder's
README says what each one is."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from common.track import load_track

HAND_TRACKS_DIR = Path(__file__).resolve().parents[2] / "data" / "hand_tracks"
HAND_TRACKS = sorted(HAND_TRACKS_DIR.glob("*.json"))


def test_the_set_is_there() -> None:
    assert len(HAND_TRACKS) == 16


@pytest.mark.parametrize("path", HAND_TRACKS, ids=lambda p: p.stem)
def test_a_hand_track_loads_and_is_described(path: Path) -> None:
    track = load_track(path)
    assert track.route.length_m >= 4.0
    assert json.loads(path.read_text())["name"] == path.stem
    assert f"| `{path.name}` |" in (HAND_TRACKS_DIR / "README.md").read_text(), "a row of its own in the README"
