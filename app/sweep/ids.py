"""Variant ids: the SHA-256 of the resolved scenario as canonical JSON, and the code version a result came from.

The resolved scenario is derived from the parsed `Scenario` dataclass field by field (defaults filled in), not
from a list of keys kept by hand, so a key added to scenarios later is part of the id without touching this
file. Left out: what names or documents a run but does not change it (`name`, `source`, `data`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from importlib import metadata as importlib_metadata
from typing import Any

import numpy as np

from app.config.paths import ROOT
from app.config.scenario import Scenario

EXCLUDED = ("name", "description", "source", "data")
ID_LENGTH = 12


def _plain(name: str, value: Any) -> tuple[str, Any]:
    """One field in its file form: arrays as lists, angles (`*rpy` fields, radians inside) as `<name>_deg`."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return name, {k: v for k, v in (_plain(f.name, getattr(value, f.name)) for f in dataclasses.fields(value))}
    if isinstance(value, (tuple, list)):
        return name, [_plain(name, v)[1] for v in value]
    if name.endswith("rpy"):
        return f"{name}_deg", None if value is None else np.degrees(value).tolist()
    if isinstance(value, np.ndarray):
        return name, value.tolist()
    if isinstance(value, np.generic):
        return name, value.item()
    return name.rstrip("_"), value  # lambda_ is the file's `lambda`


def resolved_scenario(scenario: Scenario) -> dict[str, Any]:
    """Every field of the scenario with its default filled in; the controller settings at the top level, as
    in the file."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(scenario):
        if f.name in EXCLUDED:
            continue
        key, value = _plain(f.name, getattr(scenario, f.name))
        if f.name == "settings":
            out.update(value)
        else:
            out[key] = value
    return out


def canonical_json(data: dict[str, Any]) -> str:
    """Keys sorted, no spaces, floats as `repr` (json's own float format)."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def variant_id(scenario: Scenario) -> str:
    return hashlib.sha256(canonical_json(resolved_scenario(scenario)).encode()).hexdigest()[:ID_LENGTH]


def code_version() -> str:
    """The orbit-teleop version and a hash of the code and robot data that make a result: a worker node with
    other sources, or a result made before an edit, is not the same version (no git needed on workers)."""
    try:
        version = importlib_metadata.version("orbit-teleop")
    except importlib_metadata.PackageNotFoundError:
        version = "unknown"
    h = hashlib.sha256()
    app = ROOT / "app"
    compiled = [*app.rglob("*.cpp"), *app.rglob("*.hpp"), *app.rglob("*.h"), *(ROOT / "cmake").glob("*.cmake"),
                ROOT / "CMakeLists.txt"]  # the control step and the simulation are C++: their sources too
    files = sorted([*app.rglob("*.py"), *(ROOT / "robot_models").rglob("*.toml"), *(f for f in compiled if f.exists())])
    for path in files:
        h.update(str(path.relative_to(ROOT)).encode())
        h.update(path.read_bytes())
    return f"{version}+{h.hexdigest()[:12]}"
