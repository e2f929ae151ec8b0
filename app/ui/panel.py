"""One browser's control panel. viser's `server.gui` is shared by every client, so each client gets its own
handles: the operator's are live, a watcher's are disabled (read-only) and only show the state.

Laid out for driving in a 900 px tall window: a one-line banner (run state, a stall or limit, the recording), who
holds control, Stop, the run buttons, and the targets beside them; then the status, the settings and the plots.
Every input turns into a command for the loop; nothing here decides what the robot does. A typed target commits
when the operator presses Enter or leaves the field (viser forms, `app.ui.page_script`), never a prefix of what is
being typed; a value that is not a number, or that the loop refuses, leaves the last committed target, with one
notification naming it, and the fields show that target again."""

from __future__ import annotations

import re
import time
from collections.abc import Callable

import numpy as np
import viser

from app.config.paths import ROOT
from app.server import commands as cmd
from app.server.snapshot import Snapshot
from app.ui import status as st
from app.ui.labels import CONTROLLER_LABELS, FEATURE_LABELS, MODE_LABELS, PLANNER_LABELS, SIMULATION_LABELS
from app.ui.page_script import page_script_html

EDIT_GRACE_S = 1.0  # a field typed in this recently is not overwritten by a target set elsewhere
PLOT_PERIOD_S = 0.25  # plots redraw at most this often: each redraw costs a software-rendering page a frame
HELP = ROOT / "docs" / "ui.md"
RUN_BUTTONS = (("Start", cmd.Start, "run: step the controller on simulation time toward the targets"),
               ("Pause", cmd.Pause, "freeze simulation time where it is"),
               ("Step", cmd.Step, "one control step (while paused)"),
               ("Reset", cmd.Reset, "back to the start pose q_d, at rest, paused"))


def _inverse(labels: dict[str, str]) -> dict[str, str]:
    return {v: k for k, v in labels.items()}


def _by_user(fn: Callable[[object], object]):
    """A viser callback for what a person did in the browser (the server setting a value fires the same callback).
    It runs on viser's event loop, in the order the browser sent its messages (plain callbacks run on a thread
    pool, out of order): a target typed and then Start arrive in that order."""

    async def callback(event) -> None:
        if event.client is not None:
            fn(event)

    return callback


def help_markdown(path=HELP) -> str:
    """docs/ui.md for the help window: links to other pages become their names (they are not served here)."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        return f"The help ({path}) cannot be read: {e.strerror or e}."
    return re.sub(r"\[([^\]]+)\]\((?!https?:)[^)]*\)", r"\1", text)


class Group:
    """Fields that commit together (a viser form): Enter in one, or leaving it (the page script), commits them."""

    def __init__(self, panel: ClientPanel, handles, digits: int, command: Callable[[list[float]], object]):
        self.panel, self.handles, self.digits, self.command = panel, list(handles), digits, command
        self.committed: list[float] | None = None  # what the loop holds
        self.written: list[str] = []  # what the fields were last set to
        self.submitted: list[str] = []  # what they held when last committed
        self.typed_at = -1e9
        for h in self.handles:
            h.on_update(_by_user(self._typed))

    def _typed(self, event) -> None:
        self.typed_at = time.monotonic()

    def pending(self) -> bool:
        """Typed but not committed (the fields differ from what they were last set to)."""
        typed = [str(h.value) for h in self.handles]
        return bool(self.written) and typed != self.written and typed != self.submitted

    def submit(self, event) -> None:
        self.submitted = [str(h.value) for h in self.handles]
        values = []
        for h in self.handles:
            try:
                value = float(str(h.value).strip())
            except ValueError:
                value = float("nan")
            if not np.isfinite(value):
                self.panel.refused(f"{h.label}: {h.value!r} is not a finite number")
                return
            values.append(value)
        if self.committed is not None and np.allclose(values, self.committed, rtol=0.0, atol=0.5 * 10 ** -self.digits):
            self.show(self.committed, force=True)  # normalise what was typed ("30.0" -> "30")
            return
        self.panel.send(self.command(values), self.panel.client)

    def show(self, values, force: bool = False) -> None:
        """The loop's values in the fields: when they change (unless typed into just now), or when forced."""
        values = [float(v) for v in values]
        changed = self.committed is None or not np.allclose(values, self.committed, rtol=0.0, atol=1e-9)
        self.committed = values
        typing = time.monotonic() - self.typed_at < EDIT_GRACE_S
        if force or (changed and not typing) or not self.written:
            self.written = [_text(v, self.digits) for v in values]
            for h, text in zip(self.handles, self.written, strict=True):
                h.value = text


class ClientPanel:
    def __init__(self, client: viser.ClientHandle, send: Callable[[object, viser.ClientHandle], None],
                 presets: dict[str, str], n_points: int, camera, on_show: Callable[[str, bool], None],
                 hand_over: Callable[[Snapshot, str], None] | None = None):
        """`on_show(layer, visible)`: the operator shows or hides a shared layer of the scene ("capsules",
        "plan")."""
        self.client = client
        self.send = send
        self.camera = camera
        self.hand_over = hand_over  # the app hands control to this browser once the operator has been idle
        self.fault = ""
        self.force_sync = True
        self._shown: dict[str, str] = {}
        self._shown_choice: tuple[str, ...] | None = None
        self._stopped = ""
        self._read_only: bool | None = None
        self._modal = None
        self._asked = ""
        self._last_plot = 0.0
        self.latency_ms: float | None = None
        self.image_goal = "-"
        gui = client.gui
        self.banner = gui.add_html(st.banner_html(_blank()))
        self.control_state = gui.add_markdown("**Orbit Teleop**")
        self.take = gui.add_button("Take control", icon=viser.Icon.HAND_GRAB,
                                   hint="drive the robot (when another browser holds control: ask it)")
        self.release = gui.add_button("Release control", visible=False,
                                      hint="let go: the robot comes to rest and waits")
        self.take.on_click(_by_user(lambda e: self._take()))
        self.release.on_click(_by_user(lambda e: send(cmd.ReleaseControl(), client)))
        self.stop = gui.add_button("Stop", color="red", icon=viser.Icon.PLAYER_STOP,
                                   hint="Escape key, anywhere on the page: brake to rest within the joint limits, "
                                        "then wait; the targets become where the robot came to rest")
        self.stop.on_click(self._clicked(cmd.Stop))
        self.buttons = {"Stop": self.stop}
        for label, command, hint in RUN_BUTTONS:
            b = gui.add_button(label, hint=hint)
            b.on_click(self._clicked(command, commit=label in ("Start", "Step")))
            self.buttons[label] = b
        self.stop_key = gui.add_command("Stop the robot", description="brake to rest (the Stop button)",
                                        hotkey="escape", icon=viser.Icon.PLAYER_STOP)
        self.stop_key.on_trigger(_by_user(lambda e: self._may_drive() and send(cmd.Stop(), client)))
        self.mode = gui.add_dropdown("Mode", tuple(MODE_LABELS.values()), initial_value=MODE_LABELS["base_orientation"],
                                     hint="what the robot servos to: its base orientation, the image points, or "
                                          "large turns by limb strokes")
        self.mode.on_update(_by_user(lambda e: send(cmd.SetMode(_inverse(MODE_LABELS)[self.mode.value]), client)))
        with gui.add_form("Target orientation (world)") as form:
            rpy = [gui.add_text(f"Target {a} (deg)", "0", hint=f"world {a} of the base the robot turns to; Enter or "
                                "leaving the field sets it") for a in ("roll", "pitch", "yaw")]
            self.hint = gui.add_markdown("")
        self.rpy = Group(self, rpy, 4, lambda v: cmd.SetOrientationTarget(tuple(np.radians(v))))
        form.on_submit(_by_user(self.rpy.submit))
        with gui.add_form("Target image points (px)", expand_by_default=False) as form:
            points = [gui.add_text(f"Point {k + 1} {c} (px)", "0", hint="desired image point, pixels from the top-left")
                      for k in range(n_points) for c in ("u", "v")]
        self.points = Group(self, points, 2, lambda v: cmd.SetFeatureTarget(
            self.camera.from_pixels(np.reshape(v, (-1, 2)))))
        form.on_submit(_by_user(self.points.submit))
        self.record = gui.add_button("Record", icon=viser.Icon.PLAYER_RECORD,
                                     hint="record the session from now on (the browser downloads the file at the end)")
        self.stop_record = gui.add_button("Stop recording", color="red", visible=False,
                                          hint="close the file (with its index) and download it")
        self.record.on_click(self._clicked(cmd.StartRecording))
        self.stop_record.on_click(self._clicked(cmd.StopRecording))

        with gui.add_folder("Status"):
            self.status = {name: gui.add_text(name, "", disabled=True, hint=hint, multiline=name in st.MULTILINE)
                           for name, hint in st.STATUS_FIELDS}
        with gui.add_folder("Settings", expand_by_default=False):
            self.controller = gui.add_dropdown("Controller", tuple(CONTROLLER_LABELS.values()),
                                               initial_value=CONTROLLER_LABELS["hierarchy"],
                                               hint="the paper's strict hierarchy, or the PlaCo baseline (at rest)")
            self.controller.on_update(_by_user(lambda e: send(
                cmd.SetController(_inverse(CONTROLLER_LABELS)[self.controller.value]), client)))
            self.simulation = gui.add_dropdown("Simulation", tuple(SIMULATION_LABELS.values()),
                                               initial_value=SIMULATION_LABELS["kinematic"],
                                               hint="kinematic, or zero-gravity MuJoCo dynamics (at rest)")
            self.simulation.on_update(_by_user(lambda e: send(
                cmd.SetSimulation(_inverse(SIMULATION_LABELS)[self.simulation.value]), client)))
            self.feature_source = gui.add_dropdown("Features", tuple(FEATURE_LABELS.values()),
                                                   initial_value=FEATURE_LABELS["projected"],
                                                   hint="image points projected from the model, or found in the "
                                                        "rendered camera image")
            self.feature_source.on_update(_by_user(lambda e: send(
                cmd.SetFeatureSource(_inverse(FEATURE_LABELS)[self.feature_source.value]), client)))
            self.show_capsules = gui.add_checkbox("Show capsules", True, hint="the collision capsules, coloured by "
                                                                              "distance (the scene is shared)")
            self.show_capsules.on_update(_by_user(lambda e: on_show("capsules", self.show_capsules.value)))
            self.planner = gui.add_dropdown("Planner", tuple(PLANNER_LABELS.values()),
                                            initial_value=PLANNER_LABELS["strokes"],
                                            hint="how large turns are planned: cyclic limb strokes, a plan of the "
                                                 "limbs over a 4 s horizon (MPC; also image targets that need a "
                                                 "turn of the body), or the one-shot task alone (at rest)")
            self.planner.on_update(_by_user(lambda e: send(
                cmd.SetPlanner(_inverse(PLANNER_LABELS)[self.planner.value]), client)))
            self.show_plan = gui.add_checkbox("Show plan", True, hint="the MPC planner's predicted base frames, "
                                                                      "from now to the target")
            self.show_plan.on_update(_by_user(lambda e: on_show("plan", self.show_plan.value)))
            with gui.add_form("Gains") as form:
                gains = [gui.add_text("lambda (1/s)", "1", hint="servoing gain"),
                         gui.add_text("k_posture (1/s)", "1", hint="posture gain (level 2)"),
                         gui.add_text("d_s (m)", "0.03", hint="the capsules' safety distance")]
            self.gains = Group(self, gains, 6, lambda v: cmd.SetGains(lambda_=v[0], k_posture=v[1], d_s=v[2]))
            form.on_submit(_by_user(self.gains.submit))
            with gui.add_form(None) as form:
                self.speed_field = gui.add_text("Speed (x real time)", "1", hint="simulation time per wall-clock time")
            self.speed = Group(self, [self.speed_field], 3, lambda v: cmd.SetSpeed(v[0]))
            form.on_submit(_by_user(self.speed.submit))
            with gui.add_form(None) as form:
                idle = gui.add_text("Control idle (s)", "60", hint="a browser that asks for control gets it once the "
                                                                 "operator has been idle this long")
            self.idle = Group(self, [idle], 1, lambda v: cmd.SetControlIdle(v[0]))
            form.on_submit(_by_user(self.idle.submit))
            names = tuple(presets) or ("(none)",)
            self.preset = gui.add_dropdown("Scenario", names, initial_value=names[0], hint="a scenario file: its mode, "
                                           "targets and settings, paused at q_d")
            self.load = gui.add_button("Load scenario", hint="load the scenario chosen above: paused at q_d")
        self.load.on_click(_by_user(lambda e: self.preset.value in presets and send(
            cmd.LoadScenario(presets[self.preset.value]), client)))
        with gui.add_folder("Plots"):
            self.plots = st.add_plots(gui, lambda key: st.plot_visible(key, None))
        self.help = gui.add_button("Help (docs/ui.md)", icon=viser.Icon.HELP,
                                   hint="how to drive the robot: this app's page of the documentation")
        self.help.on_click(_by_user(lambda e: self._show_help()))
        gui.add_command("Help: the browser app", description="docs/ui.md, in a window",
                        icon=viser.Icon.HELP).on_trigger(_by_user(lambda e: self._show_help()))
        self.script = gui.add_html(page_script_html())
        self.groups = (self.rpy, self.points, self.gains, self.speed, self.idle)
        self.inputs = [*self.buttons.values(), self.record, self.stop_record, self.mode, self.controller,
                       self.simulation, self.feature_source, *rpy, *points, *gains, self.speed_field, idle,
                       self.preset, self.load, self.show_capsules, self.planner, self.show_plan]
        # the scene is shared: only the operator hides a layer

    # --- events -> commands ----------------------------------------------------------------------------------
    def _may_drive(self) -> bool:
        return not self._read_only and not self.fault

    def _clicked(self, command, commit: bool = False):
        """A button; with `commit`, a field typed into is committed first. Clicking the button took the focus from
        the field, which commits it, but viser's client keeps one message in its 50 ms send throttle: an Enter and
        a click within 50 ms of a keystroke lose the Enter's commit. Stop never commits (it drops what was typed)."""

        def clicked(event) -> None:
            if commit:
                for group in self.groups:
                    if group.pending():
                        group.submit(event)
            self.send(command(), self.client)

        return _by_user(clicked)

    def _take(self) -> None:
        self.send(cmd.RequestControl() if self.take.label == "Request control" else cmd.TakeControl(), self.client)

    def refused(self, message: str) -> None:
        """A value refused (here, or by the loop): one notification, and every field back to what the loop holds."""
        self.notify("Refused", f"{message}; the last valid value is kept")
        self.force_sync = True

    def _show_help(self) -> None:
        with self.client.gui.add_modal("Help: the browser app (docs/ui.md)") as modal:
            self.client.gui.add_markdown(help_markdown())
            self.client.gui.add_button("Close").on_click(lambda _: modal.close())

    # --- snapshot -> what this browser shows ------------------------------------------------------------------
    def sync(self, snap: Snapshot, my_id: str, shown: dict[str, bool] | None = None) -> None:
        """Control state, inputs that changed elsewhere (or were refused); `shown`: the shared layers'
        visibility."""
        operator = snap.operator
        mine = operator == my_id
        read_only = not mine or bool(self.fault)
        if read_only != self._read_only:
            for h in self.inputs:
                h.disabled = read_only
            self.stop_key.disabled = read_only
            self._read_only = read_only
        self._sync_control(snap, my_id)
        shown = shown or {}
        for box, layer in ((self.show_capsules, "capsules"), (self.show_plan, "plan")):
            if box.value != shown.get(layer, True):
                box.value = shown.get(layer, True)
        self.record.visible = not snap.recording
        self.stop_record.visible = bool(snap.recording)
        # Set only when the loop's value changes (or a refusal asks): a choice the browser just made must not be
        # overwritten before its callback has read it.
        choice = (snap.mode, snap.controller, snap.sim, snap.feature_source, snap.planner)
        if self.force_sync or choice != self._shown_choice:
            self.mode.value = MODE_LABELS[snap.mode]
            self.controller.value = CONTROLLER_LABELS[snap.controller]
            self.planner.value = PLANNER_LABELS[snap.planner]
            self.simulation.value = SIMULATION_LABELS[snap.sim]
            self.feature_source.value = FEATURE_LABELS[snap.feature_source]
            self._shown_choice = choice
        force = self.force_sync or (bool(snap.stopped) and snap.stopped != self._stopped)  # a Stop: where it rests
        self._stopped = snap.stopped
        self.rpy.show(np.degrees(snap.goal_rpy), force)
        self.points.show(self.camera.to_pixels(snap.s_goal).ravel(), force)
        self.gains.show([snap.gains["lambda"], snap.gains["k_posture"], snap.gains["d_s"]], force)
        self.speed.show([snap.timing.speed], force)
        self.idle.show([snap.control_idle_s], force)
        self.hint.content = ("Enter or leaving a field sets it. Or drag the coloured rings at the robot's base "
                             "(the *target* frame shows the goal)." if mine and not self.fault else "")
        self.force_sync = False

    def _sync_control(self, snap: Snapshot, my_id: str) -> None:
        operator, asked = snap.operator, snap.control_request
        mine = operator == my_id
        self.take.visible = not mine
        self.release.visible = mine
        self.take.label = "Request control" if operator and not mine else "Take control"
        self.take.disabled = bool(self.fault) or (bool(asked) and not mine)
        self.control_state.content = (
            "**You are in control.**" if mine else
            "**Read-only**: asked the operator for control; it passes once the operator gives it, leaves, or is "
            f"idle for {snap.control_idle_s:g} s." if asked == my_id else
            "**Read-only**: another browser holds control (*Request control* asks for it)." if operator else
            "**Nobody holds control**: press *Take control* to drive the robot.")
        if asked == my_id and self.hand_over is not None:
            self.hand_over(snap, my_id)
        if self._asked == my_id and not asked and not mine:
            self.notify("Control", "the operator kept control")
        self._asked = asked
        want_modal = mine and bool(asked) and not self.fault
        if want_modal and self._modal is None:
            with self.client.gui.add_modal("Another browser asks for control") as modal:
                self.client.gui.add_markdown(f"Browser {asked} asks to drive the robot. Giving control brings the "
                                             "robot to rest first. If you do not answer, control passes after "
                                             f"{snap.control_idle_s:g} s without input from you.")
                give = self.client.gui.add_button("Give control", color="red")
                keep = self.client.gui.add_button("Keep control")
            give.on_click(_by_user(lambda e: self.send(cmd.GrantControl(), self.client)))
            keep.on_click(_by_user(lambda e: self.send(cmd.DenyControl(), self.client)))
            self._modal = modal
        elif not want_modal and self._modal is not None:
            self._modal.close()
            self._modal = None

    def show_status(self, snap: Snapshot) -> None:
        values = st.status_values(snap, self.image_goal, self.latency_ms, self.fault)
        for name, value in values.items():
            if self._shown.get(name) != value:
                self.status[name].value = value
                self._shown[name] = value
        banner = st.banner_html(snap, self.fault)
        if self._shown.get("banner") != banner:
            self.banner.content = banner
            self._shown["banner"] = banner
        for plot in st.PLOTS:
            self.plots[plot.key].visible = st.plot_visible(plot.key, snap)

    def show_plots(self, t: np.ndarray, series: dict[str, np.ndarray]) -> None:
        now = time.monotonic()
        if now - self._last_plot < PLOT_PERIOD_S:
            return
        self._last_plot = now
        for plot in st.PLOTS:
            handle = self.plots[plot.key]
            data = st.plot_data(t, series[plot.key], plot) if handle.visible and len(t) else None
            if data is not None:
                handle.data = data

    def show_fault(self, title: str, body: str) -> None:
        """The robot is gone (the loop process died): a notification that stays, the banner and the run state say
        so, and every control is disabled."""
        self.fault = body
        for h in (*self.inputs, self.take, self.release):
            h.disabled = True
        self.stop_key.disabled = True
        self._read_only = True
        self.client.add_notification(title, body, auto_close_seconds=None, with_close_button=True, color="red")
        self.control_state.content = f"**{title}**: {body}"
        self.banner.content = self._shown["banner"] = st.banner_html(_blank(), body)
        self.status["Run state"].value = self._shown["Run state"] = st.run_state(_blank(), body)

    def notify(self, title: str, body: str, error: bool = True) -> None:
        self.client.add_notification(title, body, auto_close_seconds=6.0, color="red" if error else "blue")


def _blank() -> Snapshot:
    """A snapshot of nothing, for what is shown before the first one (and after the loop is gone)."""
    z = np.zeros(0)
    return Snapshot(t=0.0, steps=0, dt=0.0, run_state="paused", mode="base_orientation", controller="hierarchy",
                    robot="", scenario="interactive", q=z, v=z, goal_rpy=np.zeros(3), target_rpy=np.zeros(3),
                    orientation_error=0.0, s=z, s_visible=z, s_goal=z, s_cmd=z, feature_error=0.0,
                    momentum_norm=0.0, momentum_residual=0.0, min_distance=float("inf"), qp_status="", relaxed=(),
                    active=(), stalled="", step_ms=0.0, gains={}, message="", operator="", recording="",
                    board=np.zeros((4, 3)))


def _text(value: float, digits: int) -> str:
    """A number as the operator would type it: no trailing zeros, no "-0"."""
    text = f"{round(float(value), digits):.{digits}f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text
