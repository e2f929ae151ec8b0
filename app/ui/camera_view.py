"""The head camera in the browser: its frustum with the current view, and an image panel in the scene whose
desired-feature markers the operator drags.

The view is drawn from the snapshot's features (the board's corners as the camera sees them): the board, the
current points (green), the desired points (red rings) and the lines between. Dragging a marker moves that
point; with Shift the whole pattern moves, with Ctrl/Cmd it turns about its centroid, with Alt it scales.
Markers cannot leave the image (`margin_px` from its border).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import viser
from PIL import Image, ImageDraw

from app.config.robot import CameraConfig
from app.model.frames import wxyz_from_rotation


def render_view(camera: CameraConfig, s: np.ndarray | None, visible: np.ndarray | None, s_goal: np.ndarray | None,
                scale: int = 2, rendered: Image.Image | None = None, note: str = "") -> np.ndarray:
    """RGB image (H x W x 3) of what the camera sees of the board, with the desired points over it: over the
    simulator's rendered frame when there is one, else over the board drawn from the projected corners."""
    W, H = camera.width_px * scale, camera.height_px * scale
    img = rendered.convert("RGB").resize((W, H)) if rendered is not None else Image.new("RGB", (W, H), (28, 32, 40))
    draw = ImageDraw.Draw(img)
    if s is not None:
        uv = camera.to_pixels(s) * scale
        if rendered is None and (visible is None or np.all(visible)):
            draw.polygon([tuple(p) for p in uv], fill=(205, 205, 195), outline=(250, 250, 250))
        if s_goal is not None:
            goal = camera.to_pixels(s_goal) * scale
            for p, g in zip(uv, goal, strict=True):
                draw.line([tuple(p), tuple(g)], fill=(250, 200, 40), width=2)
        for p in uv:
            draw.ellipse([p[0] - 5, p[1] - 5, p[0] + 5, p[1] + 5], fill=(40, 190, 80))
        if visible is not None and not np.all(visible):
            draw.text((8, 8), note or "features lost: holding", fill=(240, 80, 80))
    if s_goal is not None:
        for g in camera.to_pixels(s_goal) * scale:
            draw.ellipse([g[0] - 8, g[1] - 8, g[0] + 8, g[1] + 8], outline=(230, 50, 50), width=3)
    return np.asarray(img)


def pattern_edit(start: np.ndarray, grab: int, uv0: np.ndarray, uv1: np.ndarray, modifier: str | None) -> np.ndarray:
    """The pattern (N x 2 pixels) after dragging point `grab` from `uv0` to `uv1` with `modifier`."""
    out = start.copy()
    if modifier is None:
        out[grab] = start[grab] + (uv1 - uv0)
        return out
    if modifier == "shift":
        return start + (uv1 - uv0)
    c = start.mean(axis=0)
    a, b = uv0 - c, uv1 - c
    if modifier == "cmd/ctrl":
        angle = np.arctan2(b[1], b[0]) - np.arctan2(a[1], a[0])
        R = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        return c + (start - c) @ R.T
    if modifier == "alt":
        ratio = np.linalg.norm(b) / max(np.linalg.norm(a), 1.0)
        return c + (start - c) * np.clip(ratio, 0.2, 5.0)
    return out


def clamp_to_image(uv: np.ndarray, camera: CameraConfig, margin_px: float) -> np.ndarray:
    """Keeps every point inside the image; a whole-pattern move stops at the border rather than deforming."""
    lo = np.array([margin_px, margin_px])
    hi = np.array([camera.width_px - margin_px, camera.height_px - margin_px])
    return np.clip(uv, lo, hi)


class CameraLayer:
    """Frustum at the head camera and the draggable image panel."""

    def __init__(self, server: viser.ViserServer, camera: CameraConfig, panel_position: np.ndarray,
                 panel_rotation: np.ndarray, on_goal: Callable[[int, np.ndarray, str], bool],
                 margin_px: float = 10.0, panel_width_m: float = 0.8,
                 title: str = "head camera: drag the red targets"):
        self.server = server
        self.camera = camera
        self.margin_px = margin_px
        self.on_goal = on_goal  # (client_id, desired points in pixels, drag phase) -> accepted
        self.width_m = panel_width_m
        self.height_m = panel_width_m * camera.height_px / camera.width_px
        image = render_view(camera, None, None, None)
        self.frustum = server.scene.add_camera_frustum(
            "/camera_frustum", fov=camera.vertical_fov, aspect=camera.width_px / camera.height_px, scale=0.12,
            image=image, format="jpeg", color=(240, 180, 40))
        self.panel_R = panel_rotation
        self.panel_t = panel_position
        self.panel = server.scene.add_image("/feature_panel", image, self.width_m, self.height_m, format="jpeg",
                                            position=panel_position, wxyz=wxyz_from_rotation(panel_rotation))
        server.scene.add_label("/feature_panel/title", title,
                               position=(-0.5 * self.width_m, -0.5 * self.height_m - 0.04, 0.0))
        self.markers: list[viser.IcosphereHandle] = []
        self._drags: dict[int, dict] = {}  # per browser: each drag starts from the goal it grabbed
        self.goal_px: np.ndarray | None = None

    def set_markers(self, n: int) -> None:
        while len(self.markers) < n:
            k = len(self.markers)
            m = self.server.scene.add_icosphere(f"/feature_panel/marker_{k}", radius=0.025, color=(230, 50, 50))
            m.on_drag("left")(self._drag_callback(k, None))
            for mod in ("shift", "cmd/ctrl", "alt"):
                m.on_drag("left", modifier=mod)(self._drag_callback(k, mod))
            self.markers.append(m)

    def _local_from_px(self, uv: np.ndarray) -> np.ndarray:
        x = (uv[:, 0] / self.camera.width_px - 0.5) * self.width_m
        y = (uv[:, 1] / self.camera.height_px - 0.5) * self.height_m
        return np.column_stack([x, y, np.full(len(uv), -0.02)])

    def _px_from_world(self, p: np.ndarray) -> np.ndarray:
        local = self.panel_R.T @ (np.asarray(p, dtype=float) - self.panel_t)
        return np.array([(local[0] / self.width_m + 0.5) * self.camera.width_px,
                         (local[1] / self.height_m + 0.5) * self.camera.height_px])

    def _drag_callback(self, k: int, modifier: str | None):
        async def callback(event: viser.SceneNodeDragEvent) -> None:
            if self.goal_px is None:
                return
            uv = self._px_from_world(event.end_position)
            drag = self._drags.get(event.client_id)
            if event.phase == "start" or drag is None:
                drag = {"start": self.goal_px.copy(), "uv0": self._px_from_world(event.start_position)}
            new = pattern_edit(drag["start"], k, drag["uv0"], uv, modifier)
            new = clamp_to_image(new, self.camera, self.margin_px)
            accepted = self.on_goal(event.client_id, new, event.phase)
            if event.phase == "end" or not accepted:
                self._drags.pop(event.client_id, None)
            else:
                self._drags[event.client_id] = drag

        return callback

    @property
    def dragging(self) -> bool:
        return bool(self._drags)

    def show_goal(self, goal_px: np.ndarray) -> None:
        self.goal_px = np.asarray(goal_px, dtype=float)
        self.set_markers(len(goal_px))
        for m, p in zip(self.markers, self._local_from_px(self.goal_px), strict=True):
            m.position = p

    def update_view(self, oMc, s, visible, s_goal, rendered: Image.Image | None = None, note: str = "") -> None:
        image = render_view(self.camera, s, visible, s_goal, rendered=rendered, note=note)
        self.frustum.position = oMc.translation
        self.frustum.wxyz = wxyz_from_rotation(oMc.rotation)
        self.frustum.image = image
        self.panel.image = image
