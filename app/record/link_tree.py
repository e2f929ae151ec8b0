"""The robot's transform tree for a recording's `/tf_tree` channel: one `foxglove.FrameTransforms` message holding
world -> root link (the floating base) and, for every joint, parent link -> child link at the recorded `q`, so
that Foxglove's 3D panel shows every link frame moving (and a URDF added there is posed by it).

Frame names are the URDF link names; Pinocchio's link frame is its parent joint's frame, so each transform is
the joint placement `liMi` after the joint's motion.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pinocchio as pin

from app.model.robot_model import RobotModel


class LinkTree:
    def __init__(self, robot: RobotModel):
        model = robot.model
        self.model = model
        self.data = model.createData()
        link = {}
        for frame in model.frames:
            if frame.type == pin.FrameType.BODY and frame.parentJoint not in link:
                link[frame.parentJoint] = frame.name
        self.joints = list(range(1, model.njoints))
        self.child = [link[j] for j in self.joints]
        self.parent = [link[model.parents[j]] if model.parents[j] > 0 else "world" for j in self.joints]

    @staticmethod
    @lru_cache(maxsize=4)
    def for_robot(name: str) -> LinkTree:
        return LinkTree(RobotModel.load(name))

    def message(self, q: np.ndarray, ns: int) -> dict:
        """The `foxglove.FrameTransforms` payload at configuration `q` (Pinocchio order), stamped `ns`."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        stamp = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
        transforms = []
        for j, parent, child in zip(self.joints, self.parent, self.child, strict=True):
            M = self.data.liMi[j]
            p = M.translation
            x, y, z, w = pin.Quaternion(M.rotation).coeffs()
            transforms.append({"timestamp": stamp, "parent_frame_id": parent, "child_frame_id": child,
                               "translation": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
                               "rotation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}})
        return {"transforms": transforms}
