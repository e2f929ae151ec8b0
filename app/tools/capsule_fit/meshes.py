"""The robot's visual meshes as the fit sees them: each URDF geometry as vertices and surface samples in the frame
of its joint (so parts on one joint can share a capsule), and their convex hulls (a convex capsule encloses a mesh
iff it encloses the hull's vertices)."""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin
import trimesh
from scipy.spatial import ConvexHull, QhullError

from app.model.robot_model import RobotModel
from app.tools.capsule_fit.options import FitOptions


@dataclass
class MeshPart:
    """One visual geometry of the URDF, expressed in the frame of its joint so parts on one joint can merge."""

    link: str  # the frame (link) the geometry is attached to
    joint: int
    vertices: np.ndarray  # N x 3, joint frame
    faces: np.ndarray  # F x 3 vertex indices
    samples: np.ndarray  # M x 3 area-weighted surface samples, joint frame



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

