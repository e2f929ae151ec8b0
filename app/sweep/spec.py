"""Sweep files and their variants: a base scenario, fixed overrides, a product of varied keys and targets.

Each variant is the base scenario with `--set` overrides, built from the same `key=value` strings that
`orbit-teleop run ... --set` reads, so the command printed for a variant reproduces it exactly.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from app.config.controller import is_orientation
from app.config.errors import ConfigError
from app.config.fields import Table, read_toml
from app.config.scenario import Scenario, apply_overrides, parse_override, parse_scenario
from app.sweep.ids import variant_id

TARGET_KEY = "target.base_rpy_deg"
SAMPLERS = ("so3", "axis_grid")
MAX_VARIANTS = 1_000_000


@dataclass(frozen=True)
class Factor:
    """One varied key: its values and where each came from (`vary.d_s[1]`, `targets[7]`)."""

    key: str
    values: tuple[Any, ...]
    labels: tuple[str, ...]


@dataclass(frozen=True)
class Variant:
    id: str
    overrides: tuple[str, ...]  # `key=value`, as for `orbit-teleop run --set`
    vary: dict[str, Any]
    scenario: Scenario
    labels: dict[str, str]  # overridden key -> where the sweep file set it, for errors


@dataclass(frozen=True)
class Sweep:
    path: Path
    text: str
    base: Path
    vary_keys: tuple[str, ...]
    has_targets: bool
    variants: tuple[Variant, ...]


def toml_literal(value: Any) -> str:
    """A value as `--set` reads it back: floats as `repr` (exact), strings quoted, arrays and inline tables."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{value!r} is not a finite number")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_literal(v)}" for k, v in value.items()) + "}"
    raise ValueError(f"cannot write {value!r} as a TOML value")


def override(key: str, value: Any, label: str, source: str) -> str:
    """`key=value`, checked to read back as the same value."""
    try:
        text = f"{key}={toml_literal(value)}"
    except ValueError as e:
        raise ConfigError(label, str(e), source) from None
    if parse_override(text) != (key, value):
        raise ConfigError(label, f"{value!r} does not read back the same as a --set value", source)
    return text


def flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables as dotted keys (`[vary.board] size_m` is `board.size_m`)."""
    out = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, f"{dotted}."))
        else:
            out[dotted] = value
    return out


def so3_targets(count: int, seed: int) -> list[list[float]]:
    """Uniform random rotations (normalized 4D Gaussian quaternions) as [roll, pitch, yaw] deg, each in
    [-180, 180]."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        x, y, z, w = rng.standard_normal(4)
        R = pin.Quaternion(w, x, y, z).normalized().matrix()
        out.append([float(a) for a in np.degrees(pin.rpy.matrixToRpy(R))])
    return out


def fibonacci_axes(n: int) -> np.ndarray:
    """`n` near-uniform unit vectors on the sphere (a Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5.0**0.5) * i
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def axis_grid_targets(axes: int, angles_deg: list[float]) -> list[list[float]]:
    """Rotations by each angle about each axis of a Fibonacci sphere, as [roll, pitch, yaw] deg (an attitude:
    270 deg about an axis is the attitude of 90 deg about the opposite one)."""
    out = []
    for axis in fibonacci_axes(axes):
        for angle in angles_deg:
            R = pin.exp3(axis * np.radians(angle))
            out.append([float(a) for a in np.degrees(pin.rpy.matrixToRpy(R))])
    return out


def target_rotation(rpy_deg) -> np.ndarray:
    """R_start^T R_target of a `base_rpy_deg` target (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    return pin.rpy.rpyToMatrix(*np.radians(np.asarray(rpy_deg, dtype=float)))


def parse_targets(t: Table) -> list[list[float]]:
    sampler = t.str("sampler", choices=SAMPLERS)
    if sampler == "so3":
        count = t.int("count", minimum=1)
        if count > MAX_VARIANTS:
            raise t.error("count", f"at most {MAX_VARIANTS}, got {count}")
        seed = t.int("seed", 0, minimum=0)
        targets = so3_targets(count, seed)
    else:
        axes = t.int("axes", minimum=1)
        if axes > MAX_VARIANTS:
            raise t.error("axes", f"at most {MAX_VARIANTS}, got {axes}")
        angles = t.vector("angles_deg")
        if len(angles) == 0:
            raise t.error("angles_deg", "empty: the product of the sweep would be empty")
        for i, a in enumerate(angles):
            if not -360.0 <= a <= 360.0:
                raise ConfigError(f"{t.key('angles_deg')}[{i}]", f"must be within +-360 deg, got {a}", t.source)
        targets = axis_grid_targets(axes, [float(a) for a in angles])
    t.finish()
    return targets


def parse_factors(t: Table, source: str) -> tuple[list[tuple[str, Any]], list[Factor]]:
    """`[set]` as fixed overrides and `[vary]` as factors, each with the label its errors carry."""
    fixed = list(flatten(t.table("set", {}).data).items())
    vary_table = t.table("vary", {})
    factors = []
    for key, values in flatten(vary_table.data).items():
        if not isinstance(values, list):
            raise ConfigError(f"vary.{key}", f"expected a list of values, got {values!r}", source)
        if not values:
            raise ConfigError(f"vary.{key}", "empty list: the product of the sweep would be empty", source)
        factors.append(Factor(key, tuple(values), tuple(f"vary.{key}[{i}]" for i in range(len(values)))))
    return fixed, factors


def _relabel(e: ConfigError, labels: dict[str, str], source: str) -> ConfigError:
    """An error in an overridden value named after where the sweep file set it."""
    for key, label in labels.items():
        if e.key == key or e.key.startswith((f"{key}.", f"{key}[")):
            if e.reason.startswith("unknown key"):
                label = label.split("[")[0] if label.startswith("vary.") else label
                return ConfigError(label, f"{e.key}: unknown scenario key", source)
            detail = "" if e.key == key else f" ({e.key})"
            return ConfigError(label, f"{e.reason}{detail}", source)
    return e


def load_sweep(path: str | Path) -> Sweep:
    """Read a sweep file and build and validate every variant before anything runs."""
    path = Path(path)
    source = str(path)
    data = read_toml(path)
    t = Table(data, source=source)
    t.raw("description", "")
    base = (path.parent / t.str("scenario")).resolve()
    if not base.is_file():
        raise ConfigError("scenario", f"{base} not found (relative to the sweep file)", source)
    fixed, factors = parse_factors(t, source)
    targets = parse_targets(t.table("targets")) if t.has("targets") else None
    t.finish()
    keys = [k for k, _ in fixed] + [f.key for f in factors]
    if targets is not None:
        if TARGET_KEY in keys:
            raise ConfigError("targets", f"{TARGET_KEY} is also set in [set] or [vary]: give one of them", source)
        factors.append(Factor(TARGET_KEY, tuple(targets), tuple(f"targets[{i}]" for i in range(len(targets)))))
    duplicates = {k for k in keys if keys.count(k) > 1}
    if duplicates:
        raise ConfigError(f"vary.{sorted(duplicates)[0]}", "given both in [set] and in [vary]", source)
    count = math.prod(len(f.values) for f in factors)
    if count > MAX_VARIANTS:
        raise ConfigError("vary", f"{count} variants: more than {MAX_VARIANTS}", source)

    base_data = read_toml(base)
    fixed_overrides = [override(k, v, f"set.{k}", source) for k, v in fixed]
    variants: list[Variant] = []
    seen: dict[str, tuple[int, ...]] = {}
    for combo in itertools.product(*(range(len(f.values)) for f in factors)):
        labels = {k: f"set.{k}" for k, _ in fixed}
        overrides = list(fixed_overrides)
        vary = {}
        for f, i in zip(factors, combo, strict=True):
            labels[f.key] = f.labels[i]
            overrides.append(override(f.key, f.values[i], f.labels[i], source))
            if f.key != TARGET_KEY or targets is None:
                vary[f.key] = f.values[i]
        try:
            scenario_data = apply_overrides(base_data, overrides)
            if targets is not None and not is_orientation(str(scenario_data.get("mode"))):
                raise ConfigError("targets", f"generated targets are orientation targets (target.base_rpy_deg): the "
                                             f"base scenario's mode must be base_orientation or reorient, got "
                                             f"{scenario_data.get('mode')!r}", source)
            scenario = parse_scenario(scenario_data, source=str(base), default_name=base.stem)
        except ConfigError as e:
            raise _relabel(e, labels, source) from None
        vid = variant_id(scenario)
        if vid in seen:
            first = seen[vid]
            i = next(k for k, (a, b) in enumerate(zip(first, combo, strict=True)) if a != b)
            raise ConfigError(factors[i].labels[combo[i]], f"gives the same scenario (id {vid}) as "
                                                           f"{factors[i].labels[first[i]]}", source)
        seen[vid] = combo
        variants.append(Variant(vid, tuple(overrides), vary, scenario, labels))
    vary_keys = tuple(f.key for f in factors if f.key != TARGET_KEY or targets is None)
    return Sweep(path, path.read_text(encoding="utf-8"), base, vary_keys, targets is not None, tuple(variants))


def check_setups(sweep: Sweep) -> None:
    """Build the runner (robot, controller, board, targets in the image) once per distinct setup: what the
    scenario file alone cannot check. A failure names the variant's overrides."""
    from app.model.robot_model import RobotModel
    from app.runner.run import ScenarioRunner

    robots: dict[str, RobotModel] = {}
    checked = set()
    for v in sweep.variants:
        sc = v.scenario
        setup = (sc.robot, sc.controller, sc.sim, sc.mode, sc.settings.solver, sc.features,
                 None if is_orientation(sc.mode) else v.id)
        if setup in checked:
            continue
        checked.add(setup)
        try:
            if sc.robot not in robots:
                robots[sc.robot] = RobotModel.load(sc.robot)
            ScenarioRunner(sc, robots[sc.robot])
        except ConfigError as e:
            e = _relabel(e, v.labels, str(sweep.path))
            raise ConfigError(e.key, f"{e.reason} (variant {v.id})", e.source) from None
