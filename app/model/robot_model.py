"""A robot as the controller sees it: the Pinocchio model with its camera frame, limits and nominal posture."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from app.config.errors import ConfigError
from app.config.robot import RobotConfig, load_robot_config

CAMERA_FRAME = "camera_optical"


@dataclass(frozen=True)
class JointLimits:
    """Per actuated joint (length n = nv - 6), SI units.

    `q_lower`/`q_upper` already include the configured margin; `v_max` is the URDF limit capped by the config.
    """

    q_lower: np.ndarray
    q_upper: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    base_v_max: float


class RobotModel:
    """Loads the URDF with a free flyer, adds the optical camera frame, and derives limits and `q_d`.

    Every non-base joint must be a 1-dof joint: then joint i has index 7 + i in `q` and 6 + i in `v`.
    """

    def __init__(self, config: RobotConfig):
        self.config = config
        urdf = config.urdf.urdf_path()
        self.package_dir = config.urdf.package_dir()
        full = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
        if config.locked_joints:
            missing = [j for j in config.locked_joints if not full.existJointName(j)]
            if missing:
                raise ConfigError("locked_joints", f"no joint named {missing[0]!r} in the URDF", str(config.directory))
            ids = [full.getJointId(j) for j in config.locked_joints]
            full = pin.buildReducedModel(full, ids, pin.neutral(full))
        self.model: pin.Model = full
        self.urdf_path = urdf
        for j in range(2, self.model.njoints):
            if self.model.nqs[j] != 1 or self.model.nvs[j] != 1:
                raise ConfigError("urdf", f"joint {self.model.names[j]!r} is not a 1-dof joint")
        self.nq, self.nv = self.model.nq, self.model.nv
        self.n = self.nv - 6
        self.joint_names: list[str] = [self.model.names[j] for j in range(2, self.model.njoints)]
        self.camera = config.camera
        self.camera_frame_id = self._add_camera_frame()
        self.data = self.model.createData()
        self.limits = self._limits()
        self.q_d = self._nominal_posture()

    @classmethod
    def load(cls, name: str) -> RobotModel:
        return cls(load_robot_config(name))

    def _add_camera_frame(self) -> int:
        cam = self.config.camera
        if not self.model.existFrame(cam.parent_frame):
            raise ConfigError("camera.parent_frame", f"no frame named {cam.parent_frame!r} in the URDF")
        parent = self.model.frames[self.model.getFrameId(cam.parent_frame)]
        placement = parent.placement * pin.SE3(cam.rotation, cam.translation)
        frame = pin.Frame(CAMERA_FRAME, parent.parentJoint, placement, pin.FrameType.OP_FRAME)
        return self.model.addFrame(frame)

    def _limits(self) -> JointLimits:
        m, cfg = self.model, self.config
        lo, hi = m.lowerPositionLimit[7:].copy(), m.upperPositionLimit[7:].copy()
        lo += cfg.position_margin
        hi -= cfg.position_margin
        if np.any(lo >= hi):
            bad = self.joint_names[int(np.argmax(lo >= hi))]
            raise ConfigError("limits.position_margin_deg", f"leaves no range for joint {bad!r}")
        urdf_v = m.velocityLimit[6:].copy()
        urdf_v[urdf_v <= 0.0] = np.inf  # some URDFs write 0 for "unknown"
        return JointLimits(
            q_lower=lo,
            q_upper=hi,
            v_max=np.minimum(urdf_v, cfg.v_max),
            a_max=np.full(self.n, cfg.a_max),
            base_v_max=cfg.base_v_max,
        )

    def _nominal_posture(self) -> np.ndarray:
        q = pin.neutral(self.model)
        for name, value in self.config.q_d.items():
            if name not in self.joint_names:
                raise ConfigError(f"posture.q_d_deg.{name}", "no such joint in the model")
            q[7 + self.joint_names.index(name)] = value
        lim = self.limits
        outside = (q[7:] < lim.q_lower) | (q[7:] > lim.q_upper)
        if np.any(outside):
            bad = self.joint_names[int(np.argmax(outside))]
            raise ConfigError(f"posture.q_d_deg.{bad}", "nominal posture is outside the joint range (with margin)")
        return q

    def joint_index(self, name: str) -> int:
        """Index of a joint in the joint part of `v` (0 .. n-1)."""
        return self.joint_names.index(name)
