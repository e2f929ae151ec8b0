"""The one place where quaternions change convention: Pinocchio stores x, y, z, w; viser and MuJoCo take w, x, y, z."""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def wxyz_from_rotation(R: np.ndarray) -> np.ndarray:
    q = pin.Quaternion(np.asarray(R, dtype=float)).coeffs()  # x, y, z, w
    return np.array([q[3], q[0], q[1], q[2]])


def rotation_from_wxyz(wxyz) -> np.ndarray:
    w, x, y, z = (float(c) for c in wxyz)
    q = pin.Quaternion(w, x, y, z)
    q.normalize()
    return q.matrix()


def wxyz_from_xyzw(xyzw) -> np.ndarray:
    x, y, z, w = xyzw
    return np.array([w, x, y, z], dtype=float)


def wxyz_batch_from_rotations(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations to (N, 4) w, x, y, z quaternions."""
    R = np.asarray(R, dtype=float)
    out = np.empty((len(R), 4))
    for k, Rk in enumerate(R):
        out[k] = wxyz_from_rotation(Rk)
    return out


def xyzw_from_wxyz(wxyz) -> np.ndarray:
    w, x, y, z = wxyz
    return np.array([x, y, z, w], dtype=float)
