"""Scenario files: what to run, on which robot, with which gains and targets.

Degrees only here (keys ending in `_deg`). Orientation targets `base_rpy_deg = [roll, pitch, yaw]` mean
`R_target = R_start @ Rz(yaw) @ Ry(pitch) @ Rx(roll)` (Pinocchio's rpyToMatrix). Visual-servoing targets are
either `desired_camera_rpy_deg` (the board as seen from the start camera turned about its own axes x, y, z by
R = rpyToMatrix(entries)) or `desired_image_points` (normalized coordinates, one [x, y] per board corner).
The per-step parameters `xi`, `mu`, `mu_posture` are given per step of 0.01 s, whatever `dt`: the settings carry
them rescaled to `dt` (app/config/per_step.py).
"""

from __future__ import annotations

import copy
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.config.controller import (
    CONTROLLERS,
    CORES,
    DEFAULT_PLANNER,
    MODES,
    PLANNERS,
    ControllerSettings,
    PlannerSettings,
    is_orientation,
)
from app.config.errors import ConfigError
from app.config.fields import Table, check_float, check_vector, read_toml
from app.config.per_step import per_step_at_dt

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SIMULATIONS = ("kinematic", "dynamic")
FEATURE_SOURCES = ("projected", "rendered")
MARKERS = ("red", "green", "blue", "yellow")
MAX_ANGLE_DEG = 360.0  # every `*_rpy_deg` entry, as in the browser: a turn is planned in waypoints per revolution


@dataclass(frozen=True)
class Target:
    """One of: an orientation target, or a visual-servoing target (camera rotation or image points)."""

    base_rpy: np.ndarray | None = None  # rad
    desired_camera_rpy: np.ndarray | None = None  # rad
    desired_image_points: np.ndarray | None = None  # N x 2, normalized
    desired_body_turn: float | None = None  # rad: the image after the whole robot turns this much about the line
    # from its centre of mass to the board's centre (a target only a turn of the body reaches)


@dataclass(frozen=True)
class TargetChange:
    at_s: float
    target: Target


@dataclass(frozen=True)
class Board:
    distance_m: float = 1.5
    size_m: float = 0.3  # a larger board leaves a 320 x 240 image at a 25 deg pan
    marker_radius_m: float | None = None  # the rendered discs; default a tenth of the size

    @property
    def marker_radius(self) -> float:
        return 0.1 * self.size_m if self.marker_radius_m is None else self.marker_radius_m


@dataclass(frozen=True)
class Occlusion:
    """A disc hides marker `marker` (0-3: red, green, blue, yellow) from the rendered camera over a time span."""

    marker: int
    from_s: float
    to_s: float


@dataclass(frozen=True)
class Scenario:
    name: str
    robot: str
    mode: str
    controller: str
    sim: str
    duration_s: float
    settings: ControllerSettings
    target: Target
    board: Board = field(default_factory=Board)
    changes: tuple[TargetChange, ...] = ()
    image_margin_px: float = 10.0
    physics_dt: float = 1e-3  # the dynamic simulation's step (RK4), s
    features: str = "projected"  # "rendered": measured on MuJoCo's images of the board
    camera_hz: float = 15.0
    occlusions: tuple[Occlusion, ...] = ()
    planner: str = "strokes"  # PLANNERS: how a large turn is planned (orientation modes)
    mpc: PlannerSettings = field(default_factory=PlannerSettings)  # the "mpc" planner's settings ([mpc])
    source: str | None = None
    data: dict | None = None  # the validated input (after overrides): a recording keeps it to rebuild the run

    @property
    def dt(self) -> float:
        return self.settings.dt

    @property
    def core(self) -> str:
        """The hierarchy's step: "compiled" (app.control._core) or "python" (the reference)."""
        return self.settings.core

    @property
    def steps(self) -> int:
        return round(self.duration_s / self.settings.dt)


def parse_override(text: str) -> tuple[str, Any]:
    """`key=value` from the command line; the value is read as TOML (`[0, 0, 45]`, `1e-3`, `"piqp"`) or else
    taken as a bare string."""
    if "=" not in text:
        raise ConfigError(text, "expected key=value")
    key, value = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError("--set", f"{text!r}: expected key=value with a key such as duration_s or target.base_rpy_deg")
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return key, parsed


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    data = copy.deepcopy(data)
    for text in overrides:
        key, value = parse_override(text)
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(key, f"{part!r} is not a table")
        node[parts[-1]] = value
    return data


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Read, override (`--set key=value`) and validate a scenario; an error in an overridden value names
    `--set`, not the file."""
    path = Path(path)
    overrides = overrides or []
    data = apply_overrides(read_toml(path), overrides)
    try:
        return parse_scenario(data, source=str(path), default_name=path.stem)
    except ConfigError as e:
        overridden = {parse_override(o)[0] for o in overrides}
        if any(e.key == k or e.key.startswith(f"{k}.") or e.key.startswith(f"{k}[") for k in overridden):
            raise ConfigError(e.key, e.reason, "--set") from None
        raise


def parse_scenario(data: dict[str, Any], source: str | None = None, default_name: str = "scenario") -> Scenario:
    t = Table(data, source=source)
    name = t.str("name", default_name)
    t.raw("description", "")
    robot = t.str("robot", "g1")
    mode = t.str("mode", choices=MODES)
    controller = t.str("controller", "hierarchy", choices=CONTROLLERS)
    sim = t.str("sim", "kinematic", choices=SIMULATIONS)
    duration_s = t.float("duration_s", positive=True, maximum=3600.0)
    dt = t.float("dt", 0.01, positive=True, maximum=0.1)
    if round(duration_s / dt) < 1:
        raise t.error("duration_s", f"must be at least one control step (dt = {dt} s), got {duration_s}")
    defaults = ControllerSettings()
    settings = ControllerSettings(
        dt=dt,
        lambda_=t.float("lambda", defaults.lambda_, positive=True, maximum=100.0),
        k_posture=t.float("k_posture", defaults.k_posture, minimum=0.0, maximum=100.0),
        k_orientation=t.float("k_orientation", defaults.k_orientation, positive=True, maximum=100.0),
        eps=t.float("eps", defaults.eps, positive=True, maximum=1.0),
        mu=t.float("mu", defaults.mu, minimum=0.0, maximum=10.0),
        mu_posture=t.float("mu_posture", defaults.mu_posture, minimum=0.0, maximum=100.0),
        eps_primary=t.float("eps_primary", defaults.eps_primary, positive=True, maximum=1.0),
        d_s=t.float("d_s", defaults.d_s, minimum=0.0, maximum=0.5),
        d_activation=t.float("d_activation", defaults.d_activation, positive=True, maximum=1.0),
        xi=t.float("xi", defaults.xi, positive=True, maximum=1.0),
        brake_fraction=t.float("brake_fraction", defaults.brake_fraction, positive=True, maximum=1.0),
        solver=t.str("solver", defaults.solver),  # checked against the installed back-ends when the controller is built
        core=t.str("core", defaults.core, choices=CORES),  # the hierarchy's step: compiled (C++) or Python
    )
    if settings.d_activation <= settings.d_s:
        raise t.error("d_activation", f"must be larger than d_s = {settings.d_s}")
    settings = per_step_at_dt(settings)  # xi, mu, mu_posture are given per 0.01 s step (app/config/per_step.py)
    if controller == "placo" and mode == "reorient":  # the gaits are the hierarchy's
        raise t.error("controller", 'the PlaCo baseline runs mode = "base_orientation" or "visual_servoing", '
                                    'not "reorient"')
    planner, mpc = _parse_planner(t, mode, controller)
    margin = t.float("image_margin_px", Scenario.image_margin_px, minimum=0.0)
    physics_dt = t.float("physics_dt", Scenario.physics_dt, positive=True, maximum=dt)
    if abs(dt / physics_dt - round(dt / physics_dt)) > 1e-9:
        raise t.error("physics_dt", f"must divide the control period dt = {dt} s")
    features = t.str("features", Scenario.features, choices=FEATURE_SOURCES)
    camera_hz = t.float("camera_hz", Scenario.camera_hz, positive=True, maximum=1.0 / dt)

    bt = t.table("board", {})

    def board_float(key: str, default: float, **bounds) -> float:
        """`board_<key>` at the top level is the same as [board] <key>."""
        if not t.has(f"board_{key}"):
            return bt.float(key, default, **bounds)
        if bt.has(key):
            raise t.error(f"board_{key}", f"given twice: here and as [board] {key}")
        return t.float(f"board_{key}", default, **bounds)

    size_m = board_float("size_m", Board.size_m, positive=True, maximum=5.0)
    distance_m = board_float("distance_m", Board.distance_m, minimum=0.2, maximum=20.0)
    board = Board(
        distance_m=distance_m,
        size_m=size_m,
        marker_radius_m=bt.float("marker_radius_m", 0.1 * size_m, positive=True, maximum=0.25 * size_m),
    )
    bt.finish()
    occlusions = []
    for ot in t.tables("occlusions"):
        marker = ot.str("marker", choices=MARKERS)
        from_s = ot.float("from_s", minimum=0.0)
        to_s = ot.float("to_s", minimum=0.0)
        if to_s <= from_s:
            raise ot.error("to_s", f"must be after from_s = {from_s}")
        ot.finish()
        occlusions.append(Occlusion(MARKERS.index(marker), from_s, to_s))
    if occlusions and features != "rendered":
        raise t.error("occlusions", 'only the rendered camera can be occluded: set features = "rendered"')

    target = _parse_target(t.table("target"), mode)
    changes = []
    steps_taken: dict[int, int] = {}
    for i, ct in enumerate(t.tables("changes")):
        at_s = ct.float("at_s", minimum=0.0)
        if at_s >= duration_s:
            raise ct.error("at_s", f"must be before the end of the scenario ({duration_s} s)")
        step = round(at_s / dt)
        if step in steps_taken:
            raise ct.error("at_s", f"falls on the same control step as changes[{steps_taken[step]}]")
        steps_taken[step] = i
        changes.append(TargetChange(at_s=at_s, target=_parse_target(ct, mode, allow_at=True)))
    t.finish()
    changes.sort(key=lambda c: c.at_s)
    return Scenario(
        name=name,
        robot=robot,
        mode=mode,
        controller=controller,
        sim=sim,
        duration_s=duration_s,
        settings=settings,
        target=target,
        board=board,
        changes=tuple(changes),
        image_margin_px=margin,
        physics_dt=physics_dt,
        features=features,
        camera_hz=camera_hz,
        occlusions=tuple(occlusions),
        planner=planner,
        mpc=mpc,
        source=source,
        data=copy.deepcopy(data),
    )


def _parse_planner(t: Table, mode: str, controller: str) -> tuple[str, PlannerSettings]:
    """`planner` (default: DEFAULT_PLANNER for the hierarchy in the orientation modes, else "strokes", today's)
    and the `[mpc]` table, which may be given with any planner (a session can switch to it)."""
    default = DEFAULT_PLANNER if controller == "hierarchy" and is_orientation(mode) else "strokes"
    planner = t.str("planner", default, choices=PLANNERS)
    if planner == "mpc" and controller == "placo":
        raise t.error("planner", 'the PlaCo baseline has no MPC planner: planner = "strokes" or "none"')
    mpc = PlannerSettings.from_dict(t.table("mpc", {}).data, t.source)
    return planner, mpc


VS_TARGET_KEYS = ("desired_camera_rpy_deg", "desired_image_points", "desired_body_turn_deg")


def _parse_target(t: Table, mode: str, allow_at: bool = False) -> Target:
    if allow_at:
        t.raw("at_s")
    if is_orientation(mode):
        for vs_key in VS_TARGET_KEYS:
            if t.has(vs_key):
                raise t.error(vs_key, f'a visual-servoing target: mode = "{mode}" takes base_rpy_deg')
        target = Target(base_rpy=np.radians(_angles_deg(t, "base_rpy_deg")))
    else:
        given = [key for key in VS_TARGET_KEYS if t.has(key)]
        if len(given) != 1:
            raise t.error(given[-1] if given else VS_TARGET_KEYS[0], f"give exactly one of {', '.join(VS_TARGET_KEYS)}")
        if given[0] == "desired_body_turn_deg":
            turn = t.float("desired_body_turn_deg", minimum=-180.0, maximum=180.0)
            target = Target(desired_body_turn=float(np.radians(turn)))
        elif given[0] == "desired_camera_rpy_deg":
            target = Target(desired_camera_rpy=np.radians(_angles_deg(t, "desired_camera_rpy_deg")))
        else:
            raw = t.raw("desired_image_points")
            if not isinstance(raw, list) or len(raw) != 4:
                raise t.error("desired_image_points", "expected 4 points [x, y] (one per board corner)")
            pts = np.array([check_vector(f"{t.key('desired_image_points')}[{i}]", p, 2, t.source)
                            for i, p in enumerate(raw)])
            target = Target(desired_image_points=pts)
    t.finish()
    return target


def _angles_deg(t: Table, name: str) -> np.ndarray:
    """Three angles in degrees, each within +-MAX_ANGLE_DEG (a larger one would be planned as that many turns)."""
    rpy = t.vector(name, 3)
    for i, angle in enumerate(rpy):
        check_float(f"{t.key(name)}[{i}]", float(angle), -MAX_ANGLE_DEG, MAX_ANGLE_DEG, source=t.source)
    return rpy
