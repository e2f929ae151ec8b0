"""The head camera in the browser: each browser's view of it, pinned to a corner of its screen, whose desired-point
markers the operator drags.

The view is drawn from the snapshot's features (the board's corners as the camera sees them): the board, the
current points (green), the desired points (red rings) and the lines between. It is a scene image that follows the
browser's own camera, so it faces the operator from any viewpoint (and after viser's Reset View), at about 1.5
screen pixels per image pixel. A plain drag aims the view: the pattern moves as the camera would see it after the
robot turns (`app.ui.views`), a view the robot can take. Shift-drag moves one point alone, Ctrl/Cmd-drag turns the
view about the optical axis, Alt-drag scales the pattern (no view the robot can take: it cannot approach the
board). Markers cannot leave the image (`margin_px` from its border).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import viser
from PIL import Image, ImageDraw

from app.config.robot import CameraConfig
from app.ui import views

MODIFIERS = (None, "shift", "cmd/ctrl", "alt")
DRAG_HELP = "drag: aim · Shift: one point · Ctrl: turn · Alt: scale"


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


@dataclass
class ViewGeometry:
    """What a drag needs to keep the pattern a view the robot can take: the camera, the centre of mass, the board,
    and the turn whose view is nearest to the pattern the drag started from (`R_ref`)."""

    oMc: pin.SE3
    com: np.ndarray
    corners: np.ndarray
    camera: CameraConfig
    R_ref: np.ndarray

    @classmethod
    def nearest(cls, oMc, com, corners, camera, goal_px: np.ndarray) -> ViewGeometry:
        R, _ = views.nearest_view(oMc, com, corners, camera, goal_px)
        return cls(oMc, com, corners, camera, R)


def pattern_edit(start: np.ndarray, grab: int, uv0: np.ndarray, uv1: np.ndarray, modifier: str | None,
                 view: ViewGeometry | None = None) -> np.ndarray:
    """The pattern (N x 2 pixels) after dragging point `grab` from `uv0` to `uv1` with `modifier`. Without `view`
    (no geometry at hand) a plain drag translates the pattern and Ctrl turns it about its centroid."""
    d = uv1 - uv0
    if modifier == "shift":
        out = start.copy()
        out[grab] = start[grab] + d
        return out
    c = start.mean(axis=0)
    a, b = uv0 - c, uv1 - c
    if modifier is None:
        if view is None:
            return start + d
        R = views.panned_view(view.oMc, view.com, view.corners, view.camera, view.R_ref, grab, start[grab] + d)
        return views.view_px(view.oMc, view.com, R, view.corners, view.camera)
    if modifier == "cmd/ctrl":
        angle = np.arctan2(b[1], b[0]) - np.arctan2(a[1], a[0])
        if view is not None:
            R = views.rolled_view(view.oMc, view.R_ref, angle)
            return views.view_px(view.oMc, view.com, R, view.corners, view.camera)
        Rz = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        return c + (start - c) @ Rz.T
    if modifier == "alt":
        ratio = np.linalg.norm(b) / max(np.linalg.norm(a), 1.0)
        return c + (start - c) * np.clip(ratio, 0.2, 5.0)
    return start.copy()


def clamp_to_image(uv: np.ndarray, camera: CameraConfig, margin_px: float) -> np.ndarray:
    """Keeps every point inside the image; a whole-pattern move stops at the border rather than deforming."""
    lo = np.array([margin_px, margin_px])
    hi = np.array([camera.width_px - margin_px, camera.height_px - margin_px])
    return np.clip(uv, lo, hi)


def _disc(segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A unit disc in the x-y plane: vertices and faces (drawn half transparent, so that the current point and the
    ring the image draws under it stay visible)."""
    a = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    vertices = np.vstack([np.zeros(3), np.column_stack([np.cos(a), np.sin(a), np.zeros(segments)])])
    k = np.arange(segments)
    faces = np.column_stack([np.zeros(segments, dtype=int), 1 + k, 1 + (k + 1) % segments])
    return vertices.astype(np.float32), faces.astype(np.uint32)


_DISC = _disc()


class CameraPanel:
    """One browser's view of the head camera, pinned to the lower-left corner of its screen: a scene image placed in
    front of the browser's camera whenever that moves, with one draggable marker per desired point.

    `on_drag(client_id, point, modifier, phase, uv)` receives each drag of a marker, `uv` the pointer in image
    pixels (it may leave the image); None makes the markers inert (the replay)."""

    SCREEN_FRACTION = 0.42  # of the canvas height, capped at `MAX_WIDTH_FRACTION` of its width
    MAX_WIDTH_FRACTION = 0.45
    MARGIN_PX = 16.0
    BOTTOM_PX = 64.0  # clear of viser's axes icon in the corner, with the note under the image
    DEPTH_M = 0.4  # in front of the viewer: nearer than anything it looks at
    MARKER_PX = 8.0

    def __init__(self, client: viser.ClientHandle, camera: CameraConfig,
                 on_drag: Callable[[int, int, str | None, str, np.ndarray], None] | None, title: str):
        self.client = client
        self.camera = camera
        self.on_drag = on_drag
        scene = client.scene
        blank = render_view(camera, None, None, None)
        self.anchor = scene.add_frame("/camera_view", show_axes=False)
        self.image = scene.add_image("/camera_view/image", blank, 1.0, 0.75, format="jpeg", cast_shadow=False,
                                     receive_shadow=False)
        self.title = scene.add_label("/camera_view/title", title, anchor="bottom-left")
        self.note = scene.add_label("/camera_view/note", "", anchor="top-left")
        self.markers: list[viser.MeshHandle] = []
        self.goal_px: np.ndarray | None = None
        self.rect = (0.0, 0.0, 1.0, 1.0)  # the image on the canvas: left, top, right, bottom (0..1)
        self._m_per_px = 1e-3
        self._size = (1.0, 0.75)
        client.camera.on_update(lambda _: self.follow())
        self.follow()

    def follow(self) -> None:
        """Places the panel in front of the browser's camera at its corner of the screen."""
        cam = self.client.camera
        W = float(cam.image_width or 1400)
        H = float(cam.image_height or 900)
        fov = float(cam.fov or math.radians(75.0))
        aspect = self.camera.width_px / self.camera.height_px
        h_px = min(self.SCREEN_FRACTION * H, self.MAX_WIDTH_FRACTION * W / aspect)
        w_px = h_px * aspect
        m = 2.0 * self.DEPTH_M * math.tan(0.5 * fov) / H
        left, bottom = self.MARGIN_PX, H - self.BOTTOM_PX
        cx, cy = left + 0.5 * w_px, bottom - 0.5 * h_px
        self.rect = (left / W, (bottom - h_px) / H, (left + w_px) / W, bottom / H)
        self._m_per_px, self._size = m, (w_px * m, h_px * m)
        p = np.array([(cx - 0.5 * W) * m, (cy - 0.5 * H) * m, self.DEPTH_M])
        w, h = self._size
        with self.client.atomic():
            self.anchor.position = cam.position
            self.anchor.wxyz = cam.wxyz
            self.image.position = p
            self.image.render_width, self.image.render_height = w, h
            self.title.position = p + np.array([-0.5 * w, -0.5 * h - 4 * m, 0.0])
            self.note.position = p + np.array([-0.5 * w, 0.5 * h + 4 * m, 0.0])
            for marker in self.markers:
                marker.scale = self.MARKER_PX * m
        if self.goal_px is not None:
            self.show_goal(self.goal_px)

    def image_px(self, screen: tuple[float, float]) -> np.ndarray:
        """A point of the canvas (0..1, OpenCV axes) in image pixels."""
        x0, y0, x1, y1 = self.rect
        return np.array([(screen[0] - x0) / (x1 - x0) * self.camera.width_px,
                         (screen[1] - y0) / (y1 - y0) * self.camera.height_px])

    def _local(self, uv: np.ndarray) -> np.ndarray:
        w, h = self._size
        x = (uv[:, 0] / self.camera.width_px - 0.5) * w
        y = (uv[:, 1] / self.camera.height_px - 0.5) * h
        return np.column_stack([x, y, np.full(len(uv), -0.01 * self.DEPTH_M)])

    def _add_markers(self, n: int) -> None:
        """Flat discs in the image's plane (a sphere this far off the view's axis would be drawn stretched)."""
        while len(self.markers) < n:
            k = len(self.markers)
            m = self.client.scene.add_mesh_simple(f"/camera_view/image/marker_{k}", *_DISC, color=(230, 50, 50),
                                                  opacity=0.55, side="double", scale=self.MARKER_PX * self._m_per_px,
                                                  cast_shadow=False, receive_shadow=False)
            if self.on_drag is not None:
                for modifier in MODIFIERS:
                    m.on_drag("left", modifier=modifier)(self._drag_callback(k, modifier))
            self.markers.append(m)

    def _drag_callback(self, k: int, modifier: str | None):
        async def callback(event: viser.SceneNodeDragEvent) -> None:
            self.on_drag(event.client_id, k, modifier, event.phase, self.image_px(event.end_screen_pos))

        return callback

    def show_goal(self, goal_px: np.ndarray) -> None:
        self.goal_px = np.asarray(goal_px, dtype=float)
        self._add_markers(len(self.goal_px))
        with self.client.atomic():
            for m, p in zip(self.markers, self._local(self.goal_px), strict=True):
                m.position = p

    def show(self, image: np.ndarray) -> None:
        self.image.image = image

    def set_text(self, title: str, note: str) -> None:
        self.title.text = title
        self.note.text = note
