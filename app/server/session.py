"""A teleoperation session: the rig of a scenario (`app.rig`), driven by an operator's commands between steps.

The rig owns the robot's state and the step; the session owns what an operator adds: the run state, who holds
control, the scenario's timeline of goal changes, the stall watch, and what is shown (the snapshot). It has no
clock, no thread and no UI: the loop (`app.server.loop`) steps it at a fixed rate and applies commands between
steps, and tests drive it directly.

Run states: `paused` (simulation time frozen; `Step` advances it), `running`, and `stopping` (coming to rest
under the same constraints, then `paused` with the targets seeded from where the robot stopped). A pause that a
Stop ended in is `stopped` for the operator (`Snapshot.stopped`, until the next Start, Step or Reset): a Stop
looks different from a Pause, and says how long the braking took.

Who drives (one browser at a time, watchers that ask for control) is `app.server.control`.

An operator's goal (an orientation, or image points) is shaped: the target the controller tracks moves toward
it at a bounded rate (`TargetLimits`, see `app.rig`). A scenario's own goals are applied as the headless runner
applies them, so a session of a scenario, started and stepped, is the headless run step for step.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from app.config.controller import CONTROLLERS, PLANNERS, check_mode, is_orientation
from app.config.errors import ConfigError, Refusal
from app.config.fields import check_float
from app.config.scenario import FEATURE_SOURCES, MAX_ANGLE_DEG, SIMULATIONS, Scenario, load_scenario
from app.control.reorient import orientation_waypoints
from app.model.capsules import CapsuleSet
from app.model.robot_model import RobotModel
from app.planner.factory import planner_process
from app.record.records import StepRecord
from app.rig import Rig, TargetRates, check_features_in_image, scenario_goals
from app.server import commands as cmd
from app.server.control import Seat
from app.server.snapshot import CapsuleView, PlannerView, Snapshot

PLACO_MODES = "the PlaCo baseline runs the base-orientation and visual-servoing modes, not reorient (the gaits are " \
              "the hierarchy's)"


@dataclass(frozen=True)
class TargetLimits(TargetRates):
    """How fast the controller's targets may follow the operator's goals, when a Stop is done, and what counts
    as a stall."""

    rest_speed: float = 1e-4  # rad/s: a Stop is done when every joint is slower than this
    stall_window_s: float = 1.5
    stall_tolerance_rad: float = np.radians(0.5)
    stall_feature_tolerance: float = 2e-3
    stall_check_hz: float = 100.0  # the stall watch looks at the error at most this often
    control_idle_s: float = 60.0  # an operator idle this long (s) loses control to a browser that asked for it


class TeleopSession:
    def __init__(self, scenario: Scenario, robot: RobotModel | None = None, limits: TargetLimits | None = None,
                 use_scenario_target: bool = False, plans=planner_process):
        self.plans = plans  # where the MPC planner's plans come from: its process beside the loop, by default
        self.robot = robot or RobotModel.load(scenario.robot)
        cfg = self.robot.config
        self._view_capsules = CapsuleSet(self.robot.model, cfg.capsules, cfg.pairs)
        self._view_data = self.robot.model.createData()
        self._rest_distance: tuple[bytes | None, float] = (None, float("inf"))  # (q, min distance) before a step
        self.rig: Rig | None = None
        self.limits = limits or TargetLimits()
        self.seat = Seat(self.limits.control_idle_s)  # who drives
        self.recording = ""  # the file being recorded (the loop's recorder sets it), shown in snapshots
        self.advances = 0  # steps since the session began, never reset: what recorded plan answers are keyed by
        self._load(scenario, use_scenario_target)

    # --- setup -----------------------------------------------------------------------------------------------
    def _load(self, scenario: Scenario, use_target: bool) -> None:
        if scenario.robot != self.robot.config.name:
            raise ConfigError("robot", f"the scenario is for {scenario.robot!r}, this session runs "
                                       f"{self.robot.config.name!r}", scenario.source)
        rig = Rig(scenario, self.robot, self.limits, plans=self.plans)
        try:
            goals = scenario_goals(scenario, rig.world) if use_target else []
        except ConfigError:
            rig.close()
            raise
        if self.rig is not None:
            self.rig.close()
        self.rig = rig
        self.scenario = scenario
        self._reset_state()
        if goals:
            goal = goals[0][1]
            rig.set_goal(goal.value, goal.waypoints)
        self._timeline = goals[1:]  # (step, goal): a scenario's changes, at the step their time falls on
        self.message = f"loaded {scenario.name}"

    def _reset_state(self) -> None:
        self.rig.reset()
        self.plan_events = 0  # the live planner's answers since the robot was at q_d (see plan_event)
        self.run_state = "paused"
        self._pending_steps = 0
        self._stop_from_t = 0.0
        self.stopped = ""  # what the Stop that paused the session did, until it moves again
        self._image_frame = -1
        self._image = None
        self._errors: deque[tuple[float, float]] = deque()
        self.stalled = ""
        self.message = ""

    def close(self) -> None:
        """What the rig started (the MPC planner's process, a renderer) stops."""
        self.rig.close()

    def plan_event(self) -> dict | None:
        """The live planner's answer in the last step, when a recording keeps it (`recorded_answer`), with the
        step it belongs to; counted since the robot was last at `q_d` (a replay rebuilds the state before a
        recording from the commands alone: it cannot once plans moved the robot)."""
        recorded = getattr(self.rig.controller, "recorded_answer", None)
        event = recorded() if recorded is not None else None
        if event is not None:
            self.plan_events += 1
            event.update(step=self.advances, t=self.rig.t)
        return event

    def recording_starts(self) -> int:
        """A recording starts now: the live planner's next answer is kept whatever it says; the answers since
        the robot was last at `q_d` (a replay of this recording needs them, and they are not in it)."""
        keep = getattr(self.rig.controller, "keep_next_answer", None)
        if keep is not None:
            keep()
        return self.plan_events

    def planner_health(self) -> str:
        """"" unless the MPC planner's process is starting or gone (why): the loop looks a few times a second,
        paused or not, and publishes a change at once."""
        health = getattr(self.rig.controller, "health", None)
        return health() if health is not None else ""

    # --- the state, read (the rig owns it) ----------------------------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        return self.rig.q

    @property
    def v(self) -> np.ndarray:
        return self.rig.v

    @property
    def t(self) -> float:
        return self.rig.t

    @property
    def steps(self) -> int:
        return self.rig.steps

    @property
    def operator(self) -> str:
        """The client holding control ("": nobody; the local process is always obeyed)."""
        return self.seat.operator

    @property
    def mode(self) -> str:
        return self.rig.mode

    @property
    def settings(self):
        return self.rig.settings

    @property
    def controller(self):
        return self.rig.controller

    def base_rotation(self) -> np.ndarray:
        return self.rig.base_rotation()

    # --- commands ----------------------------------------------------------------------------------------------
    def apply(self, command, sender: str = "") -> str:
        """Applies one command between steps; returns what happened. Raises Refusal (state unchanged).

        `sender` names a remote client (a browser): it must hold control (`TakeControl`) to command anything.
        The empty sender is the local process (a script or a test) and is always obeyed.
        """
        seated = self.seat.apply(command, sender)
        if seated is not None:
            message, stop = seated
            return message + ": " + self._on_Stop(cmd.Stop()) if stop else message
        self.check_sender(sender, type(command).__name__)
        handler = getattr(self, f"_on_{type(command).__name__}", None)
        if handler is None:
            raise Refusal("command", f"unknown command {type(command).__name__}")
        return handler(command)

    def check_sender(self, sender: str, what: str) -> None:
        self.seat.check(sender, what)

    def _on_Start(self, c: cmd.Start) -> str:
        self.run_state = "running"
        self.stopped = ""
        return "running"

    def _on_Pause(self, c: cmd.Pause) -> str:
        if self.run_state == "stopping":
            return "stopping: the robot is coming to rest first"
        self.run_state = "paused"
        self._pending_steps = 0
        self.stopped = ""
        return "paused"

    def _on_Stop(self, c: cmd.Stop) -> str:
        if self.run_state == "stopping":
            return "stopping"
        if self.at_rest():
            self.run_state = "paused"
            self._pending_steps = 0
            self._seed_targets()
            self.stopped = self.message = "stopped: at rest"
            return "stopped"
        self.run_state = "stopping"
        self._stop_from_t = self.t
        return "stopping"

    def _on_Reset(self, c: cmd.Reset) -> str:
        self._reset_state()
        self._timeline = []
        return "reset to q_d"

    def _on_Step(self, c: cmd.Step) -> str:
        n = int(check_float("steps", c.n, minimum=1, maximum=10_000, error=Refusal))
        if self.run_state != "paused":
            raise Refusal("Step", "steps one control step at a time only while paused")
        self._pending_steps += n
        self.stopped = ""
        return f"stepping {n}"

    def _on_SetMode(self, c: cmd.SetMode) -> str:
        mode = check_mode(c.mode, Refusal)
        if mode == self.mode:
            return f"mode {mode}"
        if self.rig.controller_name == "placo" and mode == "reorient":
            raise Refusal("Mode", PLACO_MODES)
        self.rig.set_mode(mode)
        self._clear_stall()
        return f"mode {mode}"

    def _on_SetController(self, c: cmd.SetController) -> str:
        if c.name not in CONTROLLERS:
            raise Refusal("Controller", f"unknown controller {c.name!r} (known: {', '.join(CONTROLLERS)})")
        if c.name == self.rig.controller_name:
            return f"controller {c.name}"
        if c.name == "placo" and self.mode == "reorient":
            raise Refusal("Controller", PLACO_MODES)
        if not self.at_rest():
            raise Refusal("Controller", "stop the robot before switching controllers (it would start from "
                                            "rest and jump)")
        self.rig.set_controller(c.name)
        return f"controller {c.name}"

    def _on_SetPlanner(self, c: cmd.SetPlanner) -> str:
        if c.name not in PLANNERS:
            raise Refusal("Planner", f"unknown planner {c.name!r} (known: {', '.join(PLANNERS)})")
        if c.name == self.rig.scenario.planner:
            return f"planner {c.name}"
        if c.name == "mpc" and self.rig.controller_name == "placo":
            raise Refusal("Planner", "the PlaCo baseline has no MPC planner: switch Controller to the strict "
                                     "hierarchy first")
        if not self.at_rest():
            raise Refusal("Planner", "stop the robot before switching planners (the new one starts from rest)")
        self.rig.set_planner(c.name)
        return f"planner {c.name}"

    def _on_SetSimulation(self, c: cmd.SetSimulation) -> str:
        if c.name not in SIMULATIONS:
            raise Refusal("Simulation", f"unknown simulation {c.name!r} (known: {', '.join(SIMULATIONS)})")
        if c.name == self.rig.sim_name:
            return f"simulation {c.name}"
        if not self.at_rest():
            raise Refusal("Simulation", "stop the robot before switching simulations")
        self.rig.set_simulation(c.name)
        return f"simulation {c.name}"

    def _on_SetFeatureSource(self, c: cmd.SetFeatureSource) -> str:
        if c.name not in FEATURE_SOURCES:
            raise Refusal("Features", f"unknown feature source {c.name!r} (known: {', '.join(FEATURE_SOURCES)})")
        if c.name != self.rig.feature_source:
            self.rig.set_feature_source(c.name)
        return f"features {c.name}"

    def _on_SetOrientationTarget(self, c: cmd.SetOrientationTarget) -> str:
        rpy = cmd.as_finite("Target roll/pitch/yaw", c.rpy, (3,))
        for axis, angle in zip(("roll", "pitch", "yaw"), rpy, strict=True):
            if abs(angle) > np.radians(MAX_ANGLE_DEG):
                raise Refusal(f"Target {axis} (deg)", f"{np.degrees(angle):g} is beyond +-{MAX_ANGLE_DEG:g} deg")
        R = pin.rpy.rpyToMatrix(*rpy)
        if not is_orientation(self.mode):  # kept for the display; the orientation modes seed their own
            self.rig.R_goal = R
            return "orientation goal set (used in an orientation mode)"
        # A turn beyond 150 deg about one world axis (360 deg yaw is the start orientation as a matrix): waypoints
        # along the way, handed to the reorientation planner
        waypoints = orientation_waypoints(np.eye(3), np.asarray(rpy, dtype=float))
        self.rig.set_goal(R, waypoints, shaped=True)
        self._clear_stall()
        return "orientation goal set" + (f" ({len(waypoints)} waypoints)" if waypoints else "")

    def _on_SetFeatureTarget(self, c: cmd.SetFeatureTarget) -> str:
        if self.mode != "visual_servoing":
            raise Refusal("desired features", "switch Mode to visual servoing first")
        s_d = cmd.as_finite("desired features", c.s_d, self.rig.s_goal.shape)
        check_features_in_image(s_d, self.robot.camera, 0.0, "desired features", error=Refusal)
        self.rig.set_goal(s_d, shaped=True)
        self._clear_stall()
        return "feature goal set"

    def _on_SetGains(self, c: cmd.SetGains) -> str:
        values = {k: v for k, v in (("lambda_", c.lambda_), ("k_posture", c.k_posture), ("d_s", c.d_s))
                  if v is not None}
        names = {"lambda_": "lambda", "k_posture": "k_posture", "d_s": "d_s"}
        limits = {"lambda_": dict(positive=True, maximum=100.0), "k_posture": dict(minimum=0.0, maximum=100.0),
                  "d_s": dict(minimum=0.0, maximum=self.settings.d_activation - 1e-3)}
        for key, value in values.items():  # every controller gets the same checks, all before any is applied
            cmd.as_finite(names[key], value, ())
            values[key] = check_float(names[key], value, **limits[key], error=Refusal)
        self.controller.set_gains(**values)
        self.rig.settings = dataclasses.replace(self.settings, **values)
        return "gains " + ", ".join(f"{names[k]}={v:g}" for k, v in values.items())

    def _on_LoadScenario(self, c: cmd.LoadScenario) -> str:
        self.load(load_scenario(c.path))
        return self.message

    def load(self, scenario: Scenario) -> None:
        """A scenario's mode, controller, settings, board and goal; paused at `q_d`."""
        self._load(scenario, use_target=True)

    # --- stepping ----------------------------------------------------------------------------------------------
    def wants_step(self) -> bool:
        return self.run_state in ("running", "stopping") or self._pending_steps > 0

    def at_rest(self) -> bool:
        return bool(np.max(np.abs(self.rig.v[6:]), initial=0.0) < self.limits.rest_speed)

    def advance(self) -> bool:
        """One control step if the run state asks for one. Returns whether time advanced."""
        if not self.wants_step():
            return False
        if self._pending_steps > 0:
            self._pending_steps -= 1
        self.advances += 1
        rig = self.rig
        stopping = self.run_state == "stopping"
        while self._timeline and rig.steps >= self._timeline[0][0] and not stopping:
            goal = self._timeline.pop(0)[1]
            rig.set_goal(goal.value, goal.waypoints)
            self._clear_stall()
        rig.step(hold=stopping)
        self._watch_stall()
        if stopping and self.at_rest():
            self.run_state = "paused"
            rig.v = np.zeros_like(rig.v)
            rig.controller.reset(rig.q, rig.features if rig.servoing else None)
            self._seed_targets()
            self.stopped = self.message = f"stopped: at rest after {rig.t - self._stop_from_t:.2f} s of braking"
        return True

    def _seed_targets(self) -> None:
        self.rig.seed_targets()
        self._clear_stall()

    def _clear_stall(self) -> None:
        self._errors.clear()
        self.stalled = ""

    # --- what is shown -------------------------------------------------------------------------------------------
    def orientation_error(self) -> float:
        """Angle (rad) between the base and the operator's goal."""
        return self.rig.orientation_error()

    def feature_error(self) -> float:
        return self.rig.feature_error()

    def _watch_stall(self) -> None:
        """A goal the robot no longer gets closer to, with some constraint binding: say which, not silence. It
        looks at the error at most `stall_check_hz` times a second of simulation time: a stall takes seconds."""
        if self.run_state != "running":
            return
        rig = self.rig
        if getattr(rig.controller, "stroking", False):  # reorienting with strokes: progress comes per cycle
            self._clear_stall()
            return
        every = max(1, round(1.0 / (self.limits.stall_check_hz * rig.settings.dt)))
        if rig.steps % every:
            return
        orientation = is_orientation(self.mode)
        err = rig.error()
        tol = self.limits.stall_tolerance_rad if orientation else self.limits.stall_feature_tolerance
        t = rig.t
        self._errors.append((t, err))
        while self._errors and self._errors[0][0] < t - self.limits.stall_window_s:
            self._errors.popleft()
        t0, e0 = self._errors[0]
        if err < tol or not rig.target_settled() or t - t0 < 0.9 * self.limits.stall_window_s:
            self.stalled = ""
            return
        if e0 - err < 0.02 * e0:
            active = rig.controller.active_constraints()
            limits = [a.split(":", 1)[1] for a in active if a.startswith("position:")]
            pairs = [a.split(":", 1)[1] for a in active if a.startswith("collision:")]
            if limits:
                self.stalled = "stalled at joint limits: " + _first(limits)
            elif pairs:
                self.stalled = "stalled at the collision margin: " + _first(pairs)
            else:
                self.stalled = "stalled: no progress toward the target"
        else:
            self.stalled = ""

    def packed_step_record(self) -> tuple:
        """The last step as the loop queues it to the recorder (the rig's one record builder)."""
        return self.rig.packed_record(self.run_state)

    def step_record(self) -> StepRecord:
        """The last step as the recorder keeps it (what the loop queues, unpacked: one definition of both)."""
        return StepRecord.unpack(self.packed_step_record())

    def _min_distance_at_rest(self) -> float:
        """Before the first step there is no solution to read it from: the listed pairs at `q`, once per `q`."""
        key = self.q.tobytes()
        if self._rest_distance[0] != key:
            pin.forwardKinematics(self.robot.model, self._view_data, self.q)
            d = self._view_capsules.distances(*self._view_capsules.world_segments(self._view_data)).d
            self._rest_distance = (key, float(d.min()) if len(d) else float("inf"))
        return self._rest_distance[1]

    def capsule_view(self) -> CapsuleView:
        return CapsuleView.at(self._view_capsules, self.robot.model, self._view_data, self.q,
                              self.settings.d_activation)

    def snapshot(self, detail: bool = True) -> Snapshot:
        rig = self.rig
        res = rig.last
        vs = rig.servoing
        active = ()
        if detail and res is not None:
            active = rig.controller.active_constraints()
        status = "paused" if res is None else res.status
        features = rig.features
        s_goal = features.s if rig.s_goal is None else rig.s_goal
        s_cmd = features.s if rig.s_cmd is None else rig.s_cmd
        dynamic = rig.sim_name == "dynamic"
        return Snapshot(
            t=rig.t,
            steps=rig.steps,
            dt=self.settings.dt,
            run_state=self.run_state,
            stopped=self.stopped,
            mode=self.mode,
            controller=rig.controller_name,
            robot=self.robot.config.name,
            scenario=self.scenario.name,
            q=rig.q.copy(),
            v=rig.v.copy(),
            goal_rpy=pin.rpy.matrixToRpy(rig.R_goal),
            target_rpy=pin.rpy.matrixToRpy(rig.R_cmd),
            orientation_error=rig.orientation_error(),
            s=features.s.copy(),
            s_visible=features.visible.copy(),
            s_goal=s_goal.copy(),
            s_cmd=s_cmd.copy(),
            feature_error=float(np.linalg.norm(features.s - s_goal)),
            momentum_norm=float(np.linalg.norm(rig.h)),
            momentum_residual=0.0 if res is None else res.momentum_residual,
            min_distance=self._min_distance_at_rest() if res is None else res.min_distance,
            qp_status=status if not vs or res is None or res.features_visible else
            f"features lost, holding: {rig.camera.message or 'not all in view'}",
            relaxed=() if res is None else res.relaxed,
            active=active,
            stalled=self.stalled,
            step_ms=0.0 if res is None else 1e3 * sum(res.timing.values()),
            gains={"lambda": self.settings.lambda_, "k_posture": self.settings.k_posture, "d_s": self.settings.d_s},
            message=self.message,
            operator=self.seat.operator,
            control_request=self.seat.request,
            control_idle_s=self.seat.idle_s,
            recording=self.recording,
            board=rig.world.corners.copy(),
            sim=rig.sim_name,
            feature_source=rig.feature_source,
            q_pred=rig.sim.q_pred.copy() if dynamic else None,
            prediction_gap=rig.sim.prediction_gap() if dynamic else 0.0,
            camera_image=self._camera_jpeg() if detail else None,
            camera_frame=rig.camera.frames,
            camera_message=rig.camera.message,
            strokes=self._strokes(),
            capsules=self.capsule_view() if detail else None,
            planner=rig.scenario.planner,
            plan=PlannerView.of(rig.controller),
        )

    def _strokes(self) -> str:
        plan = getattr(self.rig.controller, "plan", None)
        if plan is None or not plan.gait:
            return ""
        return (f"{plan.phase} {plan.gait} x{plan.scale:g}: {plan.cycles_done} cycles done, ~{plan.cycles_left} left, "
                f"~{plan.time_left_s:.1f} s to target")

    def _camera_jpeg(self) -> bytes | None:
        """The last rendered frame, encoded once per frame (the loop publishes more often than the camera runs)."""
        camera = self.rig.camera
        if camera.image is None:
            return None
        if self._image_frame != camera.frames:
            import io

            from PIL import Image

            buf = io.BytesIO()
            Image.fromarray(camera.image).save(buf, format="JPEG", quality=85)
            self._image = buf.getvalue()
            self._image_frame = camera.frames
        return self._image


def _first(names: list[str], n: int = 4) -> str:
    return ", ".join(names[:n]) + (f" and {len(names) - n} more" if len(names) > n else "")


def default_scenario(robot: str, overrides: list[str] | None = None) -> Scenario:
    """The interactive session without a scenario file: base-orientation mode, the paper's controller, default
    settings and board (the scenario defaults: what a scenario file without those keys gets too); `overrides` as in
    `--set key=value`."""
    from app.config.scenario import apply_overrides, parse_scenario

    data = {"name": "interactive", "robot": robot, "mode": "base_orientation", "controller": "hierarchy",
            "duration_s": 3600.0, "target": {"base_rpy_deg": [0, 0, 0]}}
    data = apply_overrides(data, overrides or [])
    try:
        return parse_scenario(data, source="--set", default_name="interactive")
    except ConfigError as e:
        if e.key in ("robot",):
            raise ConfigError("--robot", e.reason) from None
        raise
