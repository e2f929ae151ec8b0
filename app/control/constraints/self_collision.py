"""Self-collision velocity dampers between capsule pairs (Hoffman et al. 2024, eq. 5).

For a pair (1, 2) at distance `d` with witness points p1, p2 and unit normal n from p1 to p2,
`d_dot = n^T (J_p2 - J_p1) v`. The damper bounds the approach speed:

    n^T (J_p1 - J_p2) v <= min(xi (d - d_s) / dt, u_brake(d - d_s))

where `u_brake` is the speed that can still be braked before reaching `d_s` (see `braking_speed`) at the
deceleration this pair can get from the joints: with the row `g = n^T (J_p1 - J_p2)`, the joint acceleration
bounds change `g v` by at most `sum_i |g_i| a_max,i` per second, of which a fraction `brake_fraction` is
claimed, so the damper never asks for a deceleration the limbs cannot give. A pair already closer than `d_s`
(second-order drift of a limb sliding along another) is asked to separate at up to `recovery_speed`; where that
is infeasible, the hierarchy's rate relaxation floors the bound at 0: it may not get closer, and the QP stays
feasible (v = 0 satisfies it).
Only pairs closer than `d_activation`, now or within `horizon_s` at their current approach speed (from the previous
step's distances, the controller's explicit state), get a row. Distances and witness points come from coal.
Rows: `INEQUALITY` `G v <= h`, relaxed under `self_collision_rate` up to `h_max = max(0, (d - d_s) / dt)`, the
speed that would reach `d_s` in one step: the approach rate gives, never the safety distance (mirrored by
self_collision.hpp).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.control.constraints.braking import braking_speed
from app.control.constraints.constraint_rows import INEQUALITY, ConstraintRows
from app.control.kinematics import KinematicState
from app.model.capsules import CapsuleSet

RELAXATION = "self_collision_rate"


@dataclass(slots=True)
class CollisionRows(ConstraintRows):
    """The damper rows (`G`, K x nv; `h`; `h_max`; `names`, the pairs), and what was measured on the way."""

    min_distance: float = float("inf")  # over every listed pair, m
    min_pair: str = ""  # the pair at min_distance
    d_all: np.ndarray | None = None  # distance of every listed pair, m


def _rows(G, h, h_max, names, min_distance, min_pair, d_all) -> CollisionRows:
    return CollisionRows(INEQUALITY, G=G, h=h, h_max=h_max, relaxation=RELAXATION, names=names,
                         min_distance=min_distance, min_pair=min_pair, d_all=d_all)


class SelfCollisionConstraint:
    def __init__(
        self,
        capsules: CapsuleSet,
        d_s: float,
        d_activation: float,
        xi: float,
        a_max: np.ndarray,
        dt: float,
        brake_fraction: float = 0.25,
        horizon_s: float = 0.2,
        recovery_speed: float = 0.01,
    ):
        self.capsules = capsules
        self.d_s = d_s
        self.d_activation = d_activation
        self.xi = xi
        self.a_max = a_max
        self.brake_fraction = brake_fraction
        self.horizon_s = horizon_s
        self.recovery_speed = recovery_speed
        self.dt = dt
        self._empty_names: list[str] = []
        self._pair_joints = capsules.joint_ids[capsules.pairs.T]  # 2 x pairs: the joint of each side

    def _rows(self, state: KinematicState, active: np.ndarray, d: np.ndarray):
        """Damper rows `G v <= h` for the listed pairs `active`, at distances `d`, from coal's witness points."""
        k = len(active)
        points, normals = self.capsules.witness_stacked(active)
        J = state.point_jacobian_along(self._pair_joints[:, active].ravel(), points, normals)
        G = J[:k] - J[k:]
        decel = self.brake_fraction * (np.abs(G[:, 6:]) @ self.a_max) + 1e-9
        margin = d - self.d_s
        bound = np.minimum(self.xi * margin / self.dt, braking_speed(margin, decel, self.dt))
        bound = np.maximum(bound, -self.recovery_speed)  # inside d_s: separate, gently
        return G, bound, np.maximum(margin / self.dt, 0.0)

    def rows(self, state: KinematicState, d_prev: np.ndarray | None = None) -> CollisionRows:
        """Rows for the pairs within `d_activation` now, or within `horizon_s` at the approach speed seen since
        the previous step's distances `d_prev` (a fast limb gets its damper before it is too late to brake).

        `CollisionRows.d_all` holds this step's distances of every listed pair, to pass back as `d_prev`.
        """
        caps = self.capsules
        nv = state.robot.nv
        if len(caps.pairs) == 0:
            return _rows(np.zeros((0, nv)), np.zeros(0), np.zeros(0), self._empty_names, float("inf"), "", np.zeros(0))
        d_all = caps.compute_distances(state.data)
        k_min = int(d_all.argmin())
        d_pred = d_all
        if d_prev is not None:
            approach = (d_prev - d_all) / self.dt
            d_pred = d_all - np.maximum(approach, 0.0) * self.horizon_s
        active = np.flatnonzero(d_pred < self.d_activation)
        if len(active) == 0:
            return _rows(np.zeros((0, nv)), np.zeros(0), np.zeros(0), self._empty_names, float(d_all[k_min]),
                         caps.pair_names[k_min], d_all)
        G, h, h_max = self._rows(state, active, d_all[active])
        return _rows(G, h, h_max, list(map(caps.pair_names.__getitem__, active.tolist())), float(d_all[k_min]),
                     caps.pair_names[k_min], d_all)
