"""`orbit-teleop replay FILE`: a recording played back in the browser, with play, pause, speed and a time
slider, the same scene, status fields and plots as the live app. Nothing is re-computed but the display
(poses and capsules from the recorded `q`); every watcher shares the one playback cursor."""

from __future__ import annotations

import threading
import time

import numpy as np
import pinocchio as pin
import viser
import viser.uplot as uplot

from app.model.capsules import CapsuleSet
from app.model.frames import wxyz_from_rotation
from app.model.robot_model import RobotModel
from app.record.export import time_series
from app.record.mcap_file import Recording
from app.server.snapshot import CapsuleView
from app.sim.world import BoardWorld
from app.ui.capsule_view import CapsuleLayer
from app.ui.panel import PLOTS
from app.ui.robot_view import RobotView
from app.ui.world_view import add_feature_panel, add_goal_frame, add_world, place_viewer

REPLAY_STATUS = ("Recorded time (s)", "Run state", "Orientation error (deg)", "Feature error", "Momentum |h|",
                 "Min distance (mm)", "QP status", "Step time (ms)")


class ReplayApp:
    def __init__(self, rec: Recording, host: str = "127.0.0.1", port: int = 8080, publish_hz: float = 30.0):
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
        self.server = viser.ViserServer(host=host, port=port, label="Orbit Teleop replay", verbose=False)
        self.port, self.host = self.server.get_port(), host
        add_world(self.server, self.world.corners)
        self.robot_view = RobotView(self.server, self.robot)
        self.goal_frame = add_goal_frame(self.server)
        self.capsule_layer = CapsuleLayer(self.server, self._capsules_at(0))
        self.camera_layer = add_feature_panel(self.server, self.robot.camera, lambda *_: False,
                                              title="head camera (recorded)")
        self.server.on_client_connect(place_viewer)
        gui = self.server.gui
        gui.add_markdown(f"**Replay** of a {rec.metadata.get('kind')} on {rec.metadata.get('robot')}: "
                         f"{len(rec.steps)} steps, {self.t[-1]:.2f} s" + ("" if rec.complete else
                                                                          f" — incomplete: {rec.problem}"))
        self.play = gui.add_button("Play")
        self.pause = gui.add_button("Pause")
        self.speed = gui.add_number("Speed", 1.0, min=0.05, max=20.0, step=0.05)
        self.slider = gui.add_slider("Time (s)", 0.0, float(self.t[-1]), float(max(self.t[-1] / 1000, 1e-3)), 0.0)
        with gui.add_folder("Status"):
            self.status = {name: gui.add_text(name, "", disabled=True) for name in REPLAY_STATUS}
        with gui.add_folder("Plots"):
            self.plots = {key: gui.add_uplot(
                (np.zeros(1), np.zeros(1)), (uplot.Series(label="t (s)"), uplot.Series(label=title, stroke="red")),
                title=title, scales={"x": uplot.Scale(time=False), "y": uplot.Scale(auto=True)}, aspect=2.0)
                for key, title in PLOTS}
        self._playing = False
        self._cursor = 0.0
        self._lock = threading.Lock()
        self.shown_index = -1
        self.play.on_click(lambda _: self._set_playing(True))
        self.pause.on_click(lambda _: self._set_playing(False))
        self.slider.on_update(self._seek)
        self._closed = threading.Event()
        self._period = 1.0 / publish_hz
        self._show(0)
        self._plot_all()
        self._thread = threading.Thread(target=self._run, name="replay", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def _capsules_at(self, k: int) -> CapsuleView:
        return CapsuleView.at(self.capsules, self.robot.model, self._data, np.asarray(self.rec.steps[k].q),
                              self.d_activation)

    def _set_playing(self, playing: bool) -> None:
        with self._lock:
            if playing and self._cursor >= self.t[-1]:
                self._cursor = 0.0
            self._playing = playing

    def _seek(self, event) -> None:
        if event.client is None:  # the playback moving the slider
            return
        with self._lock:
            self._cursor = float(self.slider.value)

    def index_at(self, t: float) -> int:
        return int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 1))

    def _show(self, k: int) -> None:
        step = self.rec.steps[k]
        q = np.asarray(step.q, dtype=float)
        with self.server.atomic():
            self.robot_view.update(q)
            self.goal_frame.position = q[:3]
            if step.goal_rpy is not None:
                self.goal_frame.wxyz = wxyz_from_rotation(pin.rpy.rpyToMatrix(*step.goal_rpy))
            self.capsule_layer.update(self._capsules_at(k), self.d_s, self.d_activation)
            if step.s_goal is not None:
                self.camera_layer.show_goal(self.robot.camera.to_pixels(np.asarray(step.s_goal)))
        s = np.asarray(step.s) if step.s is not None else self.world.features(q).s
        goal = np.asarray(step.s_goal) if step.s_goal is not None else None
        self.camera_layer.update_view(self.robot_view.camera_pose(q), s, None, goal)
        values = {
            "Recorded time (s)": f"{step.t:.2f}", "Run state": step.run_state,
            "Orientation error (deg)": (f"{np.degrees(step.orientation_error):.3f}"
                                        if np.isfinite(step.orientation_error) else "-"),
            "Feature error": f"{step.feature_error:.2e}", "Momentum |h|": f"{step.momentum_norm:.1e}",
            "Min distance (mm)": f"{step.min_distance * 1e3:.1f}" if np.isfinite(step.min_distance) else "-",
            "QP status": step.qp_status + (f" (relaxed: {', '.join(step.relaxed)})" if step.relaxed else ""),
            "Step time (ms)": f"{step.step_ms:.2f}",
        }
        for name, value in values.items():
            self.status[name].value = value
        self.shown_index = k

    def _plot_all(self) -> None:
        ts = self.series
        data = {"feature_error": ts["feature_error"], "orientation_error_deg": ts["orientation_error_deg"],
                "momentum": ts["momentum_norm"], "min_distance_mm": ts["min_distance_mm"],
                "prediction_gap_deg": ts["prediction_gap_deg"]}
        for key, handle in self.plots.items():
            handle.data = (self.t, np.where(np.isfinite(data[key]), data[key], np.nan))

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
