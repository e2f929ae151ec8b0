"""Browser input that is not a panel field: the gizmo and camera-view drags, who may drive them, control passing
from an idle operator, and the latency from an input to the robot's motion.

The scene's drags arrive for every browser; a watcher's is refused here, once per drag, with a notification, before
it becomes a stream of commands. Idle time and latency are measured in this process, on the wall clock: the loop's
session has no clock (see `app.server.control`).
"""

from __future__ import annotations

import threading
import time
from collections import deque

import numpy as np

from app.server import commands as cmd
from app.server.snapshot import Snapshot
from app.ui.camera_view import ViewGeometry, clamp_to_image, pattern_edit

MARGIN_PX = 10.0  # markers stay this far inside the image
MOTION = (cmd.SetOrientationTarget, cmd.SetFeatureTarget, cmd.Start)  # inputs the robot answers by moving
LATENCY_WINDOW_S = 2.0  # an input the robot has not answered within this long is no latency sample


class Drive:
    def __init__(self, app):
        self.app = app
        self.last_input: dict[str, float] = {}  # client -> wall time of its last command (or of its connection)
        self.latencies_ms: deque[float] = deque(maxlen=50)
        self._pending: float | None = None  # wall time of the oldest input not yet answered by motion
        self._drags: dict[int, dict] = {}
        self._granted = 0.0
        self._lock = threading.Lock()

    # --- bookkeeping ---------------------------------------------------------------------------------------------
    def connected(self, client_id: int) -> None:
        self.last_input[str(client_id)] = time.time()

    def sent(self, command, client_id: int, snap: Snapshot | None) -> None:
        now = time.time()
        self.last_input[str(client_id)] = now
        running = snap is not None and snap.run_state == "running"
        if isinstance(command, MOTION) and (running or isinstance(command, cmd.Start)):
            with self._lock:
                if self._pending is None:
                    self._pending = now

    def published(self, moved: bool) -> None:
        """A frame went out: if the robot moved in it, the oldest unanswered input got its answer."""
        now = time.time()
        with self._lock:
            if self._pending is None:
                return
            if moved:
                self.latencies_ms.append(1e3 * (now - self._pending))
                self._pending = None
            elif now - self._pending > LATENCY_WINDOW_S:
                self._pending = None

    @property
    def latency_ms(self) -> float | None:
        return self.latencies_ms[-1] if self.latencies_ms else None

    def hand_over(self, snap: Snapshot, requester: str) -> None:
        """Called for a browser that waits for control: once the operator has been idle for the session's
        `control_idle_s`, control passes to it (sent as the local process, which the session always obeys)."""
        idle = time.time() - self.last_input.get(snap.operator, 0.0)
        if idle >= snap.control_idle_s and time.time() - self._granted > 1.0:
            self._granted = time.time()
            self.app.loop.send(cmd.GrantControl(to=requester, reason=f"the operator was idle for {idle:.0f} s"))

    # --- drags ---------------------------------------------------------------------------------------------------
    def may_drive(self, client_id: int, phase: str, what: str, snaps_back: str = "") -> bool:
        snap = self.app.loop.latest()
        mine = snap is not None and snap.operator == str(client_id)
        if not mine and phase == "start":
            reason = (f"take control to move the {what}" if not snap.operator else
                      "another browser holds control (Request control asks for it)")
            self.app.notify_client(client_id, "Read-only", reason + snaps_back)
        return mine

    def gizmo(self, client_id: int, phase: str, rpy: np.ndarray) -> bool:
        if not self.may_drive(client_id, phase, "target orientation", "; the gizmo snaps back"):
            return False
        client = self.app.server.get_clients().get(client_id)
        if client is not None:
            self.app.send(cmd.SetOrientationTarget(tuple(float(a) for a in rpy)), client)
        return True

    def marker(self, client_id: int, k: int, modifier: str | None, phase: str, uv: np.ndarray) -> None:
        """A drag of desired point `k` on a browser's camera view, the pointer at `uv` (image pixels)."""
        app = self.app
        client = app.server.get_clients().get(client_id)
        if client is None or not self.may_drive(client_id, phase, "desired image points"):
            return
        snap = app.loop.latest()
        if snap.mode != "visual_servoing":
            if phase == "start":
                app.notify_client(client_id, "Not in visual servoing", "switch Mode to Visual servoing to move the "
                                                                       "desired image points")
            return
        camera = app.camera
        drag = self._drags.get(client_id)
        if phase == "start" or drag is None or drag["key"] != (k, modifier):
            start = camera.to_pixels(snap.s_goal)
            view = None
            if modifier in (None, "cmd/ctrl"):  # aim or turn: a view the robot can take
                oMc, com = app.robot_view.camera_pose(snap.q), app.center_of_mass(snap.q)
                view = ViewGeometry.nearest(oMc, com, snap.board, camera, start)
            drag = {"key": (k, modifier), "start": start, "uv0": uv, "view": view, "last": start}
            self._drags[client_id] = drag
        new = pattern_edit(drag["start"], k, drag["uv0"], uv, modifier, drag["view"])
        if modifier == "shift":
            new = clamp_to_image(new, camera, MARGIN_PX)
        if np.all(camera.in_image(camera.from_pixels(new), MARGIN_PX)):  # a pattern that would leave it stops
            drag["last"] = new
        app.show_goal_px(client_id, drag["last"])
        app.send(cmd.SetFeatureTarget(camera.from_pixels(drag["last"])), client)
        if phase == "end":
            self._drags.pop(client_id, None)

    def dragging(self, client_id: int) -> bool:
        return client_id in self._drags

    def forget(self, client_id: int) -> None:
        self._drags.pop(client_id, None)
