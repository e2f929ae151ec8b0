"""What one browser sees of the scene and no other does: its own rotation gizmo, its view of the head camera, and
the operator's hints.

viser shares a scene node's pose among browsers: a watcher dragging the shared gizmo turned it for everyone, and
nothing put it back. Each browser gets its own gizmo instead. The operator's drags become targets; a watcher's
drag is refused with a notification, and its gizmo snaps back to the goal when it lets go. The hints (drag the
rings, drag to aim) are the operator's only.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
import viser

from app.model.frames import rotation_from_wxyz, wxyz_from_rotation
from app.ui import views
from app.ui.camera_view import DRAG_HELP, CameraPanel, render_view
from app.ui.world_view import add_camera_frustum

GIZMO_SCALE = 0.9  # its rings clear the torso from the default view
GIZMO_HINT = "drag a ring to set the target orientation"
REACHABLE_PX = 1.0  # RMS distance to the nearest view the robot can take under which the pattern is one


class ClientScene:
    def __init__(self, client: viser.ClientHandle, camera,
                 on_gizmo: Callable[[int, str, np.ndarray], bool],
                 on_marker: Callable[[int, int, str | None, str, np.ndarray], None]):
        """`on_gizmo(client_id, phase, rpy)` is a drag of this browser's gizmo and returns whether it is accepted;
        `on_marker` a drag of one of its camera view's markers (see `CameraPanel`)."""
        self.client = client
        self.on_gizmo = on_gizmo
        self.gizmo = client.scene.add_transform_controls("/gizmo", scale=GIZMO_SCALE, line_width=4.0,
                                                         disable_axes=True, disable_sliders=True, depth_test=False)
        self.hint = client.scene.add_label("/gizmo_hint", GIZMO_HINT, visible=False, anchor="top-center")
        self.gizmo.on_update(self._gizmo_event)
        self.camera = CameraPanel(client, camera, on_marker, "head camera")
        self.dragging = False
        self._goal_R: np.ndarray | None = None  # what the gizmo shows
        self._operator: bool | None = None

    async def _gizmo_event(self, event: viser.TransformControlsEvent) -> None:
        if event.client is None:
            return
        rpy = pin.rpy.matrixToRpy(rotation_from_wxyz(self.gizmo.wxyz))
        accepted = self.on_gizmo(event.client_id, event.phase, rpy)
        self.dragging = accepted and event.phase != "end"
        if event.phase == "end":
            if not accepted and self._goal_R is not None:  # refused: back to the goal at once (paused, no
                self.gizmo.wxyz = wxyz_from_rotation(self._goal_R)  # new snapshot may come to do it)
            self._goal_R = None  # and the next `show` sets the loop's goal (an accepted drag's, once applied)

    def show(self, base_position: np.ndarray, goal_R: np.ndarray, operator: bool) -> None:
        """The gizmo at the base, turned to the goal (unless this browser is dragging it), and the hints."""
        with self.client.atomic():
            if not self.dragging:
                if np.linalg.norm(self.gizmo.position - base_position) > 0.005:
                    self.gizmo.position = base_position
                    self.hint.position = base_position + np.array([0.0, 0.0, -GIZMO_SCALE - 0.05])
                if self._goal_R is None or np.max(np.abs(goal_R - self._goal_R)) > 1e-9:
                    self.gizmo.wxyz = wxyz_from_rotation(goal_R)
                    self._goal_R = goal_R.copy()
            if operator != self._operator:
                self.hint.visible = operator
                self.camera.set_text("head camera: " + DRAG_HELP if operator else "head camera (read-only)",
                                     self.camera.note.text)
                self._operator = operator


class CameraViews:
    """The head camera's view in every browser: drawn once when what it shows changes and handed to each browser's
    panel, the frustum at the head, and whether the desired points are a view the robot can take (beside the
    image, and in the status)."""

    def __init__(self, app):
        self.app = app
        self.frustum = add_camera_frustum(app.server, app.camera)
        self._key = None
        self._image: np.ndarray | None = None
        self._reach_key = None
        self.reachable = "-"

    def update_view(self, oMc, s, visible, s_goal, rendered=None, note: str = "") -> None:
        app = self.app
        self.frustum.position = oMc.translation
        self.frustum.wxyz = wxyz_from_rotation(oMc.rotation)
        key = (s.tobytes(), np.asarray(visible).tobytes(), s_goal.tobytes(), id(rendered), note)
        if key != self._key:
            self._image = render_view(app.camera, s, visible, s_goal, rendered=rendered, note=note)
            self._key = key
            for scene in app.client_scenes():
                scene.camera.show(self._image)
        goal_px = app.camera.to_pixels(s_goal)
        snap = app.loop.latest()
        text = self._reachability(snap, oMc, goal_px) if snap is not None else "-"
        for cid, scene in app.client_scenes(with_ids=True):
            if not app.drive.dragging(cid) and (scene.camera.goal_px is None or
                                                not np.array_equal(scene.camera.goal_px, goal_px)):
                scene.camera.show_goal(goal_px)
            if scene.camera.note.text != text:
                scene.camera.set_text(scene.camera.title.text, text)

    def show_new(self, scene: ClientScene) -> None:
        if self._image is not None:
            scene.camera.show(self._image)

    def _reachability(self, snap, oMc, goal_px: np.ndarray) -> str:
        """'a view the robot can take' or how far (px) the nearest one is, while servoing."""
        if snap.mode != "visual_servoing":
            self.reachable = "-"
            return ""
        key = (goal_px.tobytes(), snap.q.tobytes())
        if key != self._reach_key:
            com = self.app.center_of_mass(snap.q)
            R, rms = views.nearest_view(oMc, com, snap.board, self.app.camera, goal_px)
            turn = np.degrees(np.linalg.norm(pin.log3(R)))
            self.reachable = (f"a view the robot can take (turn {turn:.0f} deg)" if rms < REACHABLE_PX else
                              f"not a view the robot can take: {rms:.0f} px from one (it stops short)")
            self._reach_key = key
        return self.reachable
