"""One browser's control panel. viser's `server.gui` is shared by every client, so each client gets its own
handles: the operator's are live, a watcher's are disabled (read-only) and only show the state.

Every input turns into a command for the loop; nothing here decides what the robot does. A value the loop
refuses comes back as a notification, and the input snaps back to the loop's last valid value."""

from __future__ import annotations

import re
import time
from collections.abc import Callable

import numpy as np
import viser
import viser.uplot as uplot

from app.server import commands as cmd
from app.server.session import CONTROLLER_LABELS, MODE_LABELS
from app.server.snapshot import Snapshot
from app.sim.factory import FEATURE_LABELS, SIMULATION_LABELS

EDIT_GRACE_S = 1.0  # a half-typed number ("-", "1e") may wait this long; a field being typed is not overwritten
NUMBER_PREFIX = re.compile(r"^[+-]?(\d+\.?\d*|\.\d*)?([eE][+-]?\d*)?$")
STATUS_FIELDS = ("Run state", "Recording", "Orientation error (deg)", "Feature error", "Momentum |h|",
                 "Min distance (mm)", "QP status", "Strokes", "Camera", "Dynamic vs prediction (deg)", "Step time (ms)",
                 "Real-time factor", "Loop period p99 (ms)", "Simulation time (s)")
PLOTS = (("feature_error", "Feature error |s - s_d|"), ("orientation_error_deg", "Orientation error (deg)"),
         ("momentum", "Momentum |h|"), ("min_distance_mm", "Min capsule distance (mm)"),
         ("prediction_gap_deg", "Dynamic vs kinematic base (deg)"))


def _inverse(labels: dict[str, str]) -> dict[str, str]:
    return {v: k for k, v in labels.items()}


class ClientPanel:
    def __init__(self, client: viser.ClientHandle, send: Callable[[object, viser.ClientHandle], None],
                 presets: dict[str, str], n_points: int, camera, on_capsules: Callable[[bool], None]):
        self.client = client
        self.send = send
        self.camera = camera
        self._shown_goal_rpy: np.ndarray | None = None
        self._shown_goal_px: np.ndarray | None = None
        self._shown_gains: dict[str, float] = {}
        self._shown_speed: float | None = None
        self._shown_choice: tuple[str, ...] | None = None
        self._edited_at: dict[str, float] = {}
        self._incomplete: dict[str, tuple[float, object]] = {}
        self.force_sync = True
        gui = client.gui
        self.control_state = gui.add_markdown("**Orbit Teleop**")
        self.take = gui.add_button("Take control", icon=viser.Icon.HAND_GRAB)
        self.release = gui.add_button("Release control", visible=False)
        self.take.on_click(lambda e: self._user(e) and send(cmd.TakeControl(), client))
        self.release.on_click(lambda e: self._user(e) and send(cmd.ReleaseControl(), client))

        self.buttons = {}
        for label, command in (("Start", cmd.Start), ("Pause", cmd.Pause), ("Stop", cmd.Stop), ("Reset", cmd.Reset),
                               ("Step", cmd.Step)):
            b = gui.add_button(label, color="red" if label == "Stop" else None)
            b.on_click(self._clicked(command))
            self.buttons[label] = b
        self.record = gui.add_button("Record", icon=viser.Icon.PLAYER_RECORD)
        self.stop_record = gui.add_button("Stop recording", color="red", visible=False)
        self.record.on_click(self._clicked(cmd.StartRecording))
        self.stop_record.on_click(self._clicked(cmd.StopRecording))
        self.mode = gui.add_dropdown("Mode", tuple(MODE_LABELS.values()), initial_value=MODE_LABELS["base_orientation"])
        self.mode.on_update(lambda e: self._user(e) and send(cmd.SetMode(_inverse(MODE_LABELS)[self.mode.value]),
                                                              client))
        self.controller = gui.add_dropdown("Controller", tuple(CONTROLLER_LABELS.values()),
                                           initial_value=CONTROLLER_LABELS["hierarchy"])
        self.controller.on_update(lambda e: self._user(e) and send(
            cmd.SetController(_inverse(CONTROLLER_LABELS)[self.controller.value]), client))
        self.simulation = gui.add_dropdown("Simulation", tuple(SIMULATION_LABELS.values()),
                                           initial_value=SIMULATION_LABELS["kinematic"])
        self.simulation.on_update(lambda e: self._user(e) and send(
            cmd.SetSimulation(_inverse(SIMULATION_LABELS)[self.simulation.value]), client))
        self.feature_source = gui.add_dropdown("Features", tuple(FEATURE_LABELS.values()),
                                               initial_value=FEATURE_LABELS["projected"])
        self.feature_source.on_update(lambda e: self._user(e) and send(
            cmd.SetFeatureSource(_inverse(FEATURE_LABELS)[self.feature_source.value]), client))

        with gui.add_folder("Status"):
            self.status = {name: gui.add_text(name, "", disabled=True) for name in STATUS_FIELDS}
            self.stall = gui.add_markdown("")
        with gui.add_folder("Target orientation (world)"):
            self.rpy = [gui.add_text(f"Target {a} (deg)", "0") for a in ("roll", "pitch", "yaw")]
        for h in self.rpy:
            h.on_update(self._rpy_changed)
        with gui.add_folder("Target image points (px)", expand_by_default=False):
            self.points = [(gui.add_text(f"Point {k + 1} u (px)", "0"), gui.add_text(f"Point {k + 1} v (px)", "0"))
                           for k in range(n_points)]
        for u, v in self.points:
            u.on_update(self._points_changed)
            v.on_update(self._points_changed)
        with gui.add_folder("Gains", expand_by_default=False):
            self.gains = {"lambda": gui.add_text("lambda", "1"), "k_posture": gui.add_text("k_posture", "1"),
                          "d_s": gui.add_text("d_s (m)", "0.03")}
            self.speed = gui.add_text("Speed (x real time)", "1")
        for key, h in self.gains.items():
            h.on_update(self._gain_changed(key))
        self.speed.on_update(self._speed_changed)
        with gui.add_folder("Scenario presets", expand_by_default=False):
            names = tuple(presets) or ("(none)",)
            self.preset = gui.add_dropdown("Scenario", names, initial_value=names[0])
            self.load = gui.add_button("Load scenario")
        self.load.on_click(lambda e: self._user(e) and self.preset.value in presets and send(
            cmd.LoadScenario(presets[self.preset.value]), client))
        self.show_capsules = gui.add_checkbox("Show capsules", True)
        self.show_capsules.on_update(lambda e: self._user(e) and on_capsules(self.show_capsules.value))

        with gui.add_folder("Plots"):
            self.plots = {}
            for key, title in PLOTS:
                self.plots[key] = gui.add_uplot(
                    (np.zeros(1), np.zeros(1)), (uplot.Series(label="t (s)"), uplot.Series(label=title, stroke="red")),
                    title=title, scales={"x": uplot.Scale(time=False), "y": uplot.Scale(auto=True)}, aspect=2.0)
        self.inputs = [*self.buttons.values(), self.record, self.stop_record, self.mode, self.controller,
                       self.simulation, self.feature_source, *self.rpy,
                       *[h for pair in self.points for h in pair], *self.gains.values(), self.speed, self.preset,
                       self.load, self.show_capsules]  # the scene is shared: only the operator hides the capsules
        self._read_only: bool | None = None

    # --- events -> commands ----------------------------------------------------------------------------------
    @staticmethod
    def _user(event) -> bool:
        """Only what a person did in the browser is sent (the server setting a value fires the same callback)."""
        return event.client is not None

    def _clicked(self, command):
        def callback(event) -> None:
            if self._user(event):
                self.send(command(), self.client)
        return callback

    def _parse(self, group: str, handles) -> list[float] | None:
        """The typed numbers, or None. A field that cannot become a number is refused at once (notification,
        the last valid value back); one that still may ("-", "1e") waits `EDIT_GRACE_S` for the rest."""
        now = time.monotonic()
        self._edited_at[group] = now
        values = []
        for h in handles:
            text = str(h.value).strip()
            try:
                value = float(text)
            except ValueError:
                value = None
            if value is not None and np.isfinite(value):
                values.append(value)
                continue
            if value is None and NUMBER_PREFIX.match(text):
                self._incomplete[group] = (now, h)
                return None
            self._refuse(h)
            return None
        self._incomplete.pop(group, None)
        return values

    def _refuse(self, h) -> None:
        self.notify("Refused", f"{h.label}: {h.value!r} is not a finite number; the last valid value is kept")
        self.force_sync = True

    def expire_edits(self) -> None:
        """Refuses fields left half-typed for longer than `EDIT_GRACE_S` (called by the publisher)."""
        now = time.monotonic()
        for group, (t, h) in list(self._incomplete.items()):
            if now - t > EDIT_GRACE_S:
                del self._incomplete[group]
                self._refuse(h)

    def _editing(self, group: str) -> bool:
        return time.monotonic() - self._edited_at.get(group, -1e9) < EDIT_GRACE_S

    def _rpy_changed(self, event) -> None:
        if self._user(event) and (values := self._parse("rpy", self.rpy)) is not None:
            self.send(cmd.SetOrientationTarget(tuple(np.radians(values))), self.client)

    def _points_changed(self, event) -> None:
        handles = [h for pair in self.points for h in pair]
        if self._user(event) and (values := self._parse("points", handles)) is not None:
            self.send(cmd.SetFeatureTarget(self.camera.from_pixels(np.reshape(values, (-1, 2)))), self.client)

    def _gain_changed(self, key: str):
        def callback(event) -> None:
            if self._user(event) and (values := self._parse(key, [self.gains[key]])) is not None:
                name = {"lambda": "lambda_", "k_posture": "k_posture", "d_s": "d_s"}[key]
                self.send(cmd.SetGains(**{name: values[0]}), self.client)
        return callback

    def _speed_changed(self, event) -> None:
        if self._user(event) and (values := self._parse("speed", [self.speed])) is not None:
            self.send(cmd.SetSpeed(values[0]), self.client)

    # --- snapshot -> what this browser shows ------------------------------------------------------------------
    def sync(self, snap: Snapshot, my_id: str, capsules_visible: bool = True) -> None:
        """Control state, inputs that changed elsewhere (or were refused), and the status fields."""
        operator = snap.operator
        read_only = operator != my_id
        if read_only != self._read_only:
            for h in self.inputs:
                h.disabled = read_only
            self._read_only = read_only
        self.take.visible = operator != my_id
        self.take.disabled = bool(operator) and operator != my_id
        self.release.visible = operator == my_id
        self.control_state.content = ("**You are in control.**" if operator == my_id else
                                      "**Read-only**: another browser holds control." if operator else
                                      "**Nobody holds control**: press *Take control* to drive the robot.")
        self.show_capsules.value = capsules_visible
        self.record.visible = not snap.recording
        self.stop_record.visible = bool(snap.recording)
        # Set only when the loop's value changes (or a refusal asks): a choice the browser just made must not be
        # overwritten before its callback has read it.
        choice = (snap.mode, snap.controller, snap.sim, snap.feature_source)
        if self.force_sync or choice != self._shown_choice:
            self.mode.value = MODE_LABELS[snap.mode]
            self.controller.value = CONTROLLER_LABELS[snap.controller]
            self.simulation.value = SIMULATION_LABELS[snap.sim]
            self.feature_source.value = FEATURE_LABELS[snap.feature_source]
            self._shown_choice = choice
        goal_deg = np.degrees(snap.goal_rpy)
        changed = self._shown_goal_rpy is None or np.max(np.abs(goal_deg - self._shown_goal_rpy)) > 1e-6
        if self.force_sync or (changed and not self._editing("rpy")):
            for h, value in zip(self.rpy, goal_deg, strict=True):
                h.value = _text(value, 4)
            self._shown_goal_rpy = goal_deg
        goal_px = self.camera.to_pixels(snap.s_goal)
        changed = self._shown_goal_px is None or np.max(np.abs(goal_px - self._shown_goal_px)) > 1e-6
        if self.force_sync or (changed and not self._editing("points")):
            for (u, v), p in zip(self.points, goal_px, strict=True):
                u.value, v.value = _text(p[0], 2), _text(p[1], 2)
            self._shown_goal_px = goal_px
        if self.force_sync or snap.gains != self._shown_gains:
            for key, h in self.gains.items():
                if self.force_sync or not self._editing(key):
                    h.value = _text(snap.gains[key], 6)
            self._shown_gains = dict(snap.gains)
        if self.force_sync or (self._shown_speed != snap.timing.speed and not self._editing("speed")):
            self.speed.value = _text(snap.timing.speed, 3)
            self._shown_speed = snap.timing.speed
        self.force_sync = False

    def show_status(self, snap: Snapshot) -> None:
        active = ", ".join(snap.active[:4]) + (" ..." if len(snap.active) > 4 else "")
        qp = f"relaxed: {', '.join(snap.relaxed)}" if snap.relaxed else snap.qp_status
        qp += f"; binding: {active}" if active else ""
        values = {
            "Run state": snap.run_state + (f" ({snap.scenario})" if snap.scenario != "interactive" else ""),
            "Recording": snap.recording or "off",
            "Orientation error (deg)": f"{np.degrees(snap.orientation_error):.3f}",
            "Feature error": f"{snap.feature_error:.2e}" if snap.mode == "visual_servoing" else "-",
            "Momentum |h|": f"{snap.momentum_norm:.1e}",
            "Min distance (mm)": f"{snap.min_distance * 1e3:.1f}" if np.isfinite(snap.min_distance) else "-",
            "QP status": qp,
            "Strokes": snap.strokes or "-",
            "Camera": (snap.camera_message or "all 4 markers found") if snap.feature_source == "rendered"
            else "projected (no image)",
            "Dynamic vs prediction (deg)": f"{np.degrees(snap.prediction_gap):.4f}" if snap.sim == "dynamic" else "-",
            "Step time (ms)": f"{snap.step_ms:.2f}",
            "Real-time factor": f"{snap.timing.real_time_factor:.2f}" if snap.run_state != "paused" else "paused",
            "Loop period p99 (ms)": f"{snap.timing.period_ms_p99:.2f}",
            "Simulation time (s)": f"{snap.t:.2f}",
        }
        for name, value in values.items():
            self.status[name].value = value
        self.stall.content = f"**{snap.stalled}**" if snap.stalled else ""

    def show_plots(self, t: np.ndarray, series: dict[str, np.ndarray]) -> None:
        if len(t) < 2:
            return
        for key, handle in self.plots.items():
            handle.data = (t, series[key])

    def notify(self, title: str, body: str, error: bool = True) -> None:
        self.client.add_notification(title, body, auto_close_seconds=6.0, color="red" if error else "blue")


def _text(value: float, digits: int) -> str:
    """A number as the operator would type it: no trailing zeros, no "-0"."""
    text = f"{round(float(value), digits):.{digits}f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text
