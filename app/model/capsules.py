"""Capsule geometry of a robot: world segments from `oMf`, and distances between capsule pairs.

Two paths that must agree (tested): coal through Pinocchio's `computeDistances` over every listed pair in one
C++ call (the controller's path: distances of all pairs, witness points of the active ones), and an exact
batched numpy segment-segment distance (the offline tools' path, and a check on coal).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from operator import attrgetter

import coal
import numpy as np
import pinocchio as pin

from app.config.errors import ConfigError
from app.config.robot import CapsuleSpec

_MIN_DISTANCE = attrgetter("min_distance")


@dataclass
class PairDistances:
    """For each queried pair (capsule i, capsule j): signed surface distance `d` (negative when penetrating),
    witness points on each surface in the world `p_i`, `p_j`, and the unit normal `n` from i to j."""

    d: np.ndarray
    p_i: np.ndarray
    p_j: np.ndarray
    n: np.ndarray


def segment_closest_points(a0, a1, b0, b1):
    """Closest points between segments [a0, a1] and [b0, b1], batched over the first axis (N x 3 each).

    Returns (s, t) with the points a0 + s (a1 - a0) and b0 + t (b1 - b0) (Ericson, Real-Time Collision
    Detection, 5.1.9). Parallel segments take an end point of the first; a zero-length segment is a point.
    """
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    a = (d1 * d1).sum(1)
    e = (d2 * d2).sum(1)
    f = (d2 * r).sum(1)
    c = (d1 * r).sum(1)
    b = (d1 * d2).sum(1)
    a_safe = np.maximum(a, 1e-12)
    e_safe = np.maximum(e, 1e-12)
    denom = np.maximum(a * e - b * b, 1e-12 * a_safe * e_safe)
    s = np.clip((b * f - c * e) / denom, 0.0, 1.0)
    t = (b * s + f) / e_safe
    s = np.where(t < 0.0, np.clip(-c / a_safe, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a_safe, 0.0, 1.0), s))
    return s, np.clip(t, 0.0, 1.0)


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
        self._joints, self._joint_slot = np.unique(self.joint_ids, return_inverse=True)
        self.geometry_model = pin.GeometryModel()
        self.add_to(self.geometry_model, model)
        self.geometry_data = pin.GeometryData(self.geometry_model)
        # Fetching an element of `distanceResults` costs more than reading it: the element proxies, and their
        # witness-point getters, are made once (they read the live results, which `computeDistances` overwrites).
        self._results = list(self.geometry_data.distanceResults)
        self._nearest_1 = [r.getNearestPoint1 for r in self._results]
        self._nearest_2 = [r.getNearestPoint2 for r in self._results]
        self._model = model

    def add_to(self, geometry_model: pin.GeometryModel, model: pin.Model) -> None:
        """Add these capsules (coal capsules about their local z) and the listed pairs to a geometry model of
        `model`, which may be another Pinocchio model of the same robot (frames are found by name)."""
        first = geometry_model.ngeoms
        for c in self.specs:
            fid = model.getFrameId(c.frame)
            if fid >= len(model.frames):
                raise ConfigError(f"capsule.{c.name}.frame", f"no frame named {c.frame!r} in the model")
            frame = model.frames[fid]
            capsule = coal.Capsule(c.radius, float(np.linalg.norm(c.p2 - c.p1)))
            geometry_model.addGeometryObject(
                pin.GeometryObject(c.name, frame.parentJoint, fid, frame.placement * self.axis_placement(c), capsule))
        for i, j in self.pairs:
            geometry_model.addCollisionPair(pin.CollisionPair(first + int(i), first + int(j)))

    @staticmethod
    def axis_placement(c: CapsuleSpec) -> pin.SE3:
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
        """End points of every capsule in the world (K x 3 each), from `data.oMi`."""
        H = np.array([data.oMi[int(j)].homogeneous for j in self._joints])[self._joint_slot]
        rot, pos = H[:, :3, :3], H[:, :3, 3]
        a = np.einsum("kij,kj->ki", rot, self.p1_joint) + pos
        b = np.einsum("kij,kj->ki", rot, self.p2_joint) + pos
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
            d=dist - ri - rj,
            p_i=ci + ri[:, None] * n,
            p_j=cj - rj[:, None] * n,
            n=n,
        )

    def compute_distances(self, data: pin.Data) -> np.ndarray:
        """coal distances of every listed pair (one C++ call), from `data.oMi`; witness points via `witness`."""
        pin.updateGeometryPlacements(self._model, data, self.geometry_model, self.geometry_data)
        pin.computeDistances(self.geometry_model, self.geometry_data)
        return np.fromiter(map(_MIN_DISTANCE, self._results), float, len(self._results))

    def witness(self, pair_index: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Witness points (on capsule i, on capsule j) and unit normal from i to j of the listed pairs
        `pair_index`, from the last `compute_distances`."""
        points, normals = self.witness_stacked(pair_index)
        k = len(pair_index)
        return points[:k], points[k:], normals[:k]

    def witness_stacked(self, pair_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`witness` in the layout of the damper rows, `[p_i; p_j]` and `[n; n]` (2K x 3 each), read into one
        array in one go."""
        index = pair_index.tolist()
        if not index:
            return np.zeros((0, 3)), np.zeros((0, 3))
        normals = [self._results[k].normal for k in index]
        rows = np.concatenate([self._nearest_1[k]() for k in index] + [self._nearest_2[k]() for k in index]
                               + normals + normals).reshape(-1, 3)
        return rows[: 2 * len(index)], rows[2 * len(index) :]


def non_adjacent_pairs(robot) -> tuple[tuple[str, str], ...]:
    """Every pair of capsules on bodies that move relative to each other, except those that touch by construction
    (the robot data's adjacent pairs)."""
    cfg, model = robot.config, robot.model
    adjacent = {frozenset(p) for p in cfg.adjacent_pairs}
    body = {c.name: model.frames[model.getFrameId(c.frame)].parentJoint for c in cfg.capsules}
    return tuple((a, b) for a, b in itertools.combinations(cfg.capsule_names(), 2)
                 if frozenset((a, b)) not in adjacent and body[a] != body[b])


def capsule_arrays(capsules: CapsuleSet) -> dict[str, np.ndarray]:
    """The capsules as every compiled module takes them (app/model/capsules.hpp's `CapsuleSet`), read off the geometry
    model coal measures here: per capsule its parent joint and frame, the placement `jMc` of coal's capsule frame (z
    along the segment, centred) in the joint frame, radius and full length (coal's lz); and the listed pairs."""
    objects = list(capsules.geometry_model.geometryObjects)
    return {"joint": np.array([o.parentJoint for o in objects], dtype=np.int64),
            "frame": np.array([o.parentFrame for o in objects], dtype=np.int64),
            "jMc": np.array([o.placement.homogeneous for o in objects], dtype=float).reshape(-1, 4, 4),
            "radius": np.array([o.geometry.radius for o in objects], dtype=float),
            "length": np.array([2.0 * o.geometry.halfLength for o in objects], dtype=float),
            "pairs": np.ascontiguousarray(capsules.pairs, dtype=np.int64).reshape(-1, 2)}
