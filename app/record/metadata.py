"""The metadata record of a session: enough to rebuild it (robot, scenario data, settings) and to know where it
came from (package versions, git revision)."""

from __future__ import annotations

import dataclasses
import platform
import subprocess
import time
from importlib import metadata as importlib_metadata
from pathlib import Path

from app.config.paths import ROOT

PACKAGES = ("pin", "placo", "coal", "daqp", "numpy", "viser", "mcap", "orbit-teleop")


def git_revision() -> str:
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    rev = out.stdout.strip() or "unknown"
    return rev + ("+dirty" if dirty else "")


def versions() -> dict[str, str]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


ROBOT_FILES = ("robot.toml", "capsules.toml", "gaits.toml")


def robot_files(directory: Path) -> dict[str, str]:
    """The text of the robot's configuration files (its model, capsules and gaits), as the run read them."""
    return {name: (directory / name).read_text(encoding="utf-8") for name in ROBOT_FILES
            if (directory / name).is_file()}


def _portable(directory: Path) -> str:
    """The directory relative to the project when it is one of its own (`robot_models/g1`): a recording names no
    machine's path for the project's robots; a robot of the user's own keeps its absolute path."""
    try:
        return directory.resolve().relative_to(ROOT).as_posix()
    except ValueError:
        return str(directory)


def session_metadata(kind: str, robot_config, scenario_data: dict, settings, **extra) -> dict:
    """`kind` is "scenario" (a headless run) or "session" (the server loop)."""
    return {
        "kind": kind,
        "format": 2,  # 2: a step is split over the step channels (1: all of it on /robot/state)
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "robot": robot_config.name,
        "robot_config_dir": _portable(Path(robot_config.directory)),
        "robot_files": robot_files(Path(robot_config.directory)),
        "scenario_data": scenario_data,
        "settings": {k: v for k, v in dataclasses.asdict(settings).items()},
        "core": getattr(settings, "core", "python"),  # the hierarchy's step: replay --verify re-runs with it
        "versions": versions(),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "git_revision": git_revision(),
        **extra,
    }
