"""The detector's core modules import neither the wire format (msgpack, common.messages) nor Zenoh."""

from __future__ import annotations

import subprocess
import sys

import pytest

CORE = ("services.detector.detection", "services.detector.tracking", "services.detector.direction")
WIRE = ("msgpack", "zenoh", "common.messages", "common.config")


@pytest.mark.parametrize("module", CORE)
def test_core_module_is_free_of_the_wire(module: str) -> None:
    # A fresh interpreter: in this one, other tests have imported everything already.
    probe = f"import sys, {module}; print(','.join(name for name in {WIRE!r} if name in sys.modules))"
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "", f"{module} pulls in {result.stdout.strip()}"
