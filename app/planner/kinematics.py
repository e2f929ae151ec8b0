"""The reduced model's kinematics: the base's turn from the joints alone, and capsule distances, with derivatives.

With no contact and zero momentum the base twist (LOCAL) follows from the joints: `A_b v_b + A_j w = 0`, so
`v_b = -A_b^-1 A_j w`, whatever the base pose (rotating the whole robot rotates `Ag` and the momentum alike). So
the planner's configuration is the planned joints `theta` (the others held), evaluated with the base at the
identity. Derivatives are analytic: at fixed `v = [v_b; w]`, `d(Ag v)/dq` is `dh_dq` of
`pin.computeCentroidalDynamicsDerivatives`, so `d v_b/d theta = -A_b^-1 dh_dq_j` and `d v_b/d w = -A_b^-1 A_j`.

Capsule distances are relative, so the base drops out too: `d = |c_j - c_i| - r_i - r_j` between the closest
points of the two segments, `d d/d theta = [n; p_j x n]^T J_j - [n; p_i x n]^T J_i` (WORLD joint Jacobians at
the witness points, the normal `n` from i to j; the closest-point parameters drop out at the optimum).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from app.model.capsules import CapsuleSet


@dataclass
class Bounds:
    """What a knot's penalties compare with, for the planned joints."""

    q_lower: np.ndarray
    q_upper: np.ndarray
    v_limit: np.ndarray
    a_limit: np.ndarray
    theta_d: np.ndarray
    d_min: float  # m, d_s + clearance


class ReducedKinematics:
    """`theta` (the planned joints, m) -> base angular velocity and capsule distances, with their Jacobians."""

    def __init__(self, robot, capsules: CapsuleSet, planned: np.ndarray):
        self.model = robot.model
        self.data = robot.model.createData()
        self.capsules = capsules
        self.planned = np.asarray(planned, dtype=int)  # indices into the joint part (0 .. n-1)
        self.cols = 6 + self.planned  # their columns in v
        self.q = pin.neutral(robot.model)
        self.q[7:] = robot.q_d[7:]
        self.v = np.zeros(robot.nv)
        self._zero_a = np.zeros(robot.nv)
        self.cap_joints = np.unique(capsules.joint_ids)
        self._slot = np.searchsorted(self.cap_joints, capsules.joint_ids)

    def set_held(self, q_joints: np.ndarray) -> None:
        """The joints that are not planned keep these values (the joint part of the measured `q`)."""
        self.q[7:] = q_joints

    def configuration(self, theta: np.ndarray) -> np.ndarray:
        self.q[7 + self.planned] = theta
        return self.q

    def omega(self, theta: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Base angular velocity (LOCAL) for planned joint velocities `w` at `theta`."""
        Ag = pin.computeCentroidalMap(self.model, self.data, self.configuration(theta))
        return -np.linalg.solve(Ag[:, :6], Ag[:, self.cols] @ w)[3:]

    def omega_derivatives(self, theta: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`omega`, `d omega / d theta` (3 x m) and `d omega / d w` (3 x m)."""
        m, d = self.model, self.data
        q = self.configuration(theta)
        Ag = pin.computeCentroidalMap(m, d, q)
        Ab_inv = np.linalg.inv(Ag[:, :6])
        Aj = Ag[:, self.cols]
        vb = -Ab_inv @ (Aj @ w)
        self.v[:] = 0.0
        self.v[:6] = vb
        self.v[self.cols] = w
        dh_dq = pin.computeCentroidalDynamicsDerivatives(m, d, q, self.v, self._zero_a)[0]
        d_theta = -(Ab_inv @ dh_dq[:, self.cols])
        d_w = -(Ab_inv @ Aj)
        return vb[3:], d_theta[3:], d_w[3:]

    def distances(self, theta: np.ndarray) -> np.ndarray:
        pin.forwardKinematics(self.model, self.data, self.configuration(theta))
        a, b = self.capsules.world_segments(self.data)
        return self.capsules.distances(a, b).d

    def distance_derivatives(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances of every pair (P) and their Jacobian (P x m)."""
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, self.configuration(theta))
        a, b = self.capsules.world_segments(d)
        pd = self.capsules.distances(a, b)
        J = np.array([pin.getJointJacobian(m, d, int(j), pin.ReferenceFrame.WORLD)[:, self.cols]
                      for j in self.cap_joints])  # joints x 6 x m
        pairs = self.capsules.pairs
        Ji, Jj = J[self._slot[pairs[:, 0]]], J[self._slot[pairs[:, 1]]]
        n = pd.n
        row_i = np.concatenate([n, np.cross(pd.p_i, n)], axis=1)
        row_j = np.concatenate([n, np.cross(pd.p_j, n)], axis=1)
        jac = np.einsum("pk,pkm->pm", row_j, Jj) - np.einsum("pk,pkm->pm", row_i, Ji)
        return pd.d, jac
