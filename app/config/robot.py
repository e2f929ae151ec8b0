"""Per-robot configuration: `robot_models/<name>/robot.toml` and its `capsules.toml`.

The URDF is named relative to a Python distribution's data (example-robot-data) and found at run time, never by
an absolute path. Degrees appear only in these files (keys ending in `_deg`); everything is converted to SI here.
"""

from __future__ import annotations

import functools
import importlib.metadata
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from app.config.errors import ConfigError
from app.config.fields import Table, check_float, read_toml
from app.config.paths import ROBOT_MODELS_DIR


@dataclass(frozen=True)
class UrdfSource:
    """Where a URDF lives inside an installed distribution's files."""

    distribution: str
    path: str  # relative to the distribution's share directory (`<site-packages>/cmeel.prefix/share`)
    share_dir: str = "cmeel.prefix/share"

    def package_dir(self) -> Path:
        """The directory that `package://` mesh URIs resolve against."""
        try:
            dist = importlib.metadata.distribution(self.distribution)
        except importlib.metadata.PackageNotFoundError:
            message = f"Python distribution {self.distribution!r} is not installed"
            raise ConfigError("urdf.distribution", message) from None
        return Path(str(dist.locate_file(self.share_dir)))

    def urdf_path(self) -> Path:
        path = self.package_dir() / self.path
        if not path.is_file():
            raise ConfigError("urdf.path", f"{self.path!r} not found in {self.distribution}")
        return path


@dataclass(frozen=True)
class CameraConfig:
    """Head camera: an optical frame (z forward, x right, y down) fixed to `parent_frame`, and pinhole intrinsics.

    Square pixels; the focal length follows from the vertical field of view, so every user of the camera (the
    projection, the image, the UI frustum, the renderer) shares one set of intrinsics.
    """

    parent_frame: str
    translation: np.ndarray  # in the parent frame, m
    rotation: np.ndarray  # 3x3, optical axes expressed in the parent frame
    width_px: int = 320
    height_px: int = 240
    vertical_fov: float = math.radians(58.0)

    @property
    def fy(self) -> float:
        return 0.5 * self.height_px / math.tan(0.5 * self.vertical_fov)

    @property
    def fx(self) -> float:
        return self.fy

    @property
    def cx(self) -> float:
        return 0.5 * self.width_px

    @property
    def cy(self) -> float:
        return 0.5 * self.height_px

    def to_pixels(self, s: np.ndarray) -> np.ndarray:
        """Normalized coordinates (N x 2) -> pixels (N x 2)."""
        s = np.asarray(s, dtype=float).reshape(-1, 2)
        return np.column_stack([self.fx * s[:, 0] + self.cx, self.fy * s[:, 1] + self.cy])

    def from_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Pixels (u right, v down) to normalized coordinates (N x 2)."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        return np.column_stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy])

    @functools.cached_property
    def _focal(self) -> np.ndarray:
        return np.array([self.fx, self.fy])

    @functools.cached_property
    def _centre(self) -> np.ndarray:
        return np.array([self.cx, self.cy])

    @functools.cached_property
    def _size(self) -> np.ndarray:
        return np.array([float(self.width_px), float(self.height_px)])

    def in_image(self, s: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """Per point: inside the image, at least `margin_px` from its border (the pixels as `to_pixels` gives
        them, in a third of its operations: the camera measures at every servoing step)."""
        uv = np.asarray(s, dtype=float).reshape(-1, 2) * self._focal + self._centre
        return ((uv >= margin_px) & (uv <= self._size - margin_px)).all(axis=1)


@dataclass(frozen=True)
class CapsuleSpec:
    """A capsule fixed to a frame: segment `p1`-`p2` in that frame, swept by a sphere of `radius`."""

    name: str
    frame: str
    p1: np.ndarray
    p2: np.ndarray
    radius: float


@dataclass(frozen=True)
class DynamicsConfig:
    """How the robot is simulated dynamically (MuJoCo) and how its joints track the controller's command.

    `armature`: rotor inertia reflected through the gearbox, kg m^2, per joint name (others: `default_armature`).
    Each joint servo's gains come from the joint-space mass matrix (`app.sim.servo`): kp = m_i w^2,
    kd = 2 zeta m_i w with w = 2 pi `servo_hz`, m_i the inertia the joint's torque meets at `q_d`.
    """

    default_armature: float = 0.01
    armature: dict[str, float] = field(default_factory=dict)
    servo_hz: float = 30.0
    damping_ratio: float = 1.0
    feedforward: bool = True  # inverse-dynamics feed-forward on the reference trajectory


@dataclass(frozen=True)
class RobotConfig:
    name: str
    directory: Path
    urdf: UrdfSource
    camera: CameraConfig
    q_d: dict[str, float]  # nominal posture, rad, by joint name; joints not named are at 0
    v_max: float  # rad/s, caps the URDF's velocity limits
    a_max: float  # rad/s^2
    position_margin: float  # rad kept from each joint's URDF range
    base_v_max: float  # rad/s and m/s bound on the floating base's velocity
    locked_joints: tuple[str, ...] = ()
    capsules: tuple[CapsuleSpec, ...] = ()
    pairs: tuple[tuple[str, str], ...] = ()
    adjacent_pairs: tuple[tuple[str, str], ...] = field(default=())  # pairs that touch by construction
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    gait_joints: tuple[str, ...] = ()  # the joints `orbit-teleop gaits` may move
    gait_periods: tuple[float, ...] = (1.26,)  # s, the periods the gait search tries (the fastest gait is kept)

    def capsule_names(self) -> list[str]:
        return [c.name for c in self.capsules]


def available_robots(models_dir: Path = ROBOT_MODELS_DIR) -> list[str]:
    return sorted(p.parent.name for p in models_dir.glob("*/robot.toml"))


def load_robot_config(name_or_dir: str | Path, models_dir: Path = ROBOT_MODELS_DIR) -> RobotConfig:
    """Load `robot.toml` (and `capsules.toml` beside it, if present) for a robot name or a directory."""
    directory = Path(name_or_dir)
    if not (directory / "robot.toml").is_file():
        directory = models_dir / str(name_or_dir)
    if not (directory / "robot.toml").is_file():
        known = ", ".join(available_robots(models_dir)) or "none"
        raise ConfigError("robot", f"unknown robot {str(name_or_dir)!r} (known: {known})")
    source = str(directory / "robot.toml")
    t = Table(read_toml(directory / "robot.toml"), source=source)
    name = t.str("name")

    u = t.table("urdf")
    urdf = UrdfSource(distribution=u.str("distribution", "example-robot-data"), path=u.str("path"))
    u.finish()

    c = t.table("camera")
    camera = CameraConfig(
        parent_frame=c.str("parent_frame"),
        translation=c.vector("translation_m", 3, [0.0, 0.0, 0.0]),
        rotation=pin.rpy.rpyToMatrix(*np.radians(c.vector("rpy_deg", 3, [0.0, 0.0, 0.0]))),
        width_px=c.int("width_px", 320, minimum=16),
        height_px=c.int("height_px", 240, minimum=16),
        vertical_fov=math.radians(c.float("vertical_fov_deg", 58.0, minimum=1.0, maximum=170.0)),
    )
    c.finish()

    p = t.table("posture", {})
    q_d_deg = p.raw("q_d_deg", {})
    if not isinstance(q_d_deg, dict):
        raise p.error("q_d_deg", "expected a table of joint = degrees")
    q_d = {joint: math.radians(check_float(f"{p.key('q_d_deg')}.{joint}", value, source=source))
           for joint, value in q_d_deg.items()}
    p.finish()

    lim = t.table("limits", {})
    v_max = lim.float("v_max", 2.0, positive=True)
    a_max = lim.float("a_max", 10.0, positive=True)
    margin = math.radians(lim.float("position_margin_deg", 1.0, minimum=0.0, maximum=30.0))
    base_v_max = lim.float("base_v_max", 5.0, positive=True)
    lim.finish()

    dyn = t.table("dynamics", {})
    defaults = DynamicsConfig()
    default_armature = dyn.float("armature_kgm2", defaults.default_armature, minimum=0.0, maximum=10.0)
    per_joint = dyn.raw("armature_kgm2_by_joint", {})
    if not isinstance(per_joint, dict):
        raise dyn.error("armature_kgm2_by_joint", "expected a table of joint = kg m^2")
    armature = {joint: check_float(f"{dyn.key('armature_kgm2_by_joint')}.{joint}", value, minimum=0.0, maximum=10.0,
                                   source=source) for joint, value in per_joint.items()}
    dynamics = DynamicsConfig(
        default_armature=default_armature,
        armature=armature,
        servo_hz=dyn.float("servo_hz", defaults.servo_hz, positive=True, maximum=200.0),
        damping_ratio=dyn.float("damping_ratio", defaults.damping_ratio, positive=True, maximum=5.0),
        feedforward=dyn.bool("feedforward", defaults.feedforward),
    )
    dyn.finish()

    gt = t.table("gaits", {})
    gait_joints = gt.raw("joints", [])
    if not isinstance(gait_joints, list) or not all(isinstance(j, str) for j in gait_joints):
        raise gt.error("joints", "expected an array of joint names")
    periods = gt.raw("periods_s", [1.26])
    if not isinstance(periods, list) or not periods:
        raise gt.error("periods_s", "expected a non-empty array of periods (s)")
    gait_periods = tuple(check_float(f"{gt.key('periods_s')}[{i}]", p, positive=True, maximum=10.0, source=source)
                         for i, p in enumerate(periods))
    gt.finish()

    locked = t.raw("locked_joints", [])
    if not isinstance(locked, list) or not all(isinstance(j, str) for j in locked):
        raise t.error("locked_joints", "expected an array of joint names")
    t.finish()

    capsules, pairs, adjacent = (), (), ()
    if (directory / "capsules.toml").is_file():
        capsules, pairs, adjacent = _load_capsules(directory / "capsules.toml")
    return RobotConfig(
        name=name,
        directory=directory,
        urdf=urdf,
        camera=camera,
        q_d=q_d,
        v_max=v_max,
        a_max=a_max,
        position_margin=margin,
        base_v_max=base_v_max,
        locked_joints=tuple(locked),
        capsules=capsules,
        pairs=pairs,
        adjacent_pairs=adjacent,
        dynamics=dynamics,
        gait_joints=tuple(gait_joints),
        gait_periods=gait_periods,
    )


def _load_capsules(path: Path):
    source = str(path)
    t = Table(read_toml(path), source=source)
    t.raw("generated_by", "")
    t.raw("report", {})
    capsules = []
    for ct in t.tables("capsule"):
        capsules.append(
            CapsuleSpec(
                name=ct.str("name"),
                frame=ct.str("frame"),
                p1=ct.vector("p1", 3),
                p2=ct.vector("p2", 3),
                radius=ct.float("radius", positive=True),
            )
        )
        ct.raw("mesh_coverage", None)
        ct.finish()
    names = {c.name for c in capsules}
    if len(names) != len(capsules):
        raise ConfigError("capsule", "capsule names must be unique", source)

    def pair_list(key: str) -> tuple[tuple[str, str], ...]:
        out = []
        for i, pair in enumerate(t.raw(key, [])):
            if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(x, str) for x in pair)):
                raise ConfigError(f"{key}[{i}]", "expected a pair of capsule names", source)
            for x in pair:
                if x not in names:
                    raise ConfigError(f"{key}[{i}]", f"unknown capsule {x!r}", source)
            out.append((pair[0], pair[1]))
        return tuple(out)

    pairs = pair_list("pairs")
    adjacent = pair_list("adjacent_pairs")
    t.finish()
    return tuple(capsules), pairs, adjacent
