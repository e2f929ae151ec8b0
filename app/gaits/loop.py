"""A gait: a closed loop of the joints (a stroke) that turns the floating base by a net rotation per cycle.

The loop is a first harmonic in joint space through a centre posture `q_c` (the nominal posture):

    q_j(phi) = q_c + c (cos phi - 1) + s sin phi,    phi in [0, 2 pi)

so each joint swings once per cycle (two velocity reversals) and every cycle starts and ends at `q_c`. With no
external force the momentum stays zero, and the base velocity follows from the joint velocity alone,
`v_b = -A_b^-1 A_j qdot_j` (in the base frame, whatever the base pose). Integrated over one cycle it gives a net
base rotation `R_cycle` that depends only on the path, not on how fast it is run (the holonomy of the momentum
map; for a small loop, its curvature times the enclosed area). Running a loop `n` times turns the base by
`R_cycle^n` about body axes. The peak joint speed is `omega A_j` and acceleration `omega^2 A_j` for amplitudes
`A_j = |(c_j, s_j)|`, so the limits fix the shortest period.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from app.model.momentum import base_velocity_from_momentum

AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class Gait:
    name: str  # e.g. "pitch+"
    axis: int  # body axis turned: 0 roll (x), 1 pitch (y), 2 yaw (z)
    direction: int  # +1 or -1
    period: float  # s, at full amplitude
    center: np.ndarray  # n, the loop's start and end posture (joint part of q)
    c: np.ndarray  # n, cosine coefficients (0 for joints the gait does not move)
    s: np.ndarray  # n, sine coefficients
    rotation: np.ndarray  # 3, log of the net base rotation per cycle, body frame, rad
    min_distance: float  # m, over every non-adjacent capsule pair along the loop
    scale_rotation: tuple[tuple[float, float], ...] = ()  # (amplitude scale, rotation about the axis, rad) samples

    @property
    def amplitude(self) -> np.ndarray:
        return np.hypot(self.c, self.s)

    def q(self, phi: float, scale: float = 1.0) -> np.ndarray:
        return self.center + scale * (self.c * (np.cos(phi) - 1.0) + self.s * np.sin(phi))

    def dq(self, phi: float, scale: float = 1.0) -> np.ndarray:
        """d q / d phi."""
        return scale * (-self.c * np.sin(phi) + self.s * np.cos(phi))

    def ddq(self, phi: float, scale: float = 1.0) -> np.ndarray:
        return scale * (-self.c * np.cos(phi) - self.s * np.sin(phi))

    def rotation_at_scale(self, scale: float) -> float:
        """Rotation per cycle about the gait's axis (rad, signed) at an amplitude scale, from the stored samples."""
        if not self.scale_rotation:
            return float(self.rotation[self.axis]) * scale**2
        x, y = zip(*((0.0, 0.0), *self.scale_rotation), strict=True)
        return float(np.interp(scale, x, y))

    def period_at_scale(self, scale: float) -> float:
        """The shortest period the limits allow at this amplitude scale (speed ~ scale, acceleration ~ scale)."""
        return self.period * np.sqrt(max(scale, 1e-6)) if scale < 1.0 else self.period


def shortest_period(amplitude: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, margin: float = 0.95) -> float:
    """The period at which the fastest joint just meets `margin` of its velocity and acceleration limits."""
    omega = np.min(np.concatenate([margin * v_max / np.maximum(amplitude, 1e-12),
                                   np.sqrt(margin * a_max / np.maximum(amplitude, 1e-12))]))
    return float(2.0 * np.pi / omega)


class Holonomy:
    """Net base rotation of a joint loop, integrated with the midpoint rule on `steps` segments."""

    def __init__(self, robot, steps: int = 32):
        self.model = robot.model
        self.data = robot.model.createData()
        self.steps = steps
        self.q = pin.neutral(robot.model)  # base at the origin: the result is in the base frame anyway

    def rotation(self, path) -> np.ndarray:
        """`path(phi) -> joints`; returns the log (body frame, rad) of the net base rotation over one cycle."""
        n = self.steps
        phis = np.linspace(0.0, 2.0 * np.pi, n + 1)
        joints = np.array([path(p) for p in phis])
        R = np.eye(3)
        q = self.q
        for k in range(n):
            q[7:] = 0.5 * (joints[k] + joints[k + 1])
            Ag = pin.computeCentroidalMap(self.model, self.data, q)
            base = base_velocity_from_momentum(Ag, joints[k + 1] - joints[k])
            R = R @ pin.exp3(base[3:])
        return pin.log3(R)
