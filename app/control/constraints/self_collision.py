"""Self-collision velocity dampers between capsule pairs (Hoffman et al. 2024, eq. 5).

For a pair (1, 2) at distance `d` with witness points p1, p2 and unit normal n from p1 to p2,
`d_dot = n^T (J_p2 - J_p1) v`. The damper bounds the approach speed:

    n^T (J_p1 - J_p2) v <= min(xi (d - d_s) / dt, u_brake(d - d_s))

where `u_brake` is the speed that can still be braked at `collision_decel` before reaching `d_s` (see
`braking_speed`), so the damper never asks for a deceleration the limbs cannot give. The bound is floored at 0:
a pair already closer than `d_s` may not get closer, and the QP stays feasible (v = 0 satisfies it).
Only pairs closer than `d_activation` get a row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.control.constraints import braking_speed
from app.control.kinematics import KinematicState
from app.model.capsules import CapsuleSet


@dataclass
class CollisionRows:
    G: np.ndarray  # K x nv
    h: np.ndarray  # K
    names: list[str]
    min_distance: float  # over every listed pair, m
    min_pair: str


class SelfCollisionConstraint:
    name = "self_collision"

    def __init__(self, capsules: CapsuleSet, d_s: float, d_activation: float, xi: float, decel: float, dt: float):
        self.capsules = capsules
        self.d_s = d_s
        self.d_activation = d_activation
        self.xi = xi
        self.decel = decel
        self.dt = dt
        self._empty_names: list[str] = []

    def rows(self, state: KinematicState) -> CollisionRows:
        caps = self.capsules
        nv = state.robot.nv
        if len(caps.pairs) == 0:
            return CollisionRows(np.zeros((0, nv)), np.zeros(0), self._empty_names, float("inf"), "")
        a, b = caps.world_segments(state.data)
        dist = caps.distances(a, b)
        k_min = int(np.argmin(dist.d))
        active = np.flatnonzero(dist.d < self.d_activation)
        if len(active) == 0:
            return CollisionRows(np.zeros((0, nv)), np.zeros(0), self._empty_names, float(dist.d[k_min]),
                                 caps.pair_names[k_min])
        pairs = caps.pairs[active]
        witness = caps.coal_distances(pairs)
        d, p1, p2, n = witness.d, witness.p_i, witness.p_j, witness.n
        J1 = state.point_jacobian_along(caps.joint_ids[pairs[:, 0]], p1, n)
        J2 = state.point_jacobian_along(caps.joint_ids[pairs[:, 1]], p2, n)
        margin = d - self.d_s
        bound = np.minimum(self.xi * margin / self.dt, braking_speed(margin, self.decel, self.dt))
        return CollisionRows(
            G=J1 - J2,
            h=np.maximum(bound, 0.0),
            names=[caps.pair_names[k] for k in active],
            min_distance=float(dist.d[k_min]),
            min_pair=caps.pair_names[k_min],
        )
