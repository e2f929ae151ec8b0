"""`orbit-teleop capsules ROBOT`: fit capsules to a robot's visual meshes and propose its collision pairs.

The controller keeps capsules apart, so each capsule must enclose its link's mesh (or the real links touch while
the constraint holds) without being fat (or the reachable workspace shrinks for nothing). Pairs are chosen by
sampling the joint ranges: a pair that never comes close costs QP rows for nothing, and a pair that overlaps by
construction (a link and its parent at their joint) could never be satisfied.

Which links get a capsule is chosen per robot in `robot_models/<robot>/capsule_fit.toml` (see `load_fit_config`):
a coarse model (one capsule per limb segment, none for the small links inside a hip, shoulder, waist or wrist)
keeps the controller's collision rows few. Without that file every link group gets a capsule.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import trimesh
from scipy.optimize import minimize
from scipy.spatial import ConvexHull, QhullError

from app.config.errors import ConfigError
from app.config.fields import Table, read_toml
from app.config.robot import CapsuleSpec
from app.model.capsules import CapsuleSet
from app.model.robot_model import RobotModel

INSIDE_TOL = 1e-6  # m: a point this close outside a capsule counts as enclosed (round-off of the fit)


@dataclass(frozen=True)
class FitOptions:
    """How tight the capsules are, and when a link group gets several capsules or none."""

    coverage: float = 1.0  # fraction of sampled surface points each capsule must enclose (< 1: see max_outside)
    max_outside: float = 0.0  # m: with coverage < 1, how far a mesh point may stick out of its capsule
    # A link group with a convex hull under `min_volume` (m^3) gets no capsule if the other capsules hold its
    # surface to within `skip_tolerance` (m) at q_d and in `skip_check_samples` random postures.
    min_volume: float = 1.5e-4
    skip_tolerance: float = 0.003
    skip_check_samples: int = 50
    merge_ratio: float = 1.0  # merge two parts of a link group if one capsule is at most this much bigger than two
    split_gain: float = 0.15  # split a part in two capsules if their union takes this fraction less space
    split_min_volume: float = 5e-3  # m^3 (convex hull): only parts this large are considered for a split
    split_depth: int = 2  # at most 2**split_depth capsules per part
    surface_density: float = 2e4  # surface samples per m^2 of mesh
    max_edge: float = 0.02  # m: longer mesh edges are subdivided before fitting
    min_surface_samples: int = 300
    max_surface_samples: int = 6000
    sweep_step_deg: float = 2.5  # joint angle step when a mesh is swept over the joints to its capsule's body
    sweep_max_poses: int = 2500


FIT_CONFIG = "capsule_fit.toml"


@dataclass(frozen=True)
class CapsuleGroup:
    """One entry of `capsule_fit.toml`: a capsule attached to the body frame `link`, enclosing the meshes of
    `link` and `links` (fixed children: the same joint) and of `sweep` (links one or two joints away, enclosed
    over those joints' whole range: a wrist roll link around its forearm's axis). `split = 2`: two capsules."""

    name: str
    link: str
    links: tuple[str, ...] = ()
    sweep: tuple[str, ...] = ()
    split: int = 1


def load_fit_config(path: Path) -> list[CapsuleGroup]:
    """Read a `capsule_fit.toml`: ``[[capsule]]`` tables with `name`, `link` and optional `links`, `sweep`,
    `split`. Links of the URDF that no entry names get no capsule."""
    source = str(path)
    t = Table(read_toml(path), source=source)
    groups = []
    for ct in t.tables("capsule"):

        def names(key: str, ct: Table = ct) -> tuple[str, ...]:
            value = ct.raw(key, [])
            if not (isinstance(value, list) and all(isinstance(x, str) for x in value)):
                raise ct.error(key, f"expected a list of link names, got {value!r}")
            return tuple(value)

        group = CapsuleGroup(ct.str("name"), ct.str("link"), names("links"), names("sweep"), ct.int("split", 1, 1))
        if group.split > 2:
            raise ct.error("split", f"1 or 2 capsules, got {group.split}")
        ct.finish()
        groups.append(group)
    t.finish()
    if not groups:
        raise ConfigError("capsule", "no [[capsule]] entries", source)
    seen_names, seen_links = set(), set()
    for k, g in enumerate(groups):
        if g.name in seen_names:
            raise ConfigError(f"capsule[{k}].name", f"{g.name!r} is used twice", source)
        seen_names.add(g.name)
        for link in (g.link, *g.links, *g.sweep):
            if link in seen_links:
                raise ConfigError(f"capsule[{k}]", f"link {link!r} is enclosed by two entries", source)
            seen_links.add(link)
    return groups


@dataclass
class Capsule:
    """Segment p1-p2 swept by a sphere of `radius`, in whatever frame its points are in."""

    p1: np.ndarray
    p2: np.ndarray
    radius: float

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.p2 - self.p1))

    @property
    def volume(self) -> float:
        return capsule_volume(self.radius, self.length)

    def outside(self, points: np.ndarray) -> np.ndarray:
        """Distance of each point outside the capsule (negative inside)."""
        return point_segment_distance(points, self.p1[None], self.p2[None])[:, 0] - self.radius


@dataclass
class MeshPart:
    """One visual geometry of the URDF, expressed in the frame of its joint so parts on one joint can merge."""

    link: str  # the frame (link) the geometry is attached to
    joint: int
    vertices: np.ndarray  # N x 3, joint frame
    faces: np.ndarray  # F x 3 vertex indices
    samples: np.ndarray  # M x 3 area-weighted surface samples, joint frame


@dataclass
class FittedCapsule:
    """A fitted capsule with the mesh points it stands for and how well it encloses them."""

    name: str
    frame: str
    joint: int
    capsule: Capsule  # joint frame
    parts: list[str]
    vertices: np.ndarray
    samples: np.ndarray
    hull_volume: float
    coverage: float = 1.0  # fraction of surface samples inside the capsules of its link group
    vertex_coverage: float = 1.0
    max_outside: float = 0.0  # m
    swept: list[str] = field(default_factory=list)  # links enclosed over the range of the joints in between

    @property
    def volume_ratio(self) -> float:
        return self.capsule.volume / self.hull_volume if self.hull_volume > 0 else math.inf

    def spec(self, model: pin.Model, digits: int = 5) -> CapsuleSpec:
        """The capsule in its frame, rounded for the file; the radius is rounded up to stay conservative."""
        placement = model.frames[model.getFrameId(self.frame)].placement
        p1 = placement.actInv(self.capsule.p1)
        p2 = placement.actInv(self.capsule.p2)
        step = 10.0**-digits
        radius = math.ceil(self.capsule.radius / step + 1.0) * step  # +1 step covers the end points' rounding
        return CapsuleSpec(self.name, self.frame, np.round(p1, digits), np.round(p2, digits), round(radius, digits))


@dataclass
class SkippedGroup:
    """A small link group left without a capsule, and how well the other capsules cover it anyway."""

    links: list[str]
    hull_volume: float
    covered: float = 0.0  # worst fraction of its surface inside the other capsules, over q_d and samples
    max_outside: float = 0.0  # m, worst protrusion of its surface out of every other capsule


@dataclass
class PairReport:
    """Sampled self-distances of every capsule pair on different bodies, and what was decided for each."""

    names: list[tuple[str, str]]
    index: np.ndarray  # P x 2 capsule indices
    min_d: np.ndarray  # minimum over the samples (and local descent), m
    max_d: np.ndarray
    at_q_d: np.ndarray
    kind: list[str]  # "kept", "adjacent", "far"
    chain: np.ndarray  # joints between the two bodies along the kinematic tree
    neighbours: np.ndarray  # bodies next to each other in the tree of capsule bodies
    reason: list[str]  # why adjacent: "neighbours" (touch at q_d or in every sample), "always close"; else ""
    refined: int = 0  # pairs brought under the threshold by local descent only
    same_body: int = 0
    samples: int = 0

    def select(self, kind: str) -> list[int]:
        return [k for k, x in enumerate(self.kind) if x == kind]


@dataclass
class FitResult:
    capsules: list[FittedCapsule]
    skipped: list[SkippedGroup]
    pairs: PairReport | None = None
    timings: dict[str, float] = field(default_factory=dict)


def capsule_volume(radius: float, length: float) -> float:
    return math.pi * radius * radius * length + 4.0 / 3.0 * math.pi * radius**3


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances (M x K) from M points to K segments a-b."""
    ab = b - a  # K x 3
    ap = points[:, None, :] - a[None, :, :]  # M x K x 3
    denom = np.maximum(np.einsum("kj,kj->k", ab, ab), 1e-18)
    t = np.clip(np.einsum("mkj,kj->mk", ap, ab) / denom, 0.0, 1.0)
    return np.linalg.norm(ap - t[..., None] * ab[None], axis=2)


# ---------------------------------------------------------------------------------------------------------------
# Meshes


def _geometry_mesh(geom_object: pin.GeometryObject) -> trimesh.Trimesh:
    """The geometry as a triangle mesh in its own frame (URDF primitives are meshed; files get their scale)."""
    g = geom_object.geometry
    if isinstance(g, coal.Box):
        return trimesh.creation.box(extents=2.0 * np.asarray(g.halfSide))
    if isinstance(g, coal.Cylinder):
        return trimesh.creation.cylinder(radius=g.radius, height=2.0 * g.halfLength, sections=32)
    if isinstance(g, coal.Sphere):
        return trimesh.creation.icosphere(subdivisions=2, radius=g.radius)
    if isinstance(g, coal.Capsule):
        return trimesh.creation.capsule(height=2.0 * g.halfLength, radius=g.radius)
    mesh = trimesh.load(geom_object.meshPath, force="mesh")
    scale = np.eye(4)
    scale[:3, :3] = np.diag(np.asarray(geom_object.meshScale, dtype=float))
    mesh.apply_transform(scale)
    return mesh


def load_mesh_parts(robot: RobotModel, options: FitOptions, rng: np.random.Generator) -> list[MeshPart]:
    """Every visual geometry of the URDF as vertices and surface samples in the frame of its joint."""
    geom = pin.buildGeomFromUrdf(
        robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL, package_dirs=[str(robot.package_dir)]
    )
    parts = []
    for go in geom.geometryObjects:
        mesh = _geometry_mesh(go)
        mesh.apply_transform(go.placement.homogeneous)  # geometry placement is relative to the parent joint
        # Short edges, so that the faces a split plane crosses (given to both sides) barely reach past it.
        vertices, faces = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, options.max_edge)
        mesh = trimesh.Trimesh(vertices, faces, process=False)
        n = int(np.clip(mesh.area * options.surface_density, options.min_surface_samples,
                        options.max_surface_samples))
        samples, _ = trimesh.sample.sample_surface(mesh, n, seed=int(rng.integers(2**31)))
        parts.append(
            MeshPart(
                link=robot.model.frames[go.parentFrame].name,
                joint=int(go.parentJoint),
                vertices=np.asarray(mesh.vertices, dtype=float),
                faces=np.asarray(mesh.faces, dtype=int),
                samples=np.asarray(samples, dtype=float),
            )
        )
    return parts


def hull(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Convex hull vertices and volume: a convex capsule encloses a mesh iff it encloses these vertices."""
    try:
        h = ConvexHull(points)
    except QhullError:  # flat or degenerate: every point is a candidate extreme point
        return points, 0.0
    return points[h.vertices], float(h.volume)


# ---------------------------------------------------------------------------------------------------------------
# Fitting one capsule


def _perpendicular_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w1, w2 = _perpendicular_bases(u[None, :])
    return w1[0], w2[0]


def _enclosing_along(points: np.ndarray, u: np.ndarray, c: np.ndarray, extra: float) -> tuple[float, float, float]:
    """Shortest capsule with axis (c, u) and radius max radial distance + `extra` that encloses all points:
    (radius, t0, t1), the segment being c + t u for t in [t0, t1].

    A point at axial t and radial rho < r is inside iff the segment reaches t - sqrt(r^2 - rho^2) on one side or
    t + sqrt(r^2 - rho^2) on the other, so both segment ends follow in closed form.
    """
    d = points - c
    t = d @ u
    rho2 = np.maximum(np.einsum("ij,ij->i", d, d) - t * t, 0.0)
    r = math.sqrt(float(rho2.max())) + abs(extra)
    s = np.sqrt(np.maximum(r * r - rho2, 0.0))
    t0, t1 = float(np.min(t + s)), float(np.max(t - s))
    if t1 < t0:  # a sphere is enough
        t0 = t1 = 0.5 * (t0 + t1)
    return r, t0, t1


def _sphere_directions(n: int) -> np.ndarray:
    """About uniformly spread unit vectors on a hemisphere (an axis and its opposite are the same axis)."""
    i = np.arange(n) + 0.5
    z = i / n
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    rxy = np.sqrt(1.0 - z * z)
    return np.column_stack([rxy * np.cos(phi), rxy * np.sin(phi), z])


def _perpendicular_bases(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to each row of u (D x 3), and to each other."""
    helper = np.where(np.abs(u[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    w1 = np.cross(u, helper)
    w1 /= np.linalg.norm(w1, axis=1, keepdims=True)
    return w1, np.cross(u, w1)


def _coarse_axes(points: np.ndarray, n_directions: int) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Capsule volume over a spread of axis directions (vectorized), each with a near-minimal enclosing circle
    of the projected points as axis offset and the best of a few radii: the start points for the polish.

    Returns (u, c, r) for the directions sorted by volume.
    """
    m = points.mean(axis=0)
    p = points - m
    _, vecs = np.linalg.eigh(np.cov(p.T))
    u = np.vstack([vecs.T[::-1], _sphere_directions(n_directions)])
    w1, w2 = _perpendicular_bases(u)
    x, y, t = w1 @ p.T, w2 @ p.T, u @ p.T  # D x N
    # Badoiu-Clarkson: step towards the farthest point; converges to the minimal enclosing circle's centre.
    cx = 0.5 * (x.max(axis=1) + x.min(axis=1))
    cy = 0.5 * (y.max(axis=1) + y.min(axis=1))
    rows = np.arange(len(u))
    for k in range(40):
        far = np.argmax((x - cx[:, None]) ** 2 + (y - cy[:, None]) ** 2, axis=1)
        cx += (x[rows, far] - cx) / (k + 2)
        cy += (y[rows, far] - cy) / (k + 2)
    rho2 = (x - cx[:, None]) ** 2 + (y - cy[:, None]) ** 2
    rmax = np.sqrt(rho2.max(axis=1))
    best_v, best_r = np.full(len(u), np.inf), rmax.copy()
    for f in (0.0, 0.03, 0.08, 0.15, 0.25, 0.4, 0.6):
        r = rmax * (1.0 + f)
        s = np.sqrt(np.maximum(r[:, None] ** 2 - rho2, 0.0))
        length = np.maximum((t - s).max(axis=1) - (t + s).min(axis=1), 0.0)
        v = np.pi * r * r * length + 4.0 / 3.0 * np.pi * r**3
        better = v < best_v
        best_v[better], best_r[better] = v[better], r[better]
    order = np.argsort(best_v)
    return [(u[k], m + cx[k] * w1[k] + cy[k] * w2[k], float(best_r[k])) for k in order]


def fit_enclosing(points: np.ndarray, n_directions: int = 300, polish: int = 3) -> Capsule:
    """Smallest-volume capsule enclosing all `points` (pass hull vertices).

    A coarse search over axis directions avoids the local minima a local optimizer alone falls into (mirror
    links would get different capsules); the best few are polished with Nelder-Mead over the axis direction,
    its offset and the radius. The segment ends follow in closed form.
    """
    scale = float(np.ptp(points, axis=0).max())
    best, best_volume = None, math.inf
    for u0, c0, r0 in _coarse_axes(points, n_directions)[: max(polish, 1)]:
        w1, w2 = _perpendicular_basis(u0)
        rho_max = _enclosing_along(points, u0, c0, 0.0)[0]

        def axis_of(x, u0=u0, c0=c0, w1=w1, w2=w2):
            u = u0 + x[0] * w1 + x[1] * w2
            return u / math.sqrt(float(u @ u)), c0 + scale * (x[2] * w1 + x[3] * w2)

        def volume(x, axis_of=axis_of):
            u, c = axis_of(x)
            r, t0, t1 = _enclosing_along(points, u, c, scale * x[4] * x[4])
            return capsule_volume(r, t1 - t0)

        x0 = np.array([0.0, 0.0, 0.0, 0.0, math.sqrt(max(r0 - rho_max, 0.0) / scale) + 1e-3])
        if polish > 0:
            simplex = np.vstack([x0, x0 + np.diag([0.03, 0.03, 0.01, 0.01, 0.05])])
            res = minimize(volume, x0, method="Nelder-Mead",
                           options={"initial_simplex": simplex, "xatol": 1e-6, "fatol": 1e-12, "maxiter": 1000})
            x_best, v_best = res.x, float(res.fun)
        else:
            x_best, v_best = x0, volume(x0)
        if v_best < best_volume:
            u, c = axis_of(x_best)
            r, t0, t1 = _enclosing_along(points, u, c, scale * x_best[4] * x_best[4])
            best, best_volume = Capsule(c + t0 * u, c + t1 * u, r), v_best
    return best


def fit_trimmed(start: Capsule, hull_points: np.ndarray, samples: np.ndarray, options: FitOptions) -> Capsule:
    """Shrink an enclosing capsule so it still holds `coverage` of the surface samples and no hull vertex is more
    than `max_outside` out: a few protruding points (a connector, a screw head) must not set the radius."""
    if options.max_outside <= 0.0 or options.coverage >= 1.0:
        return start
    u0 = (start.p2 - start.p1) / max(start.length, 1e-12)
    if start.length < 1e-9:
        u0 = np.array([0.0, 0.0, 1.0])
    w1, w2 = _perpendicular_basis(u0)
    c0 = 0.5 * (start.p1 + start.p2)
    half = 0.5 * start.length
    allowed_out = math.floor((1.0 - options.coverage) * len(samples))

    def build(x):
        u = u0 + x[0] * w1 + x[1] * w2
        u = u / np.linalg.norm(u)
        c = c0 + x[2] * w1 + x[3] * w2
        lo, hi = sorted((x[5], x[6]))
        return Capsule(c + lo * u, c + hi * u, abs(x[4]))

    def cost(x):
        cap = build(x)
        worst = float(np.max(cap.outside(hull_points)))
        n_out = int(np.count_nonzero(cap.outside(samples) > INSIDE_TOL))
        if worst > options.max_outside or n_out > allowed_out:
            return start.volume * (2.0 + worst + n_out / len(samples))
        return cap.volume

    x0 = np.array([0.0, 0.0, 0.0, 0.0, start.radius, -half, half])
    steps = np.array([0.05, 0.05, 0.005, 0.005, 0.1 * start.radius, 0.1 * half + 0.002, 0.1 * half + 0.002])
    simplex = np.vstack([x0, x0 + np.diag(steps)])
    res = minimize(cost, x0, method="Nelder-Mead",
                   options={"initial_simplex": simplex, "xatol": 1e-5, "fatol": 1e-12, "maxiter": 1200})
    cap = build(res.x)
    return cap if cost(res.x) < start.volume else start


# ---------------------------------------------------------------------------------------------------------------
# Fitting a robot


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
            path = _path_joints(model, joint, joint_of(link, f"capsule[{k}].sweep"))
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
    path = _path_joints(model, joint, part.joint)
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


# ---------------------------------------------------------------------------------------------------------------
# Collision pairs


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


def _path_joints(model: pin.Model, a: int, b: int) -> list[int]:
    """The joints whose motion changes the relative placement of the bodies of joints a and b: those on the
    tree path between them, the common ancestor excluded."""
    pa, pb = _ancestors(model, a), _ancestors(model, b)
    common = next(j for j in pa if j in pb)
    return pa[: pa.index(common)] + pb[: pb.index(common)]


def _path_bodies(model: pin.Model, a: int, b: int) -> set[int]:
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
    chain = np.array([len(_path_joints(model, joints[i], joints[j])) for i, j in index], dtype=int)
    neighbours = np.array([not (_path_bodies(model, joints[i], joints[j]) & bodies) for i, j in index], dtype=bool)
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


# ---------------------------------------------------------------------------------------------------------------
# Output


def _f(x: float, digits: int = 5) -> str:
    """A TOML float (always with a decimal point or exponent)."""
    return repr(float(round(float(x), digits)))


def _s(x: str) -> str:
    return json.dumps(x)


def to_toml(result: FitResult, model: pin.Model, command: str, settings: dict[str, float]) -> str:
    """The capsule file read by `app.config.robot._load_capsules`, with the fit and sampling report."""
    pairs = result.pairs
    kept, adjacent = pairs.select("kept"), pairs.select("adjacent")
    lines = [
        "# Capsule model and self-collision pairs, generated from the URDF's visual meshes. Regenerate with the",
        "# command below rather than editing by hand; `report` records how well the capsules fit and why each",
        "# pair is listed.",
        f"generated_by = {_s(command)}",
        "",
        "# Pairs the controller keeps apart: on different bodies, not adjacent, and closer than the threshold",
        "# somewhere in range.",
        "pairs = [",
        *[f"  [{_s(pairs.names[k][0])}, {_s(pairs.names[k][1])}]," for k in kept],
        "]",
        "# Not constrained: bodies next to each other in the tree of capsule bodies (only capsule-less links in",
        "# between) that touch (closer than d_s) at q_d or in every sample, and pairs closer than the threshold in",
        "# every sample: in contact by construction.",
        "adjacent_pairs = [",
        *[f"  [{_s(pairs.names[k][0])}, {_s(pairs.names[k][1])}]," for k in adjacent],
        "]",
        "",
        "[report]",
        *[f"{key} = {_f(value, 6) if isinstance(value, float) else value}" for key, value in settings.items()],
        f"candidate_pairs = {len(pairs.names)}",
        f"same_body_pairs = {pairs.same_body}",
        f"kept_pairs = {len(kept)}",
        f"adjacent_pairs = {len(adjacent)}",
        f"adjacent_neighbours = {sum(pairs.reason[k] == 'neighbours' for k in adjacent)}",
        f"adjacent_always_close = {sum(pairs.reason[k] == 'always close' for k in adjacent)}",
        f"far_pairs = {len(pairs.select('far'))}",
        f"refined_pairs = {pairs.refined}",
    ]
    if kept:
        k_min = min(kept, key=lambda k: pairs.at_q_d[k])
        lines += [f"min_distance_at_q_d_m = {_f(pairs.at_q_d[k_min])}",
                  f"closest_pair_at_q_d = {_s('/'.join(pairs.names[k_min]))}"]
    lines.append(f"min_mesh_coverage = {_f(min(c.coverage for c in result.capsules), 4)}")
    lines.append("skipped_links = [" + ", ".join(_s("+".join(g.links)) for g in result.skipped) + "]")
    lines += ["", "[report.capsules]"]
    for c in result.capsules:
        lines.append(
            f"{c.name} = {{ coverage = {_f(c.coverage, 4)}, vertex_coverage = {_f(c.vertex_coverage, 4)}, "
            f"max_outside_m = {_f(c.max_outside)}, volume_over_hull = {_f(c.volume_ratio, 3)}, "
            f"parts = [{', '.join(_s(p) for p in c.parts)}]"
            + (f", swept = [{', '.join(_s(p) for p in c.swept)}]" if c.swept else "") + " }"
        )
    lines += ["", "# Links without a capsule: at worst, how much of their surface the other capsules hold.",
              "[report.skipped]"]
    for g in result.skipped:
        lines.append(f"{_s('+'.join(g.links))} = {{ hull_volume_m3 = {_f(g.hull_volume, 7)}, "
                     f"covered_by_other_capsules = {_f(g.covered, 3)}, max_outside_m = {_f(g.max_outside)} }}")
    lines += ["", "# Per listed pair: minimum distance found in range and distance at q_d, m.", "[report.pairs]"]
    for k in kept:
        lines.append(f"{_s('/'.join(pairs.names[k]))} = {{ min_m = {_f(pairs.min_d[k])}, "
                     f"at_q_d_m = {_f(pairs.at_q_d[k])} }}")
    lines += ["", "# Per adjacent pair: why, joints between the two bodies, smallest and largest distance found, m.",
              "[report.adjacent]"]
    for k in adjacent:
        lines.append(f"{_s('/'.join(pairs.names[k]))} = {{ reason = {_s(pairs.reason[k])}, "
                     f"joints_between = {int(pairs.chain[k])}, min_m = {_f(pairs.min_d[k])}, "
                     f"max_m = {_f(pairs.max_d[k])} }}")
    for c in result.capsules:
        spec = c.spec(model)
        lines += [
            "",
            "[[capsule]]",
            f"name = {_s(spec.name)}",
            f"frame = {_s(spec.frame)}",
            f"p1 = [{', '.join(_f(x) for x in spec.p1)}]",
            f"p2 = [{', '.join(_f(x) for x in spec.p2)}]",
            f"radius = {_f(spec.radius)}",
            f"mesh_coverage = {_f(c.coverage, 4)}",
        ]
    return "\n".join(lines) + "\n"


def format_report(result: FitResult, robot: RobotModel, threshold: float, d_s: float) -> str:
    """What a person checks before committing the file."""
    model = robot.model
    out = [f"{robot.config.name}: {len(result.capsules)} capsules"]
    out.append(f"  {'capsule':24s} {'frame':26s} {'radius':>7s} {'length':>7s} {'cover':>6s} {'vert':>6s} "
               f"{'out mm':>6s} {'V/hull':>6s}")
    for c in result.capsules:
        spec = c.spec(model)
        out.append(f"  {c.name:24s} {c.frame:26s} {spec.radius:7.4f} {np.linalg.norm(spec.p2 - spec.p1):7.4f} "
                   f"{c.coverage:6.3f} {c.vertex_coverage:6.3f} {1e3 * c.max_outside:6.1f} {c.volume_ratio:6.2f}"
                   + (f"  (+ swept {', '.join(c.swept)})" if c.swept else ""))
    for g in result.skipped:
        out.append(f"  skipped {'+'.join(g.links)}: hull {1e6 * g.hull_volume:.0f} cm^3, at least "
                   f"{100 * g.covered:.0f}% inside other capsules, at most {1e3 * g.max_outside:.1f} mm out")
    p = result.pairs
    if p is not None:
        kept = p.select("kept")
        adjacent = p.select("adjacent")
        touching = [k for k in adjacent if p.reason[k] == "neighbours"]
        out.append(f"  pairs: {len(p.names)} sampled over {p.samples} configurations ({p.same_body} same-body "
                   f"pairs not sampled): {len(kept)} kept (closer than {threshold:.3f} m, {p.refined} found by "
                   f"local descent), {len(adjacent)} adjacent ({len(touching)} neighbours touching at q_d or "
                   f"in every sample, {len(adjacent) - len(touching)} others always within the threshold), "
                   f"{len(p.select('far'))} far")
        out.append("  adjacent: " + ", ".join('/'.join(p.names[k]) for k in adjacent))
        structural = [k for k in adjacent if not p.neighbours[k]]
        if structural:
            out.append(f"  note: {len(structural)} adjacent pairs are not neighbours in the capsule tree (always "
                       "within the threshold, not constrained): " + ", ".join('/'.join(p.names[k]) for k in structural))
        if kept:
            order = sorted(kept, key=lambda k: p.at_q_d[k])
            out.append(f"  min distance at q_d over listed pairs: {p.at_q_d[order[0]]:.4f} m "
                       f"({'/'.join(p.names[order[0]])}); next: " + ", ".join(
                           f"{'/'.join(p.names[k])} {p.at_q_d[k]:.4f} m" for k in order[1:4]))
            bad = [k for k in order if p.at_q_d[k] <= d_s]
            for k in bad:
                out.append(f"  ERROR: {'/'.join(p.names[k])} is {p.at_q_d[k]:.4f} m apart at q_d, not more than "
                           f"d_s = {d_s} m: change q_d in robot.toml or the capsules")
    out.append("  times: " + ", ".join(f"{k} {v:.1f} s" for k, v in result.timings.items()))
    return "\n".join(out)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="orbit-teleop capsules", description=__doc__.splitlines()[0])
    ap.add_argument("robot", help="robot name (robot_models/<robot>) or directory")
    ap.add_argument("--samples", type=int, default=2000, help="random configurations for the pair search")
    ap.add_argument("--threshold", type=float, default=0.05, help="m: keep pairs that come closer than this")
    ap.add_argument("--d-s", type=float, default=0.03,
                    help="m: safety distance: capsule-tree neighbours closer than this at q_d or in every sample "
                    "are adjacent (not listed); every listed pair must be farther at q_d")
    ap.add_argument("--coverage", type=float, default=FitOptions.coverage,
                    help="fraction of surface samples each capsule must enclose (default 1: every vertex)")
    ap.add_argument("--max-outside", type=float, default=FitOptions.max_outside,
                    help="m: with --coverage < 1, how far a mesh point may stick out of its capsule")
    ap.add_argument("--config", type=Path, default=None,
                    help=f"which links get capsules (default robot_models/<robot>/{FIT_CONFIG} if it exists)")
    ap.add_argument("--all-links", action="store_true",
                    help=f"ignore {FIT_CONFIG}: a capsule for every link group that is not small")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="default robot_models/<robot>/capsules.toml")
    ap.add_argument("--dry-run", action="store_true", help="print the report, write nothing")
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser().parse_args(argv)
    if args.samples < 1 or args.threshold <= 0.0 or args.d_s < 0.0:
        print("capsules: --samples must be >= 1, --threshold > 0 and --d-s >= 0", file=sys.stderr)
        return 2
    try:
        robot = RobotModel.load(args.robot)
    except ConfigError as e:
        print(f"capsules: {e}", file=sys.stderr)
        return 2
    config_path = args.config if args.config is not None else robot.config.directory / FIT_CONFIG
    groups = None
    if not args.all_links and (args.config is not None or config_path.is_file()):
        try:
            groups = load_fit_config(config_path)
        except ConfigError as e:
            print(f"capsules: {e}", file=sys.stderr)
            return 2
    options = FitOptions(coverage=args.coverage, max_outside=args.max_outside)
    rng = np.random.default_rng(args.seed)
    timings = {}
    t0 = time.perf_counter()
    parts = load_mesh_parts(robot, options, rng)
    timings["meshes"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    try:
        if groups is None:
            result = fit_robot_capsules(robot, options, rng, parts)
        else:
            result = fit_configured_capsules(robot, groups, options, rng, parts)
    except ConfigError as e:
        print(f"capsules: {e}", file=sys.stderr)
        return 2
    timings["fit"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    result.pairs = propose_pairs(robot, result.capsules, args.samples, args.threshold, rng, d_s=args.d_s)
    timings["pairs"] = time.perf_counter() - t0
    result.timings = timings
    print(format_report(result, robot, args.threshold, args.d_s))
    p = result.pairs
    too_close = [k for k in p.select("kept") if p.at_q_d[k] <= args.d_s]
    if too_close:
        print(f"capsules: {len(too_close)} listed pairs are within d_s = {args.d_s} m at q_d; nothing written",
              file=sys.stderr)
        return 1
    if not args.dry_run:
        out = args.out if args.out is not None else robot.config.directory / "capsules.toml"
        settings = {"config": _s(config_path.name if groups is not None else "none (every link group)"),
                    "samples": args.samples, "seed": args.seed, "threshold_m": float(args.threshold),
                    "d_s_m": float(args.d_s), "coverage_target": float(args.coverage),
                    "max_outside_m": float(args.max_outside)}
        command = "orbit-teleop capsules " + shlex.join(argv)
        out.write_text(to_toml(result, robot.model, command, settings))
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
