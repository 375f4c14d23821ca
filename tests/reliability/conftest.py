"""Fixtures of the reliability tests (the harness itself is in reliability_harness.py)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from .reliability_harness import Flight


@pytest.fixture
def flight(tmp_path: Path) -> Iterator[Flight]:
    live = Flight(tmp_path)
    try:
        yield live
    finally:
        live.close()
