"""The collision pairs: which capsule pairs the controller keeps apart, found by sampling the joint ranges.

A pair that never comes close costs QP rows for nothing, and a pair that overlaps by construction (a link and its
parent at their joint) could never be satisfied. Also the kinematic-tree paths the robot fit uses for swept links.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from app.model.capsules import CapsuleSet
from app.model.robot_model import RobotModel
from app.tools.capsule_fit.result import FittedCapsule, PairReport


def sample_configurations(robot: RobotModel, n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform joint configurations within the limits (margin included), base at the origin."""
    q = np.tile(pin.neutral(robot.model), (n, 1))
    lo, hi = robot.limits.q_lower, robot.limits.q_upper
    q[:, 7:] = lo + (hi - lo) * rng.random((n, len(lo)))
    return q


def pair_distances(robot: RobotModel, capsules: CapsuleSet, pairs: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Capsule distances (S x P) of `pairs` at each configuration of `q` (S x nq)."""
    data = robot.model.createData()
    out = np.empty((len(q), len(pairs)))
    for s, qs in enumerate(q):
        pin.framesForwardKinematics(robot.model, data, qs)
        a, b = capsules.world_segments(data)
        out[s] = capsules.distances(a, b, pairs).d
    return out


def descend_distance(robot: RobotModel, capsules: CapsuleSet, pair: np.ndarray, q: np.ndarray,
                     iterations: int = 40) -> tuple[float, np.ndarray]:
    """Locally minimize one pair's distance over the joints (projected gradient, step adapted): random samples
    rarely find the closest approach of two distant limbs."""
    model, data = robot.model, robot.model.createData()
    lo, hi = robot.limits.q_lower, robot.limits.q_upper
    pair = pair.reshape(1, 2)
    ji, jj = capsules.joint_ids[pair[0, 0]], capsules.joint_ids[pair[0, 1]]

    def evaluate(qx):
        pin.computeJointJacobians(model, data, qx)
        pin.updateFramePlacements(model, data)
        a, b = capsules.world_segments(data)
        r = capsules.distances(a, b, pair)
        n, pi, pj = r.n[0], r.p_i[0], r.p_j[0]
        row_i = np.concatenate([n, np.cross(pi, n)]) @ pin.getJointJacobian(model, data, int(ji), pin.WORLD)
        row_j = np.concatenate([n, np.cross(pj, n)]) @ pin.getJointJacobian(model, data, int(jj), pin.WORLD)
        return float(r.d[0]), (row_j - row_i)[6:]

    q = q.copy()
    d, g = evaluate(q)
    step = 0.1  # rad
    for _ in range(iterations):
        norm = float(np.linalg.norm(g))
        if norm < 1e-9:
            break
        while step > 1e-3:
            trial = q.copy()
            trial[7:] = np.clip(q[7:] - step * g / norm, lo, hi)
            d_trial, g_trial = evaluate(trial)
            if d_trial < d:
                q, d, g = trial, d_trial, g_trial
                step *= 1.5
                break
            step *= 0.5
        else:
            break
    return d, q


def _ancestors(model: pin.Model, j: int) -> list[int]:
    out = [int(j)]
    while out[-1] > 0:
        out.append(int(model.parents[out[-1]]))
    return out


def path_joints(model: pin.Model, a: int, b: int) -> list[int]:
    """The joints whose motion changes the relative placement of the bodies of joints a and b: those on the
    tree path between them, the common ancestor excluded."""
    pa, pb = _ancestors(model, a), _ancestors(model, b)
    common = next(j for j in pa if j in pb)
    return pa[: pa.index(common)] + pb[: pb.index(common)]


def path_bodies(model: pin.Model, a: int, b: int) -> set[int]:
    """The bodies (by joint) strictly between the bodies of joints a and b on the kinematic tree."""
    pa, pb = _ancestors(model, a), _ancestors(model, b)
    common = next(j for j in pa if j in pb)
    return (set(pa[: pa.index(common) + 1]) | set(pb[: pb.index(common) + 1])) - {a, b}


def propose_pairs(robot: RobotModel, fitted: list[FittedCapsule], n_samples: int, threshold: float,
                  rng: np.random.Generator, d_s: float = 0.03, refine_band: float = 0.25) -> PairReport:
    """Sample the joint ranges and sort every pair of capsules on different bodies into kept / adjacent / far.

    Adjacent (not constrained): pairs in contact by construction, which a constraint would only lock: two bodies
    next to each other in the tree of capsule bodies (nothing but capsule-less links in between: a thigh and the
    pelvis across the hip) that touch (closer than `d_s`) at `q_d` or in every sample, and, as a safety net, any
    pair closer than `threshold` in every sample. Kept: every other pair that comes closer than `threshold` in a
    sample or after a local descent from its closest sample, neighbours that touch only in part of their range
    included (an arm reaching across the chest to the other half of the torso). Far: the rest.
    """
    model = robot.model
    specs = tuple(f.spec(model) for f in fitted)
    caps = CapsuleSet(model, specs, ())
    joints = [f.joint for f in fitted]
    bodies = set(joints)
    index, names, same_body = [], [], 0
    for i in range(len(fitted)):
        for j in range(i + 1, len(fitted)):
            if joints[i] == joints[j]:
                same_body += 1
                continue
            index.append((i, j))
            names.append((fitted[i].name, fitted[j].name))
    index = np.array(index, dtype=int).reshape(-1, 2)
    q = sample_configurations(robot, n_samples, rng)
    d = pair_distances(robot, caps, index, q)
    at_q_d = pair_distances(robot, caps, index, robot.q_d[None])[0]
    min_d, max_d = np.minimum(d.min(axis=0), at_q_d), np.maximum(d.max(axis=0), at_q_d)
    closest = d.argmin(axis=0)
    chain = np.array([len(path_joints(model, joints[i], joints[j])) for i, j in index], dtype=int)
    neighbours = np.array([not (path_bodies(model, joints[i], joints[j]) & bodies) for i, j in index], dtype=bool)
    kind, reason, refined = [], [], 0
    for k in range(len(index)):
        if neighbours[k] and (at_q_d[k] < d_s or max_d[k] < d_s):
            kind.append("adjacent")
            reason.append("neighbours")
            continue
        if max_d[k] < threshold:
            kind.append("adjacent")
            reason.append("always close")
            continue
        if threshold <= min_d[k] < threshold + refine_band:
            d_local, _ = descend_distance(robot, caps, index[k], q[closest[k]])
            if d_local < threshold:
                refined += 1
            min_d[k] = min(min_d[k], d_local)
        kind.append("kept" if min_d[k] < threshold else "far")
        reason.append("")
    return PairReport(names, index, min_d, max_d, at_q_d, kind, chain, neighbours, reason, refined, same_body,
                      n_samples)

