"""The Docker image installs the project as a regular (not editable) package: does that package carry everything?

Development uses an editable install, which reads every file straight from the work tree; the image gets a wheel
built from what the Dockerfile copies. A data file the services read (a world, a default.yaml) that the wheel
leaves out would work here and fail only in the container. So: build the wheel from exactly the files the
Dockerfile's build stage copies, and compare it with the repository.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

from deploytools import REPO

BUILD_TIMEOUT_S = 180.0


def build_stage_copies(dockerfile: Path = REPO / "Dockerfile") -> list[str]:
    """The sources of the COPY instructions of the first stage (the one that runs ``pip install``)."""
    sources: list[str] = []
    stage = 0
    for line in dockerfile.read_text().splitlines():
        if line.startswith("FROM "):
            stage += 1
        elif line.startswith("COPY ") and stage == 1 and "--from" not in line:
            sources += line.split()[1:-1]
    return sources


def tracked_files(*folders: str) -> list[str]:
    listed = subprocess.run(["git", "ls-files", *folders], cwd=REPO, capture_output=True, text=True, check=True)
    return [name for name in listed.stdout.splitlines() if (REPO / name).is_file()]


def test_the_wheel_built_from_the_docker_context_carries_every_file_the_services_read(tmp_path: Path) -> None:
    context = tmp_path / "context"
    context.mkdir()
    copied = build_stage_copies()
    assert {"pyproject.toml", "README.md", "common", "services"} <= set(copied)
    for source in copied:
        if (REPO / source).is_dir():
            shutil.copytree(REPO / source, context / source, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(REPO / source, context / source)
    result = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "--wheel-dir",
                             str(tmp_path / "wheel"), str(context)], capture_output=True, text=True,
                            timeout=BUILD_TIMEOUT_S)
    assert result.returncode == 0, result.stderr[-3000:]
    wheel = next((tmp_path / "wheel").glob("mavline-*.whl"))
    with zipfile.ZipFile(wheel) as archive:
        in_wheel = set(archive.namelist())
        entry_points = next(archive.read(name).decode() for name in in_wheel if name.endswith("entry_points.txt"))
    missing = [name for name in tracked_files("common", "services") if name not in in_wheel]
    assert not missing, f"in the repository but not in the image's package: {missing}"
    assert "mavline = services.cli:main" in entry_points  # the healthchecks call `mavline health`
