"""A teleoperation session: one robot in its world, a controller and the simulation, stepped on demand.

The session owns every piece of state the server carries between control steps (the configuration, the run
state, the operator's goals and the rate-limited targets the controller is given, the simulation in use,
kinematic or dynamic, and the camera the features come from, projected or rendered). It has no clock, no thread
and no UI: the loop (`app.server.loop`) steps it at a fixed rate and applies commands between steps, and tests
drive it directly.

Run states: `paused` (simulation time frozen; `Step` advances it), `running`, and `stopping` (coming to rest
under the same constraints, then `paused` with the targets seeded from where the robot stopped).

The operator's goal (an orientation, or image points) is not handed to the controller as it is: the target the
controller tracks moves toward the goal at a bounded rate (`max_orientation_rate`, `max_feature_rate`), so a jump
of a gizmo or a dragged marker becomes a ramp the joints can follow within their limits. In visual servoing the
ramp's rate is the desired feature velocity `s_dot_d` of `s_dot* = s_dot_d + lambda (s_d - s)`.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from app.config.controller import CONTROLLERS, check_mode, is_orientation
from app.config.errors import ConfigError
from app.config.fields import check_float
from app.config.scenario import FEATURE_SOURCES, MAX_ANGLE_DEG, SIMULATIONS, Scenario, load_scenario
from app.control.factory import make_controller
from app.control.reorient import orientation_waypoints
from app.model.capsules import CapsuleSet
from app.model.robot_model import RobotModel
from app.record.records import StepRecord, pack_step
from app.runner.run import check_features_in_image, resolve_target
from app.server import commands as cmd
from app.server.snapshot import CapsuleView, Snapshot
from app.sim.factory import make_feature_source, make_simulation
from app.sim.world import BoardWorld

MODE_LABELS = {"base_orientation": "Base orientation", "visual_servoing": "Visual servoing",
               "reorient": "Reorient (strokes)"}
CONTROLLER_LABELS = {"hierarchy": "Strict hierarchy (paper)", "placo": "PlaCo baseline"}


@dataclass(frozen=True)
class TargetLimits:
    """How fast the controller's targets may follow the operator's goals."""

    max_orientation_rate: float = np.radians(30.0)  # rad/s
    max_feature_rate: float = 0.3  # normalized image units per second, per point
    rest_speed: float = 1e-4  # rad/s: a Stop is done when every joint is slower than this
    stall_window_s: float = 1.5
    stall_tolerance_rad: float = np.radians(0.5)
    stall_feature_tolerance: float = 2e-3


class TeleopSession:
    def __init__(self, scenario: Scenario, robot: RobotModel | None = None, limits: TargetLimits | None = None,
                 use_scenario_target: bool = False):
        self.robot = robot or RobotModel.load(scenario.robot)
        cfg = self.robot.config
        self.capsules = CapsuleSet(self.robot.model, cfg.capsules, cfg.pairs)
        self._view_capsules = CapsuleSet(self.robot.model, cfg.capsules, cfg.pairs)
        self._view_data = self.robot.model.createData()
        self._rest_distance: tuple[bytes | None, float] = (None, float("inf"))  # (q, min distance) before a step
        self.sim = None
        self.camera = None
        self.limits = limits or TargetLimits()
        self.operator = ""  # the client holding control ("" : nobody; local commands are always obeyed)
        self.recording = ""  # the file being recorded (the loop's recorder sets it), shown in snapshots
        self._load(scenario, use_scenario_target)

    # --- setup -----------------------------------------------------------------------------------------------
    def _load(self, scenario: Scenario, use_target: bool) -> None:
        if scenario.robot != self.robot.config.name:
            raise ConfigError("robot", f"the scenario is for {scenario.robot!r}, this session runs "
                                       f"{self.robot.config.name!r}", scenario.source)
        world = BoardWorld(self.robot, scenario.board.distance_m, scenario.board.size_m, self.robot.q_d)
        goal = resolve_target(scenario, world, scenario.target, "target") if use_target else None
        timeline = [(c.at_s, resolve_target(scenario, world, c.target, f"changes[{i}]"))
                    for i, c in enumerate(scenario.changes)] if use_target else []
        if scenario.controller == "placo" and scenario.mode != "base_orientation":
            raise ConfigError("controller", "the PlaCo baseline only runs the base-orientation mode", scenario.source)
        controller = make_controller(scenario.controller, self.robot, self.capsules, scenario.settings,
                                     scenario.mode)
        if self.camera is not None:
            self.camera.close()
        self.sim = make_simulation(scenario.sim, self.robot, scenario.physics_dt)
        self.sim_name = scenario.sim
        self.camera = make_feature_source(scenario.features, self.robot, world, scenario)
        self.feature_source = scenario.features
        self.scenario = scenario
        self.settings = scenario.settings
        self.world = world
        self.mode = scenario.mode
        self.controller_name = scenario.controller
        self.controller = controller
        self._reset_state()
        if goal is not None:
            self._set_goal(goal)
        self._timeline = timeline
        self.message = f"loaded {scenario.name}"

    def _set_goal(self, goal) -> None:
        self.goal_waypoints = []
        if is_orientation(self.mode):
            self.R_goal = np.asarray(goal, dtype=float).copy()
        else:
            self.s_goal = np.asarray(goal, dtype=float).copy()
        self._errors.clear()
        self.stalled = ""

    def _reset_state(self) -> None:
        self.q = self.robot.q_d.copy()
        self.v = np.zeros(self.robot.nv)
        self.t = 0.0
        self.steps = 0
        self.run_state = "paused"
        self._pending_steps = 0
        self.sim.reset(self.q)
        self.camera.reset()
        self.features = self.camera.measure(self.q, self.t)
        self._image_frame = -1
        self._image = None
        self._errors: deque[tuple[float, float]] = deque()
        self.controller.reset(self.q, self.features if self.mode == "visual_servoing" else None)
        self._seed_targets()
        self.last = None
        self.h = np.zeros(6)
        self._errors_now = (self.orientation_error(), self.feature_error())
        self.message = ""

    def _seed_targets(self) -> None:
        """Goals and targets where the robot is now: nothing moves until a goal changes."""
        self.R_goal = self.base_rotation().copy()
        self.R_cmd = self.R_goal.copy()
        self.goal_waypoints: list[np.ndarray] = []
        self.s_goal = self.features.s.copy()
        self.s_cmd = self.s_goal.copy()
        self.controller.seed_targets(self.q, self.features if self.mode == "visual_servoing" else None)
        self._errors.clear()
        self.stalled = ""

    def base_rotation(self) -> np.ndarray:
        return pin.Quaternion(self.q[3:7]).matrix()

    # --- commands ----------------------------------------------------------------------------------------------
    def apply(self, command, sender: str = "") -> str:
        """Applies one command between steps; returns what happened. Raises ConfigError (state unchanged).

        `sender` names a remote client (a browser): it must hold control (`TakeControl`) to command anything.
        The empty sender is the local process (a script or a test) and is always obeyed.
        """
        if isinstance(command, cmd.TakeControl):
            if self.operator and self.operator != sender:
                raise ConfigError("Take control", "another client holds control; this one is read-only")
            self.operator = sender
            return "in control"
        if isinstance(command, cmd.ReleaseControl):
            if not sender or sender != self.operator:
                return "not in control"
            self.operator = ""
            return "control released: " + self._on_Stop(cmd.Stop())  # nobody drives: it comes to rest
        if isinstance(command, cmd.ClientGone):
            if not sender or sender != self.operator:
                return "watcher left"
            self.operator = ""
            return "operator left: " + self._on_Stop(cmd.Stop())
        self.check_sender(sender, type(command).__name__)
        handler = getattr(self, f"_on_{type(command).__name__}", None)
        if handler is None:
            raise ConfigError("command", f"unknown command {type(command).__name__}")
        return handler(command)

    def check_sender(self, sender: str, what: str) -> None:
        if sender and sender != self.operator:
            raise ConfigError(what, "read-only: take control first" if not self.operator
                              else "read-only: another client holds control")

    def _on_Start(self, c: cmd.Start) -> str:
        self.run_state = "running"
        return "running"

    def _on_Pause(self, c: cmd.Pause) -> str:
        if self.run_state == "stopping":
            return "stopping: the robot is coming to rest first"
        self.run_state = "paused"
        self._pending_steps = 0
        return "paused"

    def _on_Stop(self, c: cmd.Stop) -> str:
        if self.at_rest():
            self.run_state = "paused"
            self._seed_targets()
            return "stopped"
        self.run_state = "stopping"
        return "stopping"

    def _on_Reset(self, c: cmd.Reset) -> str:
        self._reset_state()
        self._timeline = []
        return "reset to q_d"

    def _on_Step(self, c: cmd.Step) -> str:
        n = int(check_float("steps", c.n, minimum=1, maximum=10_000))
        if self.run_state != "paused":
            raise ConfigError("Step", "steps one control step at a time only while paused")
        self._pending_steps += n
        return f"stepping {n}"

    def _on_SetMode(self, c: cmd.SetMode) -> str:
        mode = check_mode(c.mode)
        if mode == self.mode:
            return f"mode {mode}"
        if self.controller_name == "placo" and mode != "base_orientation":
            raise ConfigError("Mode", "the PlaCo baseline only runs the base-orientation mode")
        if mode == "visual_servoing":
            check_features_in_image(self.features.s, self.robot.camera, 0.0, "Mode")
        self.controller.set_mode(mode, self.q, self.features if mode == "visual_servoing" else None)
        self.mode = mode
        self._seed_targets()
        return f"mode {mode}"

    def _on_SetController(self, c: cmd.SetController) -> str:
        if c.name not in CONTROLLERS:
            raise ConfigError("Controller", f"unknown controller {c.name!r} (known: {', '.join(CONTROLLERS)})")
        if c.name == self.controller_name:
            return f"controller {c.name}"
        if c.name == "placo" and self.mode != "base_orientation":
            raise ConfigError("Controller", "the PlaCo baseline only runs the base-orientation mode")
        if not self.at_rest():
            raise ConfigError("Controller", "stop the robot before switching controllers (it would start from "
                                            "rest and jump)")
        self.controller = make_controller(c.name, self.robot, self.capsules, self.settings, self.mode)
        self.controller_name = c.name
        self._restart_at_rest()
        return f"controller {c.name}"

    def _restart_at_rest(self) -> None:
        """After a controller or simulation switch (at rest): the controller starts from `v = 0`, and the
        targets it tracks from where the robot is; the operator's goals stay."""
        self.controller.reset(self.q, self.features if self.mode == "visual_servoing" else None)
        self.R_cmd = self.base_rotation().copy()
        self.s_cmd = self.features.s.copy()

    def _on_SetSimulation(self, c: cmd.SetSimulation) -> str:
        if c.name not in SIMULATIONS:
            raise ConfigError("Simulation", f"unknown simulation {c.name!r} (known: {', '.join(SIMULATIONS)})")
        if c.name == self.sim_name:
            return f"simulation {c.name}"
        if not self.at_rest():
            raise ConfigError("Simulation", "stop the robot before switching simulations")
        self.sim = make_simulation(c.name, self.robot, self.scenario.physics_dt)
        self.sim.reset(self.q)
        self.sim_name = c.name
        self.v = np.zeros_like(self.v)
        self._restart_at_rest()
        return f"simulation {c.name}"

    def _on_SetFeatureSource(self, c: cmd.SetFeatureSource) -> str:
        if c.name not in FEATURE_SOURCES:
            raise ConfigError("Features", f"unknown feature source {c.name!r} (known: {', '.join(FEATURE_SOURCES)})")
        if c.name == self.feature_source:
            return f"features {c.name}"
        self.camera.close()
        self.camera = make_feature_source(c.name, self.robot, self.world, self.scenario)
        self.camera.reset()
        self.feature_source = c.name
        self.features = self.camera.measure(self.q, self.t)
        return f"features {c.name}"

    def _on_SetOrientationTarget(self, c: cmd.SetOrientationTarget) -> str:
        rpy = cmd.as_finite("Target roll/pitch/yaw", c.rpy, (3,))
        if np.any(np.abs(rpy) > np.radians(MAX_ANGLE_DEG)):
            raise ConfigError("Target roll/pitch/yaw", f"angles must be within +-{MAX_ANGLE_DEG:g} deg")
        self.R_goal = pin.rpy.rpyToMatrix(*rpy)
        # A turn beyond 150 deg about one world axis (360 deg yaw is the start orientation as a matrix): waypoints
        # along the way, handed to the reorientation planner
        self.goal_waypoints = orientation_waypoints(np.eye(3), np.asarray(rpy, dtype=float))
        self._errors.clear()
        self.stalled = ""
        return "orientation goal set" + (f" ({len(self.goal_waypoints)} waypoints)" if self.goal_waypoints else "")

    def _on_SetFeatureTarget(self, c: cmd.SetFeatureTarget) -> str:
        if self.mode != "visual_servoing":
            raise ConfigError("desired features", "switch Mode to visual servoing first")
        s_d = cmd.as_finite("desired features", c.s_d, self.s_goal.shape)
        check_features_in_image(s_d, self.robot.camera, 0.0, "desired features")
        self.s_goal = s_d.copy()
        self._errors.clear()
        self.stalled = ""
        return "feature goal set"

    def _on_SetGains(self, c: cmd.SetGains) -> str:
        values = {k: v for k, v in (("lambda_", c.lambda_), ("k_posture", c.k_posture), ("d_s", c.d_s))
                  if v is not None}
        names = {"lambda_": "lambda", "k_posture": "k_posture", "d_s": "d_s"}
        limits = {"lambda_": dict(positive=True, maximum=100.0), "k_posture": dict(minimum=0.0, maximum=100.0),
                  "d_s": dict(minimum=0.0, maximum=self.settings.d_activation - 1e-3)}
        for key, value in values.items():  # every controller gets the same checks, all before any is applied
            cmd.as_finite(names[key], value, ())
            values[key] = check_float(names[key], value, **limits[key])
        self.controller.set_gains(**values)
        self.settings = dataclasses.replace(self.settings, **values)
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
        return bool(np.max(np.abs(self.v[6:]), initial=0.0) < self.limits.rest_speed)

    def advance(self) -> bool:
        """One control step if the run state asks for one. Returns whether time advanced."""
        if not self.wants_step():
            return False
        if self._pending_steps > 0:
            self._pending_steps -= 1
        dt = self.settings.dt
        stopping = self.run_state == "stopping"
        vs = self.mode == "visual_servoing"
        while self._timeline and self.t >= self._timeline[0][0] - 1e-9 and not stopping:
            self._set_goal(self._timeline.pop(0)[1])
        if not stopping:
            self._shape_targets(dt)
        res = self.controller.step(self.q, self.features if vs else None, hold=stopping)
        q_next, v_real = self.sim.step(self.q, res.v, dt)
        self.h = self.sim.integrated_momentum(self.q, q_next, dt)
        self.q, self.v = q_next, v_real
        self.t += dt
        self.steps += 1
        self.features = self.camera.measure(self.q, self.t)
        self.last = res
        self._errors_now = (self.orientation_error(), self.feature_error())
        self._watch_stall()
        if stopping and self.at_rest():
            self.run_state = "paused"
            self.v = np.zeros_like(self.v)
            self.controller.reset(self.q, self.features if vs else None)
            self._seed_targets()
            self.message = "stopped: at rest"
        return True

    def _shape_targets(self, dt: float) -> None:
        if self.mode == "reorient" or self.goal_waypoints:  # strokes are smooth by construction: the planner
            self.R_cmd = self.R_goal.copy()  # needs the goal itself
            if self.goal_waypoints and hasattr(self.controller, "plan"):
                self.controller.set_orientation_target(self.R_cmd, self.goal_waypoints)
                self.goal_waypoints = []  # handed over: the controller drops each as it passes it
            elif not self.goal_waypoints:
                self.controller.set_orientation_target(self.R_cmd)
            return
        if is_orientation(self.mode):
            e = pin.log3(self.R_cmd.T @ self.R_goal)
            angle = float(np.linalg.norm(e))
            step = min(angle, self.limits.max_orientation_rate * dt)
            if angle > 0.0:
                self.R_cmd = self.R_cmd @ pin.exp3(e * (step / angle))
            self.controller.set_orientation_target(self.R_cmd)
        else:
            delta = self.s_goal - self.s_cmd
            norm = np.linalg.norm(delta, axis=1, keepdims=True)
            max_step = self.limits.max_feature_rate * dt
            delta *= np.minimum(1.0, max_step / np.maximum(norm, 1e-12))
            self.s_cmd = self.s_cmd + delta
            self.controller.set_feature_target(self.s_cmd, delta / dt)

    # --- what is shown -------------------------------------------------------------------------------------------
    def orientation_error(self) -> float:
        """Angle (rad) between the base and the operator's goal."""
        return float(np.linalg.norm(pin.log3(self.base_rotation().T @ self.R_goal)))

    def feature_error(self) -> float:
        return float(np.linalg.norm(self.features.s - self.s_goal))

    def _watch_stall(self) -> None:
        """A goal the robot no longer gets closer to, with some constraint binding: say which, not silence."""
        if self.run_state != "running":
            return
        if getattr(self.controller, "stroking", False):  # reorienting with strokes: progress comes per cycle
            self.stalled = ""
            self._errors.clear()
            return
        orientation = is_orientation(self.mode)
        err = self._errors_now[0] if orientation else self._errors_now[1]
        tol = self.limits.stall_tolerance_rad if orientation else self.limits.stall_feature_tolerance
        self._errors.append((self.t, err))
        while self._errors and self._errors[0][0] < self.t - self.limits.stall_window_s:
            self._errors.popleft()
        t0, e0 = self._errors[0]
        target_settled = self._target_settled()
        if err < tol or not target_settled or self.t - t0 < 0.9 * self.limits.stall_window_s:
            self.stalled = ""
            return
        if e0 - err < 0.02 * e0:
            active = self.controller.active_constraints()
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

    def _target_settled(self) -> bool:
        if is_orientation(self.mode):
            return float(np.linalg.norm(pin.log3(self.R_cmd.T @ self.R_goal))) < 1e-9
        return float(np.max(np.abs(self.s_cmd - self.s_goal))) < 1e-12

    def packed_step_record(self) -> tuple:
        """The last step as the loop queues it to the recorder, `StepRecord.pack`'s form built without the record
        (the loop's own cost of recording: copies and the last result, nothing recomputed)."""
        res = self.last
        dynamic = self.sim_name == "dynamic"
        h = self.h
        scalars = (  # in StepRecord._SCALARS order
            self.steps, self.t, self.mode, self.run_state, "paused" if res is None else res.status,
            self._errors_now[0], self._errors_now[1], float(np.sqrt(h.dot(h))),
            0.0 if res is None else res.momentum_residual, float("inf") if res is None else res.min_distance,
            0.0 if res is None else 1e3 * sum(res.timing.values()), [] if res is None else list(res.relaxed),
            self.controller.active_pairs(), self.sim_name, self.sim.prediction_gap() if dynamic else 0.0,
            self.camera.message)
        arrays = (self.q, self.v, pin.rpy.matrixToRpy(self.R_goal), pin.rpy.matrixToRpy(self.R_cmd),  # _ARRAYS
                  self.features.s, self.s_goal, self.s_cmd, self.sim.q_pred if dynamic else None)
        return pack_step(scalars, arrays)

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
        res = self.last
        vs = self.mode == "visual_servoing"
        active = ()
        if detail and res is not None:
            active = self.controller.active_constraints()
        status = "paused" if res is None else res.status
        return Snapshot(
            t=self.t,
            steps=self.steps,
            dt=self.settings.dt,
            run_state=self.run_state,
            mode=self.mode,
            controller=self.controller_name,
            robot=self.robot.config.name,
            scenario=self.scenario.name,
            q=self.q.copy(),
            v=self.v.copy(),
            goal_rpy=pin.rpy.matrixToRpy(self.R_goal),
            target_rpy=pin.rpy.matrixToRpy(self.R_cmd),
            orientation_error=self.orientation_error(),
            s=self.features.s.copy(),
            s_visible=self.features.visible.copy(),
            s_goal=self.s_goal.copy(),
            s_cmd=self.s_cmd.copy(),
            feature_error=self.feature_error(),
            momentum_norm=float(np.linalg.norm(self.h)),
            momentum_residual=0.0 if res is None else res.momentum_residual,
            min_distance=self._min_distance_at_rest() if res is None else res.min_distance,
            qp_status=status if not vs or res is None or res.features_visible else
            f"features lost, holding: {self.camera.message or 'not all in view'}",
            relaxed=() if res is None else res.relaxed,
            active=active,
            stalled=self.stalled,
            step_ms=0.0 if res is None else 1e3 * sum(res.timing.values()),
            gains={"lambda": self.settings.lambda_, "k_posture": self.settings.k_posture, "d_s": self.settings.d_s},
            message=self.message,
            operator=self.operator,
            recording=self.recording,
            board=self.world.corners.copy(),
            sim=self.sim_name,
            feature_source=self.feature_source,
            q_pred=self.sim.q_pred.copy() if self.sim_name == "dynamic" else None,
            prediction_gap=self.sim.prediction_gap() if self.sim_name == "dynamic" else 0.0,
            camera_image=self._camera_jpeg() if detail else None,
            camera_frame=self.camera.frames,
            camera_message=self.camera.message,
            strokes=self._strokes(),
            capsules=self.capsule_view() if detail else None,
        )

    def _strokes(self) -> str:
        plan = getattr(self.controller, "plan", None)
        if plan is None or not plan.gait:
            return ""
        return (f"{plan.phase} {plan.gait} x{plan.scale:g}: {plan.cycles_done} cycles done, ~{plan.cycles_left} left, "
                f"~{plan.time_left_s:.1f} s to target")

    def _camera_jpeg(self) -> bytes | None:
        """The last rendered frame, encoded once per frame (the loop publishes more often than the camera runs)."""
        if self.camera.image is None:
            return None
        if self._image_frame != self.camera.frames:
            import io

            from PIL import Image

            buf = io.BytesIO()
            Image.fromarray(self.camera.image).save(buf, format="JPEG", quality=85)
            self._image = buf.getvalue()
            self._image_frame = self.camera.frames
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
