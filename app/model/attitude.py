"""The base's attitude read from `q` and its angle to a target (the compiled twin is attitude.hpp, bound in
`app.sim._sim_core`): the runner's error figures and the rig's records both use it."""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def base_rotation(q: np.ndarray) -> np.ndarray:
    """R(q): the base rotation from Pinocchio's quaternion q[3:7] = (x, y, z, w)."""
    return pin.Quaternion(q[3:7]).matrix()


def orientation_error(q: np.ndarray, R_target: np.ndarray) -> float:
    """`|log3(R(q)^T R_target)|`: the base's angle to the target (rad)."""
    return float(np.linalg.norm(pin.log3(base_rotation(q).T @ R_target)))
