"""Puts tests/ on sys.path, so every test folder imports the shared helpers as ``support.<module>``.

pytest's default import mode would add tests/ only for the folders that are packages (integration, reliability);
this file does it for all of them, without a pythonpath setting in pyproject.toml (which dev.sh would take as a
reason to reinstall the project).
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

TESTS = str(Path(__file__).resolve().parent)
if TESTS not in sys.path:
    sys.path.insert(0, TESTS)

# Started in the background by a shell without job control (`cmd &` in a script), the run inherits SIGINT ignored,
# and so would every process the tests start: the tests that stop one with SIGINT (Ctrl-C) would wait in vain.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_xdist_auto_num_workers(config) -> int:
    """``-n auto`` (pyproject.toml's addopts): one worker more than the cores. Most tests wait on services,
    sockets or start-ups rather than compute, so a third worker on two cores keeps them busy; the flights that do
    compute follow sim time and frames, so sharing the cores slows them without changing what they prove."""
    return (os.cpu_count() or 1) + 1
