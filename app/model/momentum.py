"""The momentum law of a floating robot with no contact and no gravity, below everything that uses it.

With the centroidal map `Ag = [A_b  A_j]` (6 x nv, `pin.computeCentroidalMap`, world-aligned, about the CoM, for the
base velocity in LOCAL), the momentum `h = A_b v_b + A_j v_j` stays what it was; from rest it stays zero, so the
joints alone decide the base: `v_b = -A_b^-1 A_j v_j`. The controller, the simulation and the gaits all use it.
"""

from __future__ import annotations

import numpy as np


def base_velocity_from_momentum(Ag: np.ndarray, v_joints: np.ndarray) -> np.ndarray:
    """The base velocity (LOCAL, 6) that makes `Ag [v_b; v_j] = 0`: `v_b = -A_b^-1 A_j v_j`."""
    return -np.linalg.solve(Ag[:, :6], Ag[:, 6:] @ v_joints)
