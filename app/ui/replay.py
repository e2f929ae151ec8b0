"""`orbit-teleop replay FILE`: a recording played back in the browser, with play, pause, speed and a time
slider, the same scene, status fields and plots as the live app. Nothing is re-computed but the display
(poses and capsules from the recorded `q`); every watcher shares the one playback cursor.

The slider and Play span the recorded steps: a recording started mid-session begins at its first step's time
(46.62 s, say), not at 0."""

from __future__ import annotations

import threading
import time

import numpy as np
import pinocchio as pin

from app.model.capsules import CapsuleSet
from app.model.frames import wxyz_from_rotation
from app.model.robot_model import RobotModel
from app.record.export import time_series
from app.record.mcap_file import Recording
from app.server.snapshot import CapsuleView
from app.sim.world import BoardWorld
from app.ui.access import Access, start_viser
from app.ui.camera_view import CameraPanel, render_view
from app.ui.capsule_view import CapsuleLayer
from app.ui.plan_view import PlanLayer
from app.ui.robot_view import RobotView
from app.ui.status import PLOTS, add_plots, plot_data
from app.ui.world_view import add_camera_frustum, add_goal_frame, add_world, place_viewer

PLAN_SHOWN_S = 0.25  # a recorded preview is drawn this long after it came (they come every 0.1 s while planning)

REPLAY_STATUS = ("Recorded time (s)", "Run state", "Orientation error (deg)", "Feature error (normalized)",
                 "Momentum |h| (kg m^2/s)", "Min distance (mm)", "QP status", "Step time (ms)")


class ReplayApp:
    def __init__(self, rec: Recording, host: str = "127.0.0.1", port: int = 8080, publish_hz: float = 30.0,
                 access: Access | None = None):
        if not rec.steps:
            raise ValueError("the recording holds no control steps")
        self.rec = rec
        self.robot = RobotModel.load(rec.metadata["robot"])
        cfg = self.robot.config
        self.capsules = CapsuleSet(self.robot.model, cfg.capsules, cfg.pairs)
        self._data = self.robot.model.createData()
        settings = rec.metadata.get("settings", {})
        self.d_s = float(settings.get("d_s", 0.03))
        self.d_activation = float(settings.get("d_activation", 0.15))
        board = (rec.metadata.get("scenario_data") or {}).get("board", {})
        self.world = BoardWorld(self.robot, float(board.get("distance_m", 1.0)), float(board.get("size_m", 0.3)),
                                self.robot.q_d)
        self.series = time_series(rec)
        self.t = self.series["t"]
        self.access = access
        self.server = start_viser(access, host=host, port=port, label="Orbit Teleop replay", verbose=False)
        self.port, self.host = self.server.get_port(), host
        add_world(self.server, self.world.corners)
        self.robot_view = RobotView(self.server, self.robot)
        self.goal_frame = add_goal_frame(self.server)
        self.capsule_layer = CapsuleLayer(self.server, self._capsules_at(0))
        self.plan_layer = PlanLayer(self.server)
        shown = [e for e in rec.plans if e.get("preview")]  # the MPC planner's plans, live: drawn as they were
        self._plan_t = np.array([e["t"] for e in shown])
        self._plan_previews = [np.asarray(e["preview"], dtype=float) for e in shown]
        self.frustum = add_camera_frustum(self.server, self.robot.camera)
        self.views: dict[int, CameraPanel] = {}  # each browser's view of the recorded head camera
        self._view = (None, None)  # the image and the desired points shown
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(lambda client: self.views.pop(client.client_id, None))
        gui = self.server.gui
        gui.add_markdown(f"**Replay** of a {rec.metadata.get('kind')} on {rec.metadata.get('robot')}: "
                         f"{len(rec.steps)} steps, {self.t[0]:.2f}-{self.t[-1]:.2f} s" + (
                             "" if rec.complete else f" — incomplete: {rec.problem}"))
        self.play = gui.add_button("Play")
        self.pause = gui.add_button("Pause")
        self.speed = gui.add_number("Speed", 1.0, min=0.05, max=20.0, step=0.05)
        t0, t1 = float(self.t[0]), float(self.t[-1])
        self.slider = gui.add_slider("Time (s)", t0, max(t1, t0 + 1e-3), float(max((t1 - t0) / 1000, 1e-3)), t0)
        with gui.add_folder("Status"):
            self.status = {name: gui.add_text(name, "", disabled=True) for name in REPLAY_STATUS}
        with gui.add_folder("Plots"):
            self.plots = add_plots(gui)
        self._playing = False
        self._cursor = t0
        self._lock = threading.Lock()
        self.shown_index = -1
        self.play.on_click(lambda _: self.set_playing(True))
        self.pause.on_click(lambda _: self.set_playing(False))
        self.slider.on_update(self._seek)
        self._closed = threading.Event()
        self._period = 1.0 / publish_hz
        self._show(0)
        self._plot_all()
        self._thread = threading.Thread(target=self._run, name="replay", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return (self.access or Access(None)).url(self.host, self.port)

    def _capsules_at(self, k: int) -> CapsuleView:
        return CapsuleView.at(self.capsules, self.robot.model, self._data, np.asarray(self.rec.steps[k].q),
                              self.d_activation)

    def set_playing(self, playing: bool) -> None:
        with self._lock:
            if playing and self._cursor >= self.t[-1]:
                self._cursor = float(self.t[0])
            self._playing = playing

    def _seek(self, event) -> None:
        if event.client is None:  # the playback moving the slider
            return
        with self._lock:
            self._cursor = float(self.slider.value)

    def index_at(self, t: float) -> int:
        return int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 1))

    def _connect(self, client) -> None:
        place_viewer(client)
        view = CameraPanel(client, self.robot.camera, None, "head camera (recorded)")
        image, goal = self._view
        if image is not None:
            view.show(image)
        if goal is not None:
            view.show_goal(goal)
        self.views[client.client_id] = view

    def _show(self, k: int) -> None:
        step = self.rec.steps[k]
        q = np.asarray(step.q, dtype=float)
        with self.server.atomic():
            self.robot_view.update(q)
            self.goal_frame.position = q[:3]
            if step.goal_rpy is not None:
                self.goal_frame.wxyz = wxyz_from_rotation(pin.rpy.rpyToMatrix(*step.goal_rpy))
            self.capsule_layer.update(self._capsules_at(k), self.d_s, self.d_activation)
            self.plan_layer.update(q[:3], self._plan_at(step.t))
        s = np.asarray(step.s) if step.s is not None else self.world.features(q).s
        goal = np.asarray(step.s_goal) if step.s_goal is not None else None
        oMc = self.robot_view.camera_pose(q)
        self.frustum.position, self.frustum.wxyz = oMc.translation, wxyz_from_rotation(oMc.rotation)
        goal_px = self.robot.camera.to_pixels(goal) if goal is not None else None
        self._view = (render_view(self.robot.camera, s, None, goal), goal_px)
        for view in list(self.views.values()):
            view.show(self._view[0])
            if goal_px is not None:
                view.show_goal(goal_px)
        values = {
            "Recorded time (s)": f"{step.t:.2f}", "Run state": step.run_state,
            "Orientation error (deg)": (f"{np.degrees(step.orientation_error):.3f}"
                                        if np.isfinite(step.orientation_error) else "-"),
            "Feature error (normalized)": f"{step.feature_error:.2e}" if step.mode == "visual_servoing" else "-",
            "Momentum |h| (kg m^2/s)": f"{step.momentum_norm:.1e}",
            "Min distance (mm)": f"{step.min_distance * 1e3:.1f}" if np.isfinite(step.min_distance) else "-",
            "QP status": step.qp_status + (f" (relaxed: {', '.join(step.relaxed)})" if step.relaxed else ""),
            "Step time (ms)": f"{step.step_ms:.2f}",
        }
        for name, value in values.items():
            self.status[name].value = value
        self.shown_index = k

    def _plan_at(self, t: float) -> np.ndarray | None:
        """The preview of the plan that came last before `t`, if it came within PLAN_SHOWN_S (a plan replaces
        the one before every few hundredths of a second while the planner plans)."""
        i = int(np.searchsorted(self._plan_t, t, side="right")) - 1
        if i < 0 or t - self._plan_t[i] > PLAN_SHOWN_S:
            return None
        return self._plan_previews[i]

    def _plot_all(self) -> None:
        ts = self.series
        data = {"feature_error": ts["feature_error"], "orientation_error_deg": ts["orientation_error_deg"],
                "momentum": ts["momentum_norm"], "min_distance_mm": ts["min_distance_mm"],
                "prediction_gap_deg": ts["prediction_gap_deg"]}
        for plot in PLOTS:
            arrays = plot_data(self.t, data[plot.key], plot, window_s=np.inf)
            self.plots[plot.key].visible = arrays is not None
            if arrays is not None:
                self.plots[plot.key].data = arrays

    def _run(self) -> None:
        last = time.perf_counter()
        while not self._closed.is_set():
            now = time.perf_counter()
            with self._lock:
                if self._playing:
                    self._cursor = min(self._cursor + (now - last) * float(self.speed.value), float(self.t[-1]))
                    if self._cursor >= self.t[-1]:
                        self._playing = False
                cursor, playing = self._cursor, self._playing
            last = now
            k = self.index_at(cursor)
            try:
                if k != self.shown_index:
                    self._show(k)
                if playing:
                    self.slider.value = round(cursor, 6)
            except Exception as e:  # a drawing error is shown and retried, never the end of the replay
                print(f"orbit-teleop: replay: {type(e).__name__}: {e}", flush=True)
                time.sleep(0.5)
            time.sleep(self._period)

    def wait_closed(self) -> None:
        while not self._closed.wait(0.5):
            pass

    def close(self) -> None:
        self._closed.set()
        self._thread.join(2.0)
        self.server.stop()
