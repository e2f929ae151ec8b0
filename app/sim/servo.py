"""Joint servos of the dynamic simulation: how each joint tracks the controller's velocity command.

The controller commands a joint velocity `v_k` every control period `dt`; the kinematic model moves the joints
to `q_k + v_k dt`. The servo's reference passes through those same points, with a velocity continuous between
periods (a cubic Hermite segment from `(q_k, v_ref(t_k))` to `(q_k + v_k dt, v_k)`), and each joint gets

    tau = tau_ff + Kp (q_ref - q) + Kd (v_ref - qdot)

where `tau_ff` is the floating-base inverse dynamics of the reference acceleration at the measured state
(`M [a_b; a_ref] + b = [0; tau_ff]`, the base free: `a_b = -M_bb^-1 (M_bj a_ref + b_b)`), and the gains come
from the inertia each joint's own torque meets with the base and every other joint free,
`m_i = 1 / [S^-1]_ii`, `S = M_jj - M_jb M_bb^-1 M_bj` (rotor inertias included) at `q_d`:
`Kp = m_i w^2`, `Kd = 2 zeta m_i w`.

On G1 at a nominal 30 Hz that puts the closed-loop modes between 7 and 48 Hz. The rotor inertia alone gives
4-5 Hz on the shoulders; the diagonal of `S` itself (each joint with the others locked) over-estimates the
light coupled modes and puts them at 121 Hz, where a 1 kHz servo's damping goes unstable.
"""

from __future__ import annotations

import numpy as np


def apparent_joint_inertia(M: np.ndarray) -> np.ndarray:
    """Per joint, the inertia its own torque meets with the base and the other joints free: `1 / [S^-1]_ii`."""
    Mbb, Mbj, Mjj = M[:6, :6], M[:6, 6:], M[6:, 6:]
    S = Mjj - Mbj.T @ np.linalg.solve(Mbb, Mbj)
    return 1.0 / np.diag(np.linalg.inv(S))


class HermiteReference:
    """The joint reference over one control period, through the kinematic model's points."""

    def __init__(self, q0: np.ndarray):
        self.q0 = q0.copy()
        self.v0 = np.zeros_like(q0)
        self.q1 = q0.copy()
        self.v1 = np.zeros_like(q0)
        self.dt = 1.0

    def next_period(self, v_cmd: np.ndarray, dt: float) -> None:
        self.q0, self.v0 = self.q1, self.v1
        self.q1 = self.q0 + v_cmd * dt
        self.v1 = v_cmd.copy()
        self.dt = dt

    def hold(self, q: np.ndarray) -> None:
        self.q0 = self.q1 = q.copy()
        self.v0 = np.zeros_like(q)
        self.v1 = np.zeros_like(q)

    def at(self, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at `tau` seconds into the period."""
        h = self.dt
        s = min(max(tau / h, 0.0), 1.0)
        dq = self.q1 - self.q0
        m0, m1 = self.v0 * h, self.v1 * h
        q = self.q0 + (s**3 - 2 * s**2 + s) * m0 + (3 * s**2 - 2 * s**3) * dq + (s**3 - s**2) * m1
        v = ((3 * s**2 - 4 * s + 1) * m0 + (6 * s - 6 * s**2) * dq + (3 * s**2 - 2 * s) * m1) / h
        a = ((6 * s - 4) * m0 + (6 - 12 * s) * dq + (6 * s - 2) * m1) / h**2
        return q, v, a


class JointServo:
    """Per-joint PD gains from the free-base joint inertia, and the feed-forward torque."""

    def __init__(self, joint_inertia: np.ndarray, servo_hz: float, damping_ratio: float, feedforward: bool = True):
        w = 2.0 * np.pi * servo_hz
        self.kp = joint_inertia * w**2
        self.kd = 2.0 * damping_ratio * joint_inertia * w
        self.feedforward = feedforward

    def torque(self, M: np.ndarray, bias: np.ndarray, q_j: np.ndarray, v_j: np.ndarray, q_ref: np.ndarray,
               v_ref: np.ndarray, a_ref: np.ndarray) -> np.ndarray:
        """`M`, `bias` (nv x nv, nv) at the measured state in a base-first dof order."""
        tau = self.kp * (q_ref - q_j) + self.kd * (v_ref - v_j)
        if self.feedforward:
            a_b = -np.linalg.solve(M[:6, :6], M[:6, 6:] @ a_ref + bias[:6])
            tau += M[6:, :6] @ a_b + M[6:, 6:] @ a_ref + bias[6:]
        return tau
