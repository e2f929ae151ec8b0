"""The viser app: starts the server loop in its own process, draws its latest snapshot at ~30 Hz, and turns
browser input into commands.

Threads here only read snapshots and send commands: the publisher (scene at `publish_hz`, status at 10 Hz,
plots at `plot_hz`) and viser's own callback threads. A slow browser slows this process, never the loop.
"""

from __future__ import annotations

import io
import sys
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np
import pinocchio as pin
import viser
from PIL import Image

from app.config.paths import SCENARIOS_DIR
from app.model.frames import wxyz_from_rotation
from app.model.robot_model import RobotModel
from app.server import commands as cmd
from app.server.loop import LoopProcess, LoopSpec
from app.server.snapshot import Snapshot
from app.ui.access import Access, start_viser
from app.ui.capsule_view import CapsuleLayer
from app.ui.client_scene import CameraViews, ClientScene
from app.ui.drive import Drive
from app.ui.panel import ClientPanel
from app.ui.plan_view import PlanLayer
from app.ui.robot_view import RobotView
from app.ui.world_view import add_goal_frame, add_world, place_viewer

CAPSULE_PERIOD_S = 0.1  # the capsules redraw at most 10 times a second: each redraw costs a software-rendering page


def scenario_presets(robot: str, directory: Path = SCENARIOS_DIR) -> dict[str, str]:
    """Scenario files for this robot, by name (read cheaply: only the `robot` key matters here)."""
    from app.config.fields import read_toml

    out = {}
    for path in sorted(directory.glob("*.toml")):
        try:
            if read_toml(path).get("robot", "g1") == robot:
                out[path.stem] = str(path)
        except Exception:  # a broken file is reported when it is loaded, not here
            out[path.stem] = str(path)
    return out


EXIT_LOOP_DIED = 3  # `serve`'s status when the loop process dies: restarting is a supervisor's job


class History:
    """The plotted series over a sliding window of simulation time."""

    def __init__(self, window_s: float, maxlen: int = 4000):
        self.window_s = window_s
        self.rows: deque[tuple[float, ...]] = deque(maxlen=maxlen)

    def add(self, s: Snapshot) -> None:
        if self.rows and s.t <= self.rows[-1][0]:
            if s.t < self.rows[-1][0]:  # reset or a new scenario: time went back
                self.rows.clear()
            else:
                return
        feature_error = s.feature_error if s.mode == "visual_servoing" else np.nan  # no image goal otherwise
        gap = np.degrees(s.prediction_gap) if s.sim == "dynamic" else np.nan
        self.rows.append((s.t, feature_error, np.degrees(s.orientation_error), s.momentum_norm,
                          s.min_distance * 1e3 if np.isfinite(s.min_distance) else np.nan, gap))
        while self.rows and self.rows[0][0] < s.t - self.window_s:
            self.rows.popleft()

    def arrays(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        a = np.array(self.rows) if self.rows else np.zeros((0, 6))
        return a[:, 0], {"feature_error": a[:, 1], "orientation_error_deg": a[:, 2], "momentum": a[:, 3],
                         "min_distance_mm": a[:, 4], "prediction_gap_deg": a[:, 5]}


class TeleopApp:
    def __init__(self, spec: LoopSpec, host: str = "127.0.0.1", port: int = 8080, publish_hz: float = 30.0,
                 plot_hz: float = 12.0, status_hz: float = 10.0, plot_window_s: float = 20.0,
                 access: Access | None = None):
        self.access = access
        self.exit_status = 0  # 3 once the loop process has died (`fault` says how)
        self.fault = ""
        self.loop = LoopProcess(spec).start()
        try:
            self._build(spec, host, port, publish_hz, plot_hz, status_hz, plot_window_s)
        except BaseException:
            self.loop.close()
            raise

    def _build(self, spec, host, port, publish_hz, plot_hz, status_hz, plot_window_s) -> None:
        snap = self.loop.latest()
        self.robot = RobotModel.load(spec.robot)
        self.camera = self.robot.camera
        self.presets = scenario_presets(spec.robot)
        self.server = start_viser(self.access, host=host, port=port, label="Orbit Teleop", verbose=False)
        self.port = self.server.get_port()
        self.host = host
        scene = self.server.scene
        self.board = add_world(self.server, snap.board)
        self.robot_view = RobotView(self.server, self.robot)
        self.goal_frame = add_goal_frame(self.server)
        self.base_frame = scene.add_frame("/base", axes_length=0.2, axes_radius=0.012, origin_radius=0.0)
        self.prediction_frame = scene.add_frame("/prediction", axes_length=0.3, axes_radius=0.005,
                                                origin_radius=0.0, visible=False)
        scene.add_label("/prediction/label", "kinematic prediction", position=(0.32, 0.0, 0.0))
        self.capsules = CapsuleLayer(self.server, snap.capsules)
        self.plan = PlanLayer(self.server)
        self._com_data = self.robot.model.createData()
        self.panels: dict[int, ClientPanel] = {}
        self.scenes: dict[int, ClientScene] = {}  # each browser's gizmo and camera view
        self.drive = Drive(self)
        self.camera_layer = CameraViews(self)
        self._capsules_at = 0.0
        self._last_q: np.ndarray | None = None
        self._panels_lock = threading.Lock()
        self.history = History(plot_window_s)
        self.published: deque[tuple[float, bool]] = deque(maxlen=10000)  # (wall time, robot moved), per frame
        self.commands_received: deque[tuple[float, object]] = deque(maxlen=1000)
        self._recording_error = ""
        self._download_to: int | None = None
        self.finished_recordings: list[str] = []
        self._frame: tuple[int, Image.Image | None] = (-1, None)
        self._closed = threading.Event()
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self._periods = (1.0 / publish_hz, 1.0 / plot_hz, 1.0 / status_hz)
        self._publish_once(snap, detail=True)
        self._thread = threading.Thread(target=self._publisher, name="viser-publisher", daemon=True)
        self._thread.start()

    # --- scene -----------------------------------------------------------------------------------------------
    def _publish_once(self, snap: Snapshot, detail: bool) -> None:
        q = snap.q
        base_R = pin.Quaternion(q[3:7]).matrix()
        goal_R = pin.rpy.rpyToMatrix(*snap.goal_rpy)
        moved = self._last_q is not None and float(np.max(np.abs(q - self._last_q))) > 1e-9
        self._last_q = q
        with self.server.atomic():
            self.robot_view.update(q)
            self.base_frame.position = q[:3]
            self.base_frame.wxyz = wxyz_from_rotation(base_R)
            self.prediction_frame.visible = snap.q_pred is not None
            if snap.q_pred is not None:
                self.prediction_frame.position = q[:3]
                self.prediction_frame.wxyz = wxyz_from_rotation(pin.Quaternion(snap.q_pred[3:7]).matrix())
            self.goal_frame.position = q[:3]
            self.goal_frame.wxyz = wxyz_from_rotation(goal_R)
            self.plan.update(q[:3], None if snap.plan is None else snap.plan.attitudes)
            now = time.monotonic()
            if detail and snap.capsules is not None and (now - self._capsules_at >= CAPSULE_PERIOD_S or not moved):
                self.capsules.update(snap.capsules, snap.gains["d_s"], 0.15)
                self._capsules_at = now
        for cid, scene in self.client_scenes(with_ids=True):
            scene.show(q[:3], goal_R, snap.operator == str(cid))
        self.drive.published(moved)
        with self._panels_lock:
            panels = list(self.panels.values())
        for panel in panels:
            panel.latency_ms = self.drive.latency_ms
            panel.image_goal = self.camera_layer.reachable
        if not np.array_equal(snap.board, self._board_corners()):
            self.board.vertices = snap.board.astype(np.float32)

    def client_scenes(self, with_ids: bool = False) -> list:
        with self._panels_lock:
            items = list(self.scenes.items())
        return items if with_ids else [scene for _, scene in items]

    def center_of_mass(self, q: np.ndarray) -> np.ndarray:
        return pin.centerOfMass(self.robot.model, self._com_data, q).copy()

    def _rendered_frame(self, snap: Snapshot):
        """The simulator's last camera frame (decoded once per frame), or None when features are projected."""
        if snap.feature_source != "rendered":
            self._frame = (-1, None)
            return None
        if snap.camera_image is not None and snap.camera_frame != self._frame[0]:
            self._frame = (snap.camera_frame, Image.open(io.BytesIO(snap.camera_image)))
        return self._frame[1]

    def _board_corners(self) -> np.ndarray:
        return np.asarray(self.board.vertices, dtype=float)

    def _publisher(self) -> None:
        publish_dt, plot_dt, status_dt = self._periods
        last_seq, last_q = -1, None
        next_plot = next_status = next_camera = 0.0
        while not self._closed.is_set():
            t0 = time.perf_counter()
            try:
                snap = self.loop.latest()
                if snap is not None and snap.seq != last_seq:
                    moved = last_q is not None and float(np.max(np.abs(snap.q - last_q))) > 1e-9
                    self._publish_once(snap, detail=snap.capsules is not None)
                    self.published.append((time.time(), moved))
                    last_seq, last_q = snap.seq, snap.q
                    self.history.add(snap)
                now = time.perf_counter()
                if snap is not None and now >= next_camera:
                    self.camera_layer.update_view(self.robot_view.camera_pose(snap.q), snap.s, snap.s_visible,
                                                  snap.s_goal, self._rendered_frame(snap),
                                                  "holding: " + snap.camera_message if snap.camera_message else "")
                    next_camera = now + 0.1
                self._dispatch_replies()
                self._deliver_recordings()
                with self._panels_lock:
                    panels = list(self.panels.items())
                if snap is not None and now >= next_status:
                    for cid, panel in panels:
                        panel.sync(snap, str(cid), {"capsules": self.capsules.visible, "plan": self.plan.visible})
                        panel.show_status(snap)
                    next_status = now + status_dt
                if now >= next_plot:
                    t, series = self.history.arrays()
                    for _, panel in panels:
                        panel.show_plots(t, series)
                    next_plot = now + plot_dt
            except Exception as e:  # a drawing error must not end the publisher; it is shown, then retried
                print(f"orbit-teleop: publisher: {type(e).__name__}: {e}", flush=True)
                time.sleep(0.5)
            if not self.loop.alive:
                self._loop_died()
                return
            if snap is not None and snap.recording_error != self._recording_error:
                self._recording_error = snap.recording_error
                if snap.recording_error:
                    self._notify_all("Recording failed", snap.recording_error)
            time.sleep(max(0.0, publish_dt - (time.perf_counter() - t0)))

    def _notify_all(self, title: str, body: str) -> None:
        with self._panels_lock:
            panels = list(self.panels.values())
        for panel in panels:
            panel.notify(title, body)

    def _loop_died(self) -> None:
        """The loop process is gone (killed, crashed): every browser is told at once; the open recording is closed
        by its recorder (it sees its parent gone), which is waited for; then the app stops with status 3."""
        if self._closed.is_set():
            return
        self.fault = self.loop.death()
        last = self.loop.latest()
        with self._panels_lock:
            panels = list(self.panels.values())
        for panel in panels:
            panel.show_fault("The robot's loop stopped", f"{self.fault}. The robot is not driven any more; the "
                                                         "server stops: restart it.")
        print(f"orbit-teleop: error: {self.fault}", file=sys.stderr, flush=True)
        path = last.recording if last is not None else ""
        if path:
            deadline = time.monotonic() + 5.0
            closed = None
            while closed is None and time.monotonic() < deadline:
                closed = next((f for f in self.loop.finished_recordings() if f[0] == path), None)
                time.sleep(0.05)
            note = (f"the recording {path} was closed with its index ({closed[2]})" if closed is not None and closed[1]
                    else f"the recording {path} was not closed: `orbit-teleop recover {path}` rewrites it")
            print(f"orbit-teleop: {note}", file=sys.stderr, flush=True)
            self.fault += f"; {note}"
        self.exit_status = EXIT_LOOP_DIED
        time.sleep(1.0)  # the browsers receive the notification before the server goes
        self._closed.set()

    def _dispatch_replies(self) -> None:
        for reply in self.loop.replies():
            if reply.ok or not reply.sender:
                continue
            with self._panels_lock:
                panel = self.panels.get(int(reply.sender)) if reply.sender.isdigit() else None
            if panel is not None:
                panel.refused(reply.message)

    # --- clients ---------------------------------------------------------------------------------------------
    def _connect(self, client: viser.ClientHandle) -> None:
        place_viewer(client)
        self.drive.connected(client.client_id)
        scene = ClientScene(client, self.camera, self.drive.gizmo, self.drive.marker)
        snap = self.loop.latest()
        if snap is not None:  # paused, no new snapshot may come to place its gizmo
            scene.show(snap.q[:3], pin.rpy.rpyToMatrix(*snap.goal_rpy), snap.operator == str(client.client_id))
        self.camera_layer.show_new(scene)
        panel = ClientPanel(client, self.send, self.presets, 4, self.camera, self._show_layer,
                            hand_over=self.drive.hand_over)
        with self._panels_lock:
            self.panels[client.client_id] = panel
            self.scenes[client.client_id] = scene

    def _show_layer(self, layer: str, visible: bool) -> None:
        (self.capsules if layer == "capsules" else self.plan).set_visible(visible)

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._panels_lock:
            self.panels.pop(client.client_id, None)
            self.scenes.pop(client.client_id, None)
        self.drive.forget(client.client_id)
        if self.loop.alive and not self._closed.is_set():
            self.loop.send(cmd.ClientGone(), sender=str(client.client_id))

    def send(self, command, client: viser.ClientHandle) -> None:
        self.commands_received.append((time.time(), command))
        self.drive.sent(command, client.client_id, self.loop.latest())
        if isinstance(command, cmd.StopRecording):
            self._download_to = client.client_id
        self.loop.send(command, sender=str(client.client_id))

    def _deliver_recordings(self) -> None:
        """A finished recording goes to the browser that stopped it, as a download."""
        for path, ok, message in self.loop.finished_recordings():
            self.finished_recordings.append(path)
            with self._panels_lock:
                panel = self.panels.get(self._download_to) if self._download_to is not None else None
            if panel is None:
                continue
            if not ok:
                panel.notify("Recording failed", f"{path}: {message}")
                continue
            try:
                content = Path(path).read_bytes()
            except OSError as e:
                panel.notify("Recording", f"{path} was written but cannot be read back: {e.strerror or e}")
                continue
            panel.notify("Recording saved", f"{path} ({message}, {len(content) / 1e6:.1f} MB): downloading", False)
            panel.client.send_file_download(Path(path).name, content, save_immediately=True)

    def notify_client(self, client_id: int, title: str, body: str) -> None:
        with self._panels_lock:
            panel = self.panels.get(client_id)
        if panel is not None:
            panel.notify(title, body)

    def show_goal_px(self, client_id: int, goal_px: np.ndarray) -> None:
        """A drag in progress: that browser's markers follow it before the loop has the goal."""
        with self._panels_lock:
            scene = self.scenes.get(client_id)
        if scene is not None:
            scene.camera.show_goal(goal_px)

    # --- lifetime --------------------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        """The address to open (with the token, when this app needs one)."""
        return (self.access or Access(None)).url(self.host, self.port)

    def first_motion_after(self, t_wall: float) -> float | None:
        """Wall time of the first published frame after `t_wall` in which the robot moved."""
        for t, moved in list(self.published):
            if t > t_wall and moved:
                return t
        return None

    def wait_closed(self) -> None:
        while not self._closed.wait(0.5):
            pass

    def close(self) -> None:
        self._closed.set()
        if hasattr(self, "_thread"):
            self._thread.join(2.0)
        if hasattr(self, "server"):
            self.server.stop()
        self.loop.close()
        for path, ok, message in self.loop.finished_recordings():  # the files the stop closed, said where it ends
            print(f"orbit-teleop: {'recording saved' if ok else 'recording'}: {path} ({message})", file=sys.stderr,
                  flush=True)

    def release(self) -> None:
        """A forced stop (the processes already killed): the shared memory and queues go, nothing else."""
        self.loop.release()
