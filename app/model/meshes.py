"""The robot's visual meshes, decimated: what the browser draws and what MuJoCo's camera renders.

Both render on the CPU (SwiftShader in the browser, llvmpipe for MuJoCo): the URDF's meshes (290k faces on G1)
took 116 ms per 320 x 240 frame in MuJoCo, too slow for a 15 Hz camera.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import trimesh


@dataclass(frozen=True)
class VisualMesh:
    name: str
    parent_joint: int  # Pinocchio joint the mesh moves with
    parent_frame: int  # Pinocchio frame (the URDF link) it is attached to
    placement: pin.SE3  # in the parent joint's frame
    vertices: np.ndarray  # V x 3, scaled, in the mesh's own frame
    faces: np.ndarray  # F x 3
    rgba: np.ndarray


def load_mesh(path: str, scale: np.ndarray, max_faces: int) -> trimesh.Trimesh:
    mesh = trimesh.load(path, force="mesh")
    mesh.apply_scale(scale)
    if len(mesh.faces) > max_faces:
        import fast_simplification

        reduction = 1.0 - max_faces / len(mesh.faces)
        v, f = fast_simplification.simplify(mesh.vertices, mesh.faces, target_reduction=reduction)
        mesh = trimesh.Trimesh(v, f, process=False)
    return mesh


def visual_meshes(robot, max_faces: int = 1500) -> list[VisualMesh]:
    """Every mesh of the URDF's visual geometry, decimated to `max_faces` faces each (made once per process)."""
    return _visual_meshes(robot.model, str(robot.urdf_path), str(robot.package_dir), max_faces)


@functools.lru_cache(maxsize=4)
def _visual_meshes(model, urdf_path: str, package_dir: str, max_faces: int) -> list[VisualMesh]:
    geom = pin.buildGeomFromUrdf(model, urdf_path, pin.GeometryType.VISUAL, package_dirs=[package_dir])
    out = []
    for obj in geom.geometryObjects:
        if not obj.meshPath:
            continue
        mesh = load_mesh(obj.meshPath, obj.meshScale, max_faces)
        out.append(VisualMesh(obj.name, obj.parentJoint, obj.parentFrame, obj.placement.copy(),
                              np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64),
                              np.asarray(obj.meshColor, dtype=float)))
    return out
