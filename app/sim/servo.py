"""Joint servos of the dynamic simulation: how each joint tracks the controller's velocity command.

The controller commands a joint velocity `v_k` every control period `dt`; the kinematic model moves the joints
to `q_k + v_k dt`. The servo's reference passes through those same points, with a velocity continuous between
periods (a cubic Hermite segment from `(q_k, v_ref(t_k))` to `(q_k + v_k dt, v_k)`), and each joint gets

    tau = tau_ff + Kp (q_ref - q) + Kd (v_ref - qdot)

where `tau_ff` is the floating-base inverse dynamics of the reference acceleration (`M [a_b; a_ref] + b =
[0; tau_ff]`, the base free: `a_b = -M_bb^-1 (M_bj a_ref + b_b)`), which is affine in `a_ref`:

    tau_ff = S a_ref + c,   S = M_jj - M_jb M_bb^-1 M_bj,   c = b_j - M_jb M_bb^-1 b_b.

`S` and `c` are taken once per control period at the measured state and extrapolated linearly over the period
from the previous period's (the state moves on during the period); the reference part `u = Kp q_ref + Kd v_ref +
tau_ff` is then computed for every physics step of the period at once (`JointServo.controls`), at each step's
midpoint. The 1 kHz loop itself is a digital servo: `u_i - Kp q - Kd qdot` from the state at the start of each
physics step, held over it.

The gains come from the inertia each joint's own torque meets with the base and every other joint free,
`m_i = 1 / [S^-1]_ii` (rotor inertias included) at `q_d`: `Kp = m_i w^2`, `Kd = 2 zeta m_i w`.
On G1 at a nominal 30 Hz that puts the closed-loop modes between 7 and 48 Hz. The rotor inertia alone gives
4-5 Hz on the shoulders; the diagonal of `S` itself (each joint with the others locked) over-estimates the
light coupled modes and puts them at 121 Hz, where a 1 kHz servo's damping goes unstable.
"""

from __future__ import annotations

import numpy as np


def schur_complement(M: np.ndarray) -> np.ndarray:
    """`S = M_jj - M_jb M_bb^-1 M_bj`: the joint-space inertia with the base free (base-first dof order)."""
    Mbb, Mbj, Mjj = M[:6, :6], M[:6, 6:], M[6:, 6:]
    return Mjj - Mbj.T @ np.linalg.solve(Mbb, Mbj)


def apparent_joint_inertia(M: np.ndarray) -> np.ndarray:
    """Per joint, the inertia its own torque meets with the base and the other joints free: `1 / [S^-1]_ii`."""
    return 1.0 / np.diag(np.linalg.inv(schur_complement(M)))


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
        q, v, a = self.sample(np.array([tau]))
        return q[0], v[0], a[0]

    def sample(self, taus: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration (each len(taus) x n) at the times `taus` into the period."""
        return self.sample_basis(hermite_basis(np.asarray(taus, dtype=float) / self.dt, self.dt))

    def sample_basis(self, B: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`sample` with the basis given (`hermite_basis` of this period's `dt`; a caller that samples every period
        at the same times computes it once): `B @ [q0; v0 dt; q1 - q0; v1 dt]`."""
        h = self.dt
        qva = B @ np.vstack([self.q0, self.v0 * h, self.q1 - self.q0, self.v1 * h])
        k = len(qva) // 3
        return qva[:k], qva[k:2 * k], qva[2 * k:]


def hermite_basis(s: np.ndarray, h: float) -> np.ndarray:
    """Rows for position, then velocity, then acceleration (3 len(s) x 4) at `s` in [0, 1] (clamped) of a period
    `h`: `q = q0 + (s^3 - 2 s^2 + s) m0 + (3 s^2 - 2 s^3) dq + (s^3 - s^2) m1`, `m0,1 = v0,1 h`, `dq = q1 - q0`,
    and its derivatives in time."""
    s = np.minimum(np.maximum(s, 0.0), 1.0)
    s2, s3, one, zero = s * s, s * s * s, np.ones_like(s), np.zeros_like(s)
    return np.concatenate([
        np.column_stack([one, s3 - 2 * s2 + s, 3 * s2 - 2 * s3, s3 - s2]),
        np.column_stack([zero, 3 * s2 - 4 * s + 1, 6 * s - 6 * s2, 3 * s2 - 2 * s]) / h,
        np.column_stack([zero, 6 * s - 4, 6 - 12 * s, 6 * s - 2]) / h**2,
    ])


class JointServo:
    """Per-joint PD gains from the free-base joint inertia, and the feed-forward torque."""

    def __init__(self, joint_inertia: np.ndarray, servo_hz: float, damping_ratio: float, feedforward: bool = True):
        w = 2.0 * np.pi * servo_hz
        self.kp = joint_inertia * w**2
        self.kd = 2.0 * damping_ratio * joint_inertia * w
        self.feedforward = feedforward

    def feedforward_map(self, M: np.ndarray, bias: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`(S, c)` with `tau_ff = S a_ref + c` at the state of `M`, `bias` (base-first dof order); zero without
        feed-forward."""
        n = M.shape[0] - 6
        if not self.feedforward:
            return np.zeros((n, n)), np.zeros(n)
        Mbb, Mbj = M[:6, :6], M[:6, 6:]
        X = np.linalg.solve(Mbb, np.column_stack([Mbj, bias[:6]]))  # M_bb^-1 [M_bj, b_b]
        S = M[6:, 6:] - Mbj.T @ X[:, :n]
        c = bias[6:] - Mbj.T @ X[:, n]
        return S, c

    def controls(self, q_ref: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray, S: np.ndarray, c: np.ndarray,
                 trend: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """The reference part `u = Kp q_ref + Kd v_ref + S a_ref + c` of the torque (rows: samples in time); the
        servo adds `-Kp q - Kd qdot` from the measured state. With `trend = (s, dS, dc)` the map moves on linearly
        over the period, `S + s dS` and `c + s dc` (`s` each sample's fraction of the period, `dS`, `dc` the
        change over the last period)."""
        u = self.kp * q_ref + self.kd * v_ref + a_ref @ S.T + c
        if trend is not None:
            s, dS, dc = trend
            u += s[:, None] * (a_ref @ dS.T + dc)
        return u

    def torque(self, M: np.ndarray, bias: np.ndarray, q_j: np.ndarray, v_j: np.ndarray, q_ref: np.ndarray,
               v_ref: np.ndarray, a_ref: np.ndarray) -> np.ndarray:
        """The servo law at one state: `M`, `bias` (nv x nv, nv) at the measured state in a base-first dof order."""
        S, c = self.feedforward_map(M, bias)
        return self.controls(q_ref, v_ref, a_ref, S, c) - self.kp * q_j - self.kd * v_j
