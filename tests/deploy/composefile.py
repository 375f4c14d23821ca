"""compose.yaml read the way Docker Compose reads it, for tests on a machine without a Docker engine.

Compose interpolates ``${VAR}``-style references in values (not keys) from the environment and the project's
``.env`` file; this module does the same for the forms compose.yaml uses (``${VAR}``, ``${VAR:-default}``,
``${VAR-default}``, ``$$`` for a literal dollar), then hands each service's command and environment to the tests.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from deploytools import REPO

COMPOSE_FILE = REPO / "compose.yaml"
ENV_EXAMPLE_FILE = REPO / ".env.example"
MAVLINE_SERVICES = ("camera_sim", "detector", "navigator", "monitor")

# $$ (an escaped dollar), ${NAME}, ${NAME:-default} (default when unset or empty), ${NAME-default} (when unset).
_REFERENCE = re.compile(r"\$\$|\$\{(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?:(?P<op>:-|-)(?P<default>[^}]*))?\}")
_BARE_REFERENCE = re.compile(r"\$[A-Za-z_]")  # $NAME without braces: compose reads it; compose.yaml does not use it


class ComposeError(Exception):
    """compose.yaml uses something this reader does not model."""


def interpolate_text(text: str, env: Mapping[str, str]) -> str:
    if _BARE_REFERENCE.search(text.replace("$$", "")):
        raise ComposeError(f"{text!r}: write variables as ${{NAME}} in compose.yaml")

    def replace(match: re.Match[str]) -> str:
        if match.group(0) == "$$":
            return "$"
        name, op, default = match.group("name"), match.group("op"), match.group("default") or ""
        if op == ":-":
            return env.get(name) or default
        if op == "-":
            return env.get(name, default)
        return env.get(name, "")

    return _REFERENCE.sub(replace, text)


def interpolate(value: Any, env: Mapping[str, str]) -> Any:
    """``value`` (a loaded YAML tree) with every string interpolated; keys stay as written."""
    if isinstance(value, str):
        return interpolate_text(value, env)
    if isinstance(value, list):
        return [interpolate(item, env) for item in value]
    if isinstance(value, dict):
        return {key: interpolate(item, env) for key, item in value.items()}
    return value


def variables(text: str) -> dict[str, str]:
    """Every variable compose.yaml refers to, with the default it writes for it ("" when none)."""
    found: dict[str, str] = {}
    for match in _REFERENCE.finditer(text):
        if match.group("name"):
            default = match.group("default") or ""
            if found.get(match.group("name"), default) != default:
                raise ComposeError(f"{match.group('name')} has two different defaults in compose.yaml")
            found[match.group("name")] = default
    return found


def read_env_file(path: Path) -> dict[str, str]:
    """A compose ``.env`` file: KEY=VALUE lines, ``#`` comment lines, blank lines."""
    values: dict[str, str] = {}
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        key, sep, value = stripped.partition("=")
        if not sep or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", key):
            raise ComposeError(f"{path}:{number}: expected KEY=VALUE")
        values[key] = value
    return values


def load(env: Mapping[str, str] | None = None, path: Path = COMPOSE_FILE) -> dict[str, Any]:
    """compose.yaml as compose would run it with ``env`` as the environment (defaults when None)."""
    return interpolate(yaml.safe_load(path.read_text()), env or {})


def service_environment(compose: Mapping[str, Any], service: str) -> dict[str, str]:
    """A service's environment as strings (compose allows a mapping or a list of KEY=VALUE)."""
    raw = compose["services"][service].get("environment") or {}
    if isinstance(raw, list):
        raw = dict(item.split("=", 1) for item in raw)
    return {key: "" if value is None else str(value).lower() if isinstance(value, bool) else str(value)
            for key, value in raw.items()}


def working_dir(dockerfile: Path = REPO / "Dockerfile") -> str:
    """The image's last WORKDIR: where the services run, and what relative paths in compose.yaml are relative to."""
    workdirs = [line.split(None, 1)[1].strip() for line in dockerfile.read_text().splitlines()
                if line.startswith("WORKDIR ")]
    if not workdirs:
        raise ComposeError("Dockerfile has no WORKDIR")
    return workdirs[-1]


def bind_mounts(compose: Mapping[str, Any], service: str) -> list[tuple[str, str, bool]]:
    """(host source, container target, read-only) of each bind mount of a service, short or long syntax."""
    mounts = []
    for volume in compose["services"][service].get("volumes") or []:
        if isinstance(volume, str):
            parts = volume.split(":")
            if len(parts) < 2 or not parts[0].startswith((".", "/")):
                raise ComposeError(f"{service}: {volume!r} is not a bind mount")
            mounts.append((parts[0], parts[1], len(parts) > 2 and "ro" in parts[2].split(",")))
        else:
            if volume.get("type") != "bind":
                raise ComposeError(f"{service}: only bind mounts are modelled, not {volume.get('type')}")
            mounts.append((volume["source"], volume["target"], bool(volume.get("read_only"))))
    return mounts
