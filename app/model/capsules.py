"""Capsule geometry of a robot: world segments from `oMf`, and distances between capsule pairs.

Two paths that must agree (tested): an exact batched numpy segment-segment distance over every pair, used to
find the pairs within the activation distance and for metrics, and coal's GJK distance with witness points,
used for the constraint rows of the pairs that are active.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from app.config.errors import ConfigError
from app.config.robot import CapsuleSpec


@dataclass
class PairDistances:
    """For each queried pair (capsule i, capsule j): signed surface distance `d` (negative when penetrating),
    witness points on each surface in the world `p_i`, `p_j`, and the unit normal `n` from i to j."""

    pair_index: np.ndarray
    d: np.ndarray
    p_i: np.ndarray
    p_j: np.ndarray
    n: np.ndarray


def segment_closest_points(a0, a1, b0, b1):
    """Closest points between segments [a0, a1] and [b0, b1], batched over the first axis (N x 3 each).

    Returns (s, t) with the points a0 + s (a1 - a0) and b0 + t (b1 - b0). Degenerate segments are points.
    """
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    tiny = 1e-12
    a_safe = np.where(a > tiny, a, 1.0)
    e_safe = np.where(e > tiny, e, 1.0)
    denom = a * e - b * b
    s = np.where(denom > tiny * np.maximum(a * e, tiny), (b * f - c * e) / np.where(denom > 0, denom, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    t = (b * s + f) / e_safe
    s = np.where(t < 0.0, np.clip(-c / a_safe, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a_safe, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    s = np.where(a > tiny, s, 0.0)
    t = np.where(e > tiny, t, 0.0)
    return s, t


class CapsuleSet:
    """The robot's capsules (one per link group) and its collision pairs, bound to a Pinocchio model.

    Everything per step is read from the joint placements `oMi` (one 4x4 read per distinct joint), which
    `computeCentroidalMap` and `forwardKinematics` fill: frame placements are not needed.
    """

    def __init__(self, model: pin.Model, specs: tuple[CapsuleSpec, ...], pairs: tuple[tuple[str, str], ...]):
        self.specs = specs
        self.names = [c.name for c in specs]
        index = {name: i for i, name in enumerate(self.names)}
        self.frame_ids = []
        for c in specs:
            if not model.existFrame(c.frame):
                raise ConfigError(f"capsule.{c.name}.frame", f"no frame named {c.frame!r} in the model")
            self.frame_ids.append(model.getFrameId(c.frame))
        self.joint_ids = np.array([model.frames[f].parentJoint for f in self.frame_ids], dtype=int)
        self.radius = np.array([c.radius for c in specs], dtype=float)
        self.pairs = np.array([(index[a], index[b]) for a, b in pairs], dtype=int).reshape(-1, 2)
        self.pair_names = [f"{a}/{b}" for a, b in pairs]
        # Capsule data in the frame of its parent joint: end points, and coal's axis frame (z along the segment).
        jMf = [model.frames[f].placement for f in self.frame_ids]
        placed = list(zip(jMf, specs, strict=True))
        self.p1_joint = np.array([M.act(c.p1) for M, c in placed]).reshape(-1, 3)
        self.p2_joint = np.array([M.act(c.p2) for M, c in placed]).reshape(-1, 3)
        self._axis_joint = np.array([(M * self._axis_placement(c)).homogeneous for M, c in placed]).reshape(-1, 4, 4)
        self._joints, self._joint_slot = np.unique(self.joint_ids, return_inverse=True)
        self._coal_geoms = [coal.Capsule(c.radius, float(np.linalg.norm(c.p2 - c.p1))) for c in specs]
        self._coal_tf = [coal.Transform3s() for _ in specs]
        self._request = coal.DistanceRequest()
        self._result = coal.DistanceResult()

    @staticmethod
    def _axis_placement(c: CapsuleSpec) -> pin.SE3:
        """Placement in the link frame of a frame centred on the segment with z along it (coal's capsule axis)."""
        axis = c.p2 - c.p1
        length = float(np.linalg.norm(axis))
        z = axis / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        rot = np.column_stack([x, np.cross(z, x), z])
        return pin.SE3(rot, 0.5 * (c.p1 + c.p2))

    def __len__(self) -> int:
        return len(self.specs)

    def world_segments(self, data: pin.Data) -> tuple[np.ndarray, np.ndarray]:
        """End points of every capsule in the world (K x 3 each), from `data.oMi`.

        Also poses the coal geometries, for `coal_distances` on the same configuration.
        """
        H = np.array([data.oMi[int(j)].homogeneous for j in self._joints])[self._joint_slot]
        rot, pos = H[:, :3, :3], H[:, :3, 3]
        a = np.einsum("kij,kj->ki", rot, self.p1_joint) + pos
        b = np.einsum("kij,kj->ki", rot, self.p2_joint) + pos
        self._world_axis = H @ self._axis_joint
        return a, b

    def distances(self, a: np.ndarray, b: np.ndarray, pairs: np.ndarray | None = None) -> PairDistances:
        """Exact capsule distances for `pairs` (rows of capsule indices; default: the listed pairs), batched."""
        pairs = self.pairs if pairs is None else pairs
        i, j = pairs[:, 0], pairs[:, 1]
        s, t = segment_closest_points(a[i], b[i], a[j], b[j])
        ci = a[i] + s[:, None] * (b[i] - a[i])
        cj = a[j] + t[:, None] * (b[j] - a[j])
        delta = cj - ci
        dist = np.linalg.norm(delta, axis=1)
        n = delta / np.where(dist > 1e-12, dist, 1.0)[:, None]
        n[dist <= 1e-12] = (0.0, 0.0, 1.0)
        ri, rj = self.radius[i], self.radius[j]
        return PairDistances(
            pair_index=np.arange(len(pairs)),
            d=dist - ri - rj,
            p_i=ci + ri[:, None] * n,
            p_j=cj - rj[:, None] * n,
            n=n,
        )

    def coal_distances(self, pairs: np.ndarray) -> PairDistances:
        """coal's distance and witness points for `pairs`, at the configuration of the last `world_segments`."""
        k = len(pairs)
        d, p_i, p_j, n = np.empty(k), np.empty((k, 3)), np.empty((k, 3)), np.empty((k, 3))
        posed = set()
        res, req = self._result, self._request
        for r, (i, j) in enumerate(pairs.tolist()):
            for c in (i, j):
                if c not in posed:
                    H = self._world_axis[c]
                    self._coal_tf[c].setRotation(H[:3, :3])
                    self._coal_tf[c].setTranslation(H[:3, 3])
                    posed.add(c)
            res.clear()
            d[r] = coal.distance(self._coal_geoms[i], self._coal_tf[i], self._coal_geoms[j], self._coal_tf[j], req, res)
            p_i[r] = res.getNearestPoint1()
            p_j[r] = res.getNearestPoint2()
            n[r] = res.normal
        return PairDistances(pair_index=np.arange(k), d=d, p_i=p_i, p_j=p_j, n=n)

    def coal_distance(self, data: pin.Data, i: int, j: int) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """coal's distance between capsules i and j at `data`: (d, p_i, p_j, n from i to j), in the world."""
        self.world_segments(data)
        r = self.coal_distances(np.array([[i, j]]))
        return float(r.d[0]), r.p_i[0], r.p_j[0], r.n[0]
