"""What a run was: the software versions, the monitor's own configuration (``run.json``), and the effective settings
of every service that ``mavline up`` started (``launch.json``). The report shows both.

No Zenoh here: the effective settings are worked out the way each service works them out itself
(``common.config.load_settings`` over the same defaults file, environment and command line), without starting it.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import importlib.metadata
import platform
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from common import config

RUN_FORMAT = "mavline-run/1"
LAUNCH_FORMAT = "mavline-launch/1"

# Distribution names whose versions a report lists (the import name can differ: opencv -> cv2).
DISTRIBUTIONS = ("mavline", "eclipse-zenoh", "opencv-python-headless", "pybullet", "numpy", "filterpy", "msgpack",
                 "matplotlib", "foxglove-sdk", "mcap", "mcap-protobuf-support", "protobuf")

# service -> (settings module, settings class); each service's defaults live in default.yaml beside its settings.
SETTINGS_CLASSES = {
    "camera_sim": ("services.camera_sim.settings", "SimSettings"),
    "detector": ("services.detector.settings", "DetectorSettings"),
    "navigator": ("services.navigator.settings", "NavigatorSettings"),
    "monitor": ("services.monitor.settings", "MonitorSettings"),
}


def versions() -> dict[str, str]:
    """Python and every distribution of DISTRIBUTIONS that is installed, name -> version."""
    found = {"python": platform.python_version()}
    for name in DISTRIBUTIONS:
        try:
            found[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            found[name] = "not installed"
    return found


def plain(value: Any) -> Any:
    """A settings value as JSON-friendly data (tuples as lists, enums as their value)."""
    if isinstance(value, (tuple, list)):
        return [plain(v) for v in value]
    if hasattr(value, "value") and isinstance(getattr(value, "value"), (str, int)):
        return value.value
    return value


def settings_dict(settings: Any) -> dict[str, Any]:
    return {f.name: plain(getattr(settings, f.name)) for f in dataclasses.fields(settings)}


def run_info(vehicle_id: str, world: str, track_name: str, started_utc: str, monitor_settings: Any,
             camera: dict[str, Any] | None) -> dict[str, Any]:
    """The contents of run.json."""
    return {
        "format": RUN_FORMAT,
        "vehicle_id": vehicle_id,
        "world": world,
        "track_name": track_name,
        "started_utc": started_utc,
        "monitor_settings": settings_dict(monitor_settings),
        "camera": camera,
        "versions": versions(),
        "platform": platform.platform(),
    }


def effective_settings(service: str, argv: Sequence[str], env: Mapping[str, str]) -> dict[str, Any]:
    """The settings ``python -m services.<service> *argv`` would run with under ``env``; raises ConfigError."""
    module_name, class_name = SETTINGS_CLASSES[service]
    module = importlib.import_module(module_name)
    settings_cls = getattr(module, class_name)
    parser = argparse.ArgumentParser(add_help=False)
    config.add_common_arguments(parser)
    config.add_settings_arguments(parser, settings_cls)
    args, _ = parser.parse_known_args(list(argv))
    defaults = Path(module.__file__).resolve().parent / "default.yaml"
    settings = config.load_settings(settings_cls, service, args, env=env,
                                    defaults_file=defaults if defaults.is_file() else None)
    return settings_dict(settings)


def launch_info(command: Sequence[str], services: Mapping[str, Sequence[str]], env: Mapping[str, str],
                ) -> dict[str, Any]:
    """The contents of launch.json: the command, and per service its arguments and effective settings (or why
    they could not be worked out)."""
    entries: dict[str, Any] = {}
    for name, argv in services.items():
        service = name.partition("/")[0]  # a fleet's processes are named <service>/<vehicle id>
        entry: dict[str, Any] = {"argv": list(argv)}
        if service in SETTINGS_CLASSES:
            try:
                entry["settings"] = effective_settings(service, argv, env)
            except (config.ConfigError, ValueError) as exc:
                entry["error"] = str(exc)
        entries[name] = entry
    return {"format": LAUNCH_FORMAT, "command": list(command), "python": sys.executable, "services": entries}


def vehicle_launch(launch: Mapping[str, Any], vehicle_id: str) -> dict[str, Any]:
    """One vehicle's view of a fleet's launch.json: its own processes (``camera_sim/<id>`` ...) and the shared ones
    (the monitor) under their plain service names, as a single vehicle's launch.json has them, for its report."""
    services: dict[str, Any] = {}
    for name, entry in launch.get("services", {}).items():
        service, _, owner = name.partition("/")
        if owner in ("", vehicle_id):
            services[service] = entry
    return {**launch, "services": services, "fleet_vehicle": vehicle_id}
