"""Collision capsules coloured by distance (green far, red at `d_s`) and the closest-point segments of the
pairs near activation. Two batched meshes (cylinders and end spheres): one message each per update."""

from __future__ import annotations

import numpy as np
import trimesh
import viser

from app.model.frames import wxyz_batch_from_rotations
from app.server.snapshot import CapsuleView

FAR = np.array([40, 200, 80])
NEAR = np.array([230, 40, 40])


def distance_colors(d: np.ndarray, d_s: float, d_far: float) -> np.ndarray:
    """Red at or under `d_s`, green from `d_far` on, linear between."""
    w = np.clip((d - d_s) / max(d_far - d_s, 1e-9), 0.0, 1.0)[:, None]
    return (NEAR + w * (FAR - NEAR)).astype(np.uint8)


def _axis_rotations(axis: np.ndarray) -> np.ndarray:
    """Rotations taking z onto each unit axis (N x 3)."""
    z = np.array([0.0, 0.0, 1.0])
    out = np.empty((len(axis), 3, 3))
    for k, a in enumerate(axis):
        c = float(z @ a)
        v = np.cross(z, a)
        s = np.linalg.norm(v)
        if s < 1e-9:
            out[k] = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
            continue
        K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]) / s
        theta = np.arctan2(s, c)
        out[k] = np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K
    return out


class CapsuleLayer:
    def __init__(self, server: viser.ViserServer, view: CapsuleView, root: str = "/capsules"):
        self.server = server
        n = len(view.radius)
        cyl = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=16)
        sph = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
        zeros, ident = np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self.cylinders = server.scene.add_batched_meshes_simple(
            f"{root}/cylinders", cyl.vertices, cyl.faces, ident, zeros, opacity=0.45, cast_shadow=False,
            receive_shadow=False)
        self.spheres = server.scene.add_batched_meshes_simple(
            f"{root}/spheres", sph.vertices, sph.faces, np.tile(ident, (2, 1)), np.zeros((2 * n, 3)), opacity=0.45,
            cast_shadow=False, receive_shadow=False)
        self.segments = server.scene.add_line_segments(
            f"{root}/closest", np.zeros((1, 2, 3)), colors=(230, 40, 40), thickness=3.0, thickness_units="screen")
        self.visible = True

    def set_visible(self, visible: bool) -> None:
        self.visible = visible
        for h in (self.cylinders, self.spheres, self.segments):
            h.visible = visible

    def update(self, view: CapsuleView, d_s: float, d_far: float) -> None:
        if not self.visible:
            return
        a, b, r = view.a, view.b, view.radius
        axis = b - a
        length = np.linalg.norm(axis, axis=1)
        unit = axis / np.maximum(length, 1e-9)[:, None]
        colors = distance_colors(view.capsule_min_distance(), d_s, d_far)
        self.cylinders.batched_positions = 0.5 * (a + b)
        self.cylinders.batched_wxyzs = wxyz_batch_from_rotations(_axis_rotations(unit))
        self.cylinders.batched_scales = np.column_stack([r, r, np.maximum(length, 1e-4)])
        self.cylinders.batched_colors = colors
        self.spheres.batched_positions = np.vstack([a, b])
        self.spheres.batched_scales = np.concatenate([r, r])
        self.spheres.batched_colors = np.vstack([colors, colors])
        if len(view.close):
            self.segments.points = np.stack([view.p_i, view.p_j], axis=1)
            self.segments.colors = np.repeat(distance_colors(view.d[view.close], d_s, d_far)[:, None], 2, axis=1)
        else:
            self.segments.points = np.zeros((1, 2, 3))
