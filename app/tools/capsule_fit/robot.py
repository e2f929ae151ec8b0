"""A robot's capsules: the mesh parts of each body merged, split where one capsule fits badly, or left out where
the other capsules already hold them; or, with `capsule_fit.toml`, exactly the capsules it lists, with links one
or two joints away swept over their joints' range into their neighbour's capsule."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

from app.config.errors import ConfigError
from app.model.capsules import CapsuleSet
from app.model.robot_model import RobotModel
from app.tools.capsule_fit.capsule import INSIDE_TOL, Capsule, fit_enclosing, fit_trimmed, point_segment_distance
from app.tools.capsule_fit.meshes import MeshPart, hull, load_mesh_parts
from app.tools.capsule_fit.options import FIT_CONFIG, CapsuleGroup, FitOptions
from app.tools.capsule_fit.pairs import path_joints, sample_configurations
from app.tools.capsule_fit.result import FitResult, FittedCapsule, SkippedGroup


@dataclass
class _Cluster:
    """Mesh parts on one joint that share a capsule (or the faces of them on one side of a cut)."""

    parts: list[MeshPart]
    vertices: np.ndarray
    faces: np.ndarray
    samples: np.ndarray
    hull_points: np.ndarray
    hull_volume: float
    capsule: Capsule

    @classmethod
    def of(cls, parts: list[MeshPart]) -> _Cluster:
        offsets = np.cumsum([0] + [len(p.vertices) for p in parts])
        faces = np.vstack([p.faces + o for p, o in zip(parts, offsets[:-1], strict=True)])
        return cls.piece(parts, np.vstack([p.vertices for p in parts]), faces, np.vstack([p.samples for p in parts]))

    @classmethod
    def piece(cls, parts, vertices, faces, samples, polish: int = 3) -> _Cluster:
        hp, hv = hull(vertices)
        return cls(parts, vertices, faces, samples, hp, hv, fit_enclosing(hp, polish=polish))

    def cut(self, axis: np.ndarray, offset: float, polish: int = 3) -> tuple[_Cluster, _Cluster]:
        """The faces reaching below and above a plane (faces across it go to both, so the two capsules together
        still enclose every triangle)."""
        pv, ps = self.vertices @ axis, self.samples @ axis
        out = []
        for keep, side in (((pv[self.faces].min(axis=1) <= offset), ps <= offset),
                           ((pv[self.faces].max(axis=1) > offset), ps > offset)):
            used, faces = np.unique(self.faces[keep], return_inverse=True)
            out.append(_Cluster.piece(self.parts, self.vertices[used], faces.reshape(-1, 3), self.samples[side],
                                      polish))
        return out[0], out[1]


def _merge_parts(parts: list[MeshPart], options: FitOptions) -> list[_Cluster]:
    """Largest part first; each next part joins the cluster it inflates least if one capsule is no bigger than
    two would be (`merge_ratio`), or always if it is too small for a capsule of its own. A logo on a chest merges;
    a head on a torso keeps its own, tighter capsule."""
    sized = sorted(parts, key=lambda p: hull(p.vertices)[1], reverse=True)
    clusters: list[_Cluster] = []
    for part in sized:
        alone = _Cluster.of([part])
        best, best_ratio = None, math.inf
        for k, c in enumerate(clusters):
            merged = _Cluster.of([*c.parts, part])
            ratio = merged.capsule.volume / (c.capsule.volume + alone.capsule.volume)
            if ratio < best_ratio:
                best, best_ratio = (k, merged), ratio
        if best is not None and (best_ratio <= options.merge_ratio or alone.hull_volume < options.min_volume):
            clusters[best[0]] = best[1]
        else:
            clusters.append(alone)
    return clusters


def _union_volume(capsules: list[Capsule], n: int = 20000) -> float:
    """Volume of a union of capsules (Monte Carlo in their bounding box, fixed seed so fits are repeatable)."""
    lo = np.min([np.minimum(c.p1, c.p2) - c.radius for c in capsules], axis=0)
    hi = np.max([np.maximum(c.p1, c.p2) + c.radius for c in capsules], axis=0)
    points = lo + (hi - lo) * np.random.default_rng(0).random((n, 3))
    inside = np.min([c.outside(points) for c in capsules], axis=0) <= 0.0
    return float(np.mean(inside) * np.prod(hi - lo))


def _best_cut(cluster: _Cluster, max_volume: float) -> tuple[np.ndarray, float] | None:
    """The plane across a principal axis whose two capsules take the least space, if less than `max_volume`."""
    m = cluster.vertices.mean(axis=0)
    _, vecs = np.linalg.eigh(np.cov((cluster.vertices - m).T))
    best, best_volume = None, max_volume
    for axis in vecs.T:
        pv = cluster.vertices @ axis
        lo, hi = float(pv.min()), float(pv.max())
        for frac in (0.35, 0.5, 0.65):
            pieces = cluster.cut(axis, lo + frac * (hi - lo), polish=0)  # quick fits to compare cuts
            if min(len(p.samples) for p in pieces) < 8:
                continue
            volume = _union_volume([p.capsule for p in pieces])
            if volume < best_volume:
                best, best_volume = (axis, lo + frac * (hi - lo)), volume
    return best


def _split(cluster: _Cluster, options: FitOptions, name: str, depth: int = 0) -> list[tuple[str, _Cluster]]:
    """Several capsules for a large part one capsule fits badly (a thigh with a hip motor on its side): cut
    across a principal axis where the two capsules together take at least `split_gain` less space, and try again
    on each piece. (Boxes gain little: each half still needs nearly the whole cross-section.)"""
    if cluster.hull_volume < options.split_min_volume or depth >= options.split_depth:
        return [(name, cluster)]
    best = _best_cut(cluster, cluster.capsule.volume * (1.0 - options.split_gain))
    if best is None:
        return [(name, cluster)]
    pieces = cluster.cut(*best)
    return [leaf for n, p in zip(_split_names(name, pieces), pieces, strict=True)
            for leaf in _split(p, options, n, depth + 1)]


def _split_in_two(cluster: _Cluster, name: str) -> list[tuple[str, _Cluster]]:
    """Two capsules, cut where they take the least space (a configured `split = 2`)."""
    best = _best_cut(cluster, math.inf)
    if best is None:
        return [(name, cluster)]
    pieces = cluster.cut(*best)
    return list(zip(_split_names(name, pieces), pieces, strict=True))


def _split_names(base: str, pieces: tuple[_Cluster, _Cluster]) -> list[str]:
    """Names two halves of a link by where they sit from each other in the joint frame (x fwd, y left, z up at
    the zero posture)."""
    delta = pieces[1].vertices.mean(axis=0) - pieces[0].vertices.mean(axis=0)
    axis = int(np.argmax(np.abs(delta)))
    words = (("back", "front"), ("right", "left"), ("lower", "upper"))[axis]
    first, second = words if delta[axis] > 0 else words[::-1]
    return [f"{base}_{first}", f"{base}_{second}"]


def _link_name(link: str) -> str:
    return link[: -len("_link")] if link.endswith("_link") and len(link) > len("_link") else link


def _body_frames(model: pin.Model) -> dict[int, str]:
    """The body frame of each joint's child link (the BODY frame placed right after the joint's own frame)."""
    out = {}
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.parentJoint not in out:
            prev = model.frames[f.parentFrame]
            if prev.type == pin.FrameType.JOINT:
                out[f.parentJoint] = f.name
    return out


def _fit_group(joint: int, group: list[MeshPart], body_frame: str, options: FitOptions) -> list[FittedCapsule]:
    fitted = []
    for cluster in _merge_parts(group, options):
        largest = max(cluster.parts, key=lambda p: len(p.samples)).link  # samples follow surface area
        frame = body_frame if any(p.link == body_frame for p in cluster.parts) else largest
        for name, piece in _split(cluster, options, _link_name(largest)):
            cap = fit_trimmed(piece.capsule, piece.hull_points, piece.samples, options)
            fitted.append(FittedCapsule(name, frame, joint, cap, [p.link for p in cluster.parts],
                                        piece.vertices, piece.samples, piece.hull_volume))
    _set_coverage(fitted)
    return fitted


def _set_coverage(fitted: list[FittedCapsule]) -> None:
    """Coverage of each capsule's points by the group's capsules together: split halves overlap at the cut."""
    caps = [f.capsule for f in fitted]
    for fc in fitted:
        fc.coverage = _covered_fraction(fc.samples, caps)
        fc.vertex_coverage = _covered_fraction(fc.vertices, caps)
        fc.max_outside = float(max(0.0, np.min([c.outside(fc.vertices) for c in caps], axis=0).max()))


def fit_robot_capsules(robot: RobotModel, options: FitOptions, rng: np.random.Generator,
                       parts: list[MeshPart] | None = None) -> FitResult:
    """One capsule per link group (a moving body with its fixed children), more where one capsule is a poor
    fit, none for small bodies that the other capsules already cover (a link inside a compact ankle)."""
    parts = load_mesh_parts(robot, options, rng) if parts is None else parts
    body_frame = _body_frames(robot.model)
    groups: dict[int, list[MeshPart]] = {}
    for p in parts:
        groups.setdefault(p.joint, []).append(p)
    by_joint = {j: _fit_group(j, g, body_frame[j], options) for j, g in sorted(groups.items())}
    small = {j for j, g in groups.items() if hull(np.vstack([p.vertices for p in g]))[1] < options.min_volume}
    large = [c for j, caps in by_joint.items() if j not in small for c in caps]
    q_check = np.vstack([robot.q_d, sample_configurations(robot, options.skip_check_samples, rng)])
    skipped = []
    for j in sorted(small):
        group = SkippedGroup([p.link for p in groups[j]], hull(np.vstack([p.vertices for p in groups[j]]))[1])
        group.covered, group.max_outside = _coverage_by_others(robot, large, groups[j], q_check)
        if group.max_outside <= options.skip_tolerance:
            skipped.append(group)
            del by_joint[j]
    capsules = [c for caps in by_joint.values() for c in caps]
    names = [c.name for c in capsules]
    if len(set(names)) != len(names):
        raise ConfigError("capsule", f"fitted capsule names are not unique: {names}")
    return FitResult(capsules, skipped)


def fit_configured_capsules(robot: RobotModel, groups: list[CapsuleGroup], options: FitOptions,
                            rng: np.random.Generator, parts: list[MeshPart] | None = None) -> FitResult:
    """The capsules `capsule_fit.toml` lists; every other link is skipped (with how well the capsules cover it
    anyway in the report)."""
    model = robot.model
    parts = load_mesh_parts(robot, options, rng) if parts is None else parts
    by_link: dict[str, list[MeshPart]] = {}
    for p in parts:
        by_link.setdefault(p.link, []).append(p)

    def joint_of(link: str, key: str) -> int:
        if not model.existFrame(link):
            raise ConfigError(key, f"no link (frame) named {link!r} in the model", FIT_CONFIG)
        return int(model.frames[model.getFrameId(link)].parentJoint)

    capsules, claimed = [], set()
    for k, g in enumerate(groups):
        joint = joint_of(g.link, f"capsule[{k}].link")
        own = []
        for link in (g.link, *g.links):
            if joint_of(link, f"capsule[{k}].links") != joint:
                raise ConfigError(f"capsule[{k}].links", f"{link!r} moves relative to {g.link!r} (another joint): "
                                  "list it under `sweep` or give it its own capsule", FIT_CONFIG)
            own += by_link.get(link, [])
        swept = []
        for link in g.sweep:
            path = path_joints(model, joint, joint_of(link, f"capsule[{k}].sweep"))
            if not path:
                raise ConfigError(f"capsule[{k}].sweep", f"{link!r} is fixed to {g.link!r}: list it under `links`",
                                  FIT_CONFIG)
            if len(path) > 2:
                raise ConfigError(f"capsule[{k}].sweep", f"{link!r} is {len(path)} joints from {g.link!r} (at most 2)",
                                  FIT_CONFIG)
            swept += [_swept_part(robot, p, joint, options, rng) for p in by_link.get(link, [])]
        if not own and not swept:
            raise ConfigError(f"capsule[{k}]", f"no visual mesh on {', '.join((g.link, *g.links, *g.sweep))}",
                              FIT_CONFIG)
        claimed.update((g.link, *g.links, *g.sweep))
        cluster = _Cluster.of(own + [part for part, _ in swept])
        margin = max((m for _, m in swept), default=0.0)
        pieces = _split_in_two(cluster, g.name) if g.split == 2 else [(g.name, cluster)]
        fitted = []
        for name, piece in pieces:
            cap = fit_trimmed(piece.capsule, piece.hull_points, piece.samples, options)
            cap = Capsule(cap.p1, cap.p2, cap.radius + margin)  # the swept mesh between the sampled angles
            fitted.append(FittedCapsule(name, g.link, joint, cap, sorted({p.link for p in own}), piece.vertices,
                                        piece.samples, piece.hull_volume, swept=list(g.sweep)))
        _set_coverage(fitted)
        capsules += fitted
    unclaimed: dict[int, list[MeshPart]] = {}
    for p in parts:
        if p.link not in claimed:
            unclaimed.setdefault(p.joint, []).append(p)
    q_check = np.vstack([robot.q_d, sample_configurations(robot, options.skip_check_samples, rng)])
    skipped = []
    for _, group in sorted(unclaimed.items()):
        sg = SkippedGroup(sorted({p.link for p in group}), hull(np.vstack([p.vertices for p in group]))[1])
        sg.covered, sg.max_outside = _coverage_by_others(robot, capsules, group, q_check)
        skipped.append(sg)
    return FitResult(capsules, skipped)


def _joint_angle_index(model: pin.Model, joint: int) -> int:
    """Index of a 1-dof joint's angle in `q[7:]` (and in the limit arrays)."""
    if model.joints[joint].nq != 1:
        raise ConfigError("capsule.sweep", f"joint {model.names[joint]!r} is not a 1-dof joint", FIT_CONFIG)
    return model.joints[joint].idx_q - 7


def _swept_part(robot: RobotModel, part: MeshPart, joint: int, options: FitOptions,
                rng: np.random.Generator) -> tuple[MeshPart, float]:
    """A mesh moved over the whole range of the (at most two) joints between its body and `joint`'s, in the
    frame of `joint`: the hull at every grid pose, and a radius margin for the arcs between grid angles."""
    model = robot.model
    path = path_joints(model, joint, part.joint)
    index = [_joint_angle_index(model, j) for j in path]
    lo, hi = robot.limits.q_lower[index], robot.limits.q_upper[index]
    per_joint = min(round(options.sweep_max_poses ** (1.0 / len(path))),
                    math.ceil(float(np.max(hi - lo)) / math.radians(options.sweep_step_deg)) + 1)
    grids = [np.linspace(a, b, per_joint) for a, b in zip(lo, hi, strict=True)]
    angles = np.array(np.meshgrid(*grids, indexing="ij")).reshape(len(path), -1).T
    hull_points, _ = hull(part.vertices)
    hull_faces = ConvexHull(hull_points).simplices
    n_samples = max(len(part.samples) // len(angles), 4)
    data, q = model.createData(), robot.q_d.copy()
    vertices, faces, samples = [], [], []
    reach = np.zeros(len(path))  # farthest the mesh gets from each joint's origin
    for a in angles:
        q[7 + np.array(index)] = a
        pin.forwardKinematics(model, data, q)
        rel = data.oMi[joint].actInv(data.oMi[part.joint])
        faces.append(hull_faces + len(vertices) * len(hull_points))
        vertices.append(hull_points @ rel.rotation.T + rel.translation)
        pick = rng.choice(len(part.samples), n_samples, replace=False)
        samples.append(part.samples[pick] @ rel.rotation.T + rel.translation)
        world = hull_points @ data.oMi[part.joint].rotation.T + data.oMi[part.joint].translation
        for k, j in enumerate(path):
            reach[k] = max(reach[k], float(np.linalg.norm(world - data.oMi[j].translation, axis=1).max()))
    steps = (hi - lo) / max(per_joint - 1, 1)
    margin = float(np.sum(reach * (1.0 - np.cos(0.5 * steps))))
    swept = MeshPart(part.link, joint, np.vstack(vertices), np.vstack(faces), np.vstack(samples))
    return swept, margin


def _coverage_by_others(robot: RobotModel, others: list[FittedCapsule], group: list[MeshPart],
                        q: np.ndarray) -> tuple[float, float]:
    """Worst fraction of a link group's surface inside the other capsules, and worst protrusion (m), over `q`."""
    model, data = robot.model, robot.model.createData()
    caps = CapsuleSet(model, tuple(f.spec(model) for f in others), ())
    covered, worst = 1.0, 0.0
    for qs in q:
        pin.framesForwardKinematics(model, data, qs)
        a, b = caps.world_segments(data)
        pts = np.vstack([p.samples @ data.oMi[p.joint].rotation.T + data.oMi[p.joint].translation for p in group])
        out = (point_segment_distance(pts, a, b) - caps.radius[None]).min(axis=1)
        covered = min(covered, float(np.mean(out <= INSIDE_TOL)))
        worst = max(worst, float(out.max()))
    return covered, max(worst, 0.0)


def _covered_fraction(points: np.ndarray, capsules: list[Capsule]) -> float:
    out = np.min([c.outside(points) for c in capsules], axis=0)
    return float(np.mean(out <= INSIDE_TOL))

