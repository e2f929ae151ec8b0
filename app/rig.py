"""A scenario turned into a running robot: the one place that builds the robot's pieces and steps them.

The headless runner, the server session, the sweeps and `replay --verify` all run a `Rig`. It builds, from a
resolved scenario, the robot model, the capsules, the world (the target board), the controller, the simulation
(kinematic or MuJoCo, on the scenario's core) and the camera (projected or rendered); it owns the state carried
from one control step to the next (`q`, `v`, `t`, the step count, the last result, the goals and the targets the
controller tracks); and `step()` is the control step itself: the controller at `q`, the simulation to `q_next`,
the momentum the integrated step carried, the camera at `q_next`. One builder makes every step's record.

Goals and targets. A goal is where the robot should end up: an orientation (world), or image points. The
controller is handed a target: the goal itself, or (`shaped` goals, an operator's) a target that moves toward
the goal at a bounded rate (`TargetRates`), so that a jump of a gizmo or a dragged marker becomes a ramp the
joints can follow within their limits; in visual servoing the ramp's rate is the desired feature velocity
`s_dot_d` of `s_dot* = s_dot_d + lambda (s_d - s)`. A scenario's own targets are applied as they are, at the
step their time falls on, so a session and a headless run of one scenario step alike, bit for bit.

Per step the rig does what the control needs and no more: the features are measured only when the controller
servos on them (otherwise when somebody asks, at a display's rate), the target is handed over only when it moves.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from app.config.controller import is_orientation
from app.config.errors import ConfigError, InputError, Refusal
from app.config.robot import CameraConfig
from app.config.scenario import Scenario, Target
from app.control.factory import make_controller
from app.control.reorient import orientation_waypoints
from app.control.types import StepResult
from app.model.attitude import base_rotation, orientation_error
from app.model.camera import FeatureMeasurement
from app.model.capsules import CapsuleSet, non_adjacent_pairs
from app.model.robot_model import RobotModel
from app.planner.factory import with_planner
from app.record.records import StepRecord, pack_step
from app.sim.factory import make_feature_source, make_simulation
from app.sim.kinematic import sim_core
from app.sim.world import BoardWorld, desired_features_from_body_turn, desired_features_from_rotation


@dataclass(frozen=True)
class TargetRates:
    """How fast the controller's target may follow a shaped goal."""

    max_orientation_rate: float = np.radians(30.0)  # rad/s
    max_feature_rate: float = 0.3  # normalized image units per second, per point


def check_features_in_image(s: np.ndarray, camera: CameraConfig, margin_px: float, key: str, source=None,
                            error: type[InputError] = ConfigError) -> None:
    if 2.0 * margin_px >= min(camera.width_px, camera.height_px):
        raise ConfigError("image_margin_px", f"{margin_px:g} px leaves no image inside a {camera.width_px} x "
                                             f"{camera.height_px} camera", source)
    inside = camera.in_image(s, margin_px)
    if not np.all(inside):
        uv = camera.to_pixels(s)[int(np.argmin(inside))]
        raise error(
            key,
            f"feature at ({uv[0]:.1f}, {uv[1]:.1f}) px is outside the {camera.width_px} x {camera.height_px} image "
            f"with a {margin_px:g} px margin",
            source,
        )


def resolve_target(scenario: Scenario, world: BoardWorld, target: Target, key: str):
    """Orientation targets -> world rotation; VS targets -> desired features (validated inside the image)."""
    camera = world.robot.camera
    if is_orientation(scenario.mode):
        return world.R0 @ pin.rpy.rpyToMatrix(*target.base_rpy)
    if target.desired_body_turn is not None:
        s_d = desired_features_from_body_turn(world.oMc0, world.com0, world.corners, target.desired_body_turn, camera)
        key = f"{key}.desired_body_turn_deg"
    elif target.desired_camera_rpy is not None:
        s_d = desired_features_from_rotation(world.oMc0, world.corners, target.desired_camera_rpy, camera)
        key = f"{key}.desired_camera_rpy_deg"
    else:
        s_d = target.desired_image_points
        key = f"{key}.desired_image_points"
    check_features_in_image(s_d, camera, scenario.image_margin_px, key, scenario.source)
    return s_d


@dataclass(frozen=True)
class Goal:
    """A scenario target resolved for the controller: a world rotation with its waypoints, or image points."""

    value: np.ndarray
    waypoints: tuple[np.ndarray, ...] = ()


def scenario_goals(scenario: Scenario, world: BoardWorld) -> list[tuple[int, Goal]]:
    """The scenario's target and its changes, each with the control step it takes effect at, validated."""
    targets = [(0, scenario.target, "target")] + [(round(c.at_s / scenario.dt), c.target, f"changes[{i}]")
                                                 for i, c in enumerate(scenario.changes)]
    out = []
    for step, target, key in targets:
        value = resolve_target(scenario, world, target, key)
        waypoints = orientation_waypoints(world.R0, target.base_rpy) if is_orientation(scenario.mode) else []
        out.append((step, Goal(value, tuple(waypoints))))
    return out


def scenario_controller(name: str, robot: RobotModel, capsules: CapsuleSet, scenario: Scenario, mode: str,
                        settings=None, plans=None):
    """The controller `name` wrapped in the planner the scenario names (`planner`, its `[mpc]` settings); the MPC
    planner keeps every non-adjacent pair apart, not only the controller's listed ones (`plans`: where its plans
    come from, `app.planner.factory.with_planner`)."""
    settings = settings or scenario.settings
    controller = make_controller(name, robot, capsules, settings, mode)
    all_pairs = None
    if scenario.planner == "mpc" and name == "hierarchy":
        all_pairs = CapsuleSet(robot.model, robot.config.capsules, non_adjacent_pairs(robot))
    return with_planner(controller, robot, all_pairs, scenario.planner, scenario.mpc, settings.d_s, plans)


class Rig:
    """The robot of one scenario, stepped. See the module's docstring."""

    def __init__(self, scenario: Scenario, robot: RobotModel | None = None, rates: TargetRates | None = None,
                 plans=None):
        self.robot = robot or RobotModel.load(scenario.robot)
        if scenario.robot != self.robot.config.name:
            raise ConfigError("robot", f"the scenario is for {scenario.robot!r}, this rig runs "
                                       f"{self.robot.config.name!r}", scenario.source)
        cfg = self.robot.config
        self.capsules = CapsuleSet(self.robot.model, cfg.capsules, cfg.pairs)
        self.rates = rates or TargetRates()
        self.scenario = scenario
        self.settings = scenario.settings
        self.world = BoardWorld(self.robot, scenario.board.distance_m, scenario.board.size_m, self.robot.q_d)
        self.mode = scenario.mode
        self.controller_name = scenario.controller
        self.plans = plans  # where the MPC planner's plans come from (None: solved in the step, as headless)
        self.controller = scenario_controller(scenario.controller, self.robot, self.capsules, scenario, scenario.mode,
                                              plans=plans)
        self._orientation_error = sim_core().orientation_error if scenario.core == "compiled" else orientation_error
        self.sim_name = scenario.sim
        self.sim = make_simulation(scenario.sim, self.robot, scenario.physics_dt, scenario.core)
        self.feature_source = scenario.features
        self.camera = make_feature_source(scenario.features, self.robot, self.world, scenario)
        self.reset()

    # --- state ---------------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """At `q_d`, at rest, time 0; goals and targets where the robot is."""
        self.q = self.robot.q_d.copy()
        self.v = np.zeros(self.robot.nv)
        self.steps = 0
        self.h = np.zeros(6)
        self.last: StepResult | None = None
        self.controller_seconds = 0.0  # wall-clock time of the last controller step
        self._rpy_memo: dict[str, tuple[bytes, np.ndarray]] = {}
        self.sim.reset(self.q)
        self.camera.reset()
        self._features: FeatureMeasurement | None = None
        self._features_step = -1
        self.controller.reset(self.q, self.features if self.servoing else None)
        self.seed_targets()

    @property
    def t(self) -> float:
        """Simulation time (s): the steps done times the control period, never a sum that drifts."""
        return self.steps * self.settings.dt

    @property
    def servoing(self) -> bool:
        return self.mode == "visual_servoing"

    @property
    def features(self) -> FeatureMeasurement:
        """What the camera measures at `q`: kept from the step in visual servoing, else measured when asked."""
        if self._features_step != self.steps:
            self._features = self.camera.measure(self.q, self.t)
            self._features_step = self.steps
        return self._features

    def base_rotation(self) -> np.ndarray:
        return base_rotation(self.q)

    def seed_targets(self) -> None:
        """Goals and targets where the robot is now: nothing moves until a goal changes."""
        self.R_goal = self.base_rotation().copy()
        self.R_cmd = self.R_goal.copy()
        self.s_goal = self.features.s.copy() if self.servoing else None  # image goals in visual servoing only
        self.s_cmd = None if self.s_goal is None else self.s_goal.copy()
        self._waypoints: list[np.ndarray] = []
        self._shaping = False
        self.controller.seed_targets(self.q, self.features if self.servoing else None)

    def restart_at_rest(self) -> None:
        """After a controller or simulation switch (at rest): the controller starts from `v = 0`, and the targets
        it tracks from where the robot is; the goals stay."""
        self.controller.reset(self.q, self.features if self.servoing else None)
        self.R_cmd = self.base_rotation().copy()
        if self.servoing:
            self.s_cmd = self.features.s.copy()
            self.set_goal(self.s_goal, shaped=True)
        else:
            self.set_goal(self.R_goal, shaped=True)

    # --- goals ---------------------------------------------------------------------------------------------------
    def set_goal(self, goal: np.ndarray, waypoints=(), shaped: bool = False) -> None:
        """An orientation (world rotation, with the waypoints of a turn beyond 180 deg) or image points.

        `shaped`: the controller's target ramps toward it (an operator's goal); otherwise the controller gets it
        at the next step as it is (a scenario's)."""
        goal = np.asarray(goal, dtype=float).copy()
        if is_orientation(self.mode):
            self.R_goal = goal
            self._waypoints = [np.asarray(R, dtype=float) for R in waypoints]
            self._shaping = shaped and self.mode == "base_orientation" and not self._waypoints and \
                not self._plans_ahead
            if not self._shaping:
                self.R_cmd = goal.copy()
                self._hand_orientation()
        else:
            self.s_goal = goal
            self._shaping = shaped and not self._plans_ahead
            if not self._shaping:
                self.s_cmd = goal.copy()
                self.controller.set_feature_target(self.s_cmd)

    @property
    def _plans_ahead(self) -> bool:
        """The controller shapes the motion toward a goal itself (a planner): goals are handed over as they are."""
        return getattr(self.controller, "plans_ahead", False)

    def _hand_orientation(self) -> None:
        if self._waypoints and hasattr(self.controller, "plan"):
            self.controller.set_orientation_target(self.R_cmd, self._waypoints)
        else:
            self.controller.set_orientation_target(self.R_cmd)
        self._waypoints = []  # handed over: the controller drops each as it passes it

    def _shape_targets(self) -> None:
        """One step of the ramp toward a shaped goal; the last step hands over a zero feed-forward."""
        dt = self.settings.dt
        if is_orientation(self.mode):
            e = pin.log3(self.R_cmd.T @ self.R_goal)
            angle = float(np.linalg.norm(e))
            step = self.rates.max_orientation_rate * dt
            if angle <= step:
                self.R_cmd = self.R_goal.copy()
                self._shaping = False
            else:
                self.R_cmd = self.R_cmd @ pin.exp3(e * (step / angle))
            self.controller.set_orientation_target(self.R_cmd)
            return
        delta = self.s_goal - self.s_cmd
        norm = np.linalg.norm(delta, axis=1, keepdims=True)
        delta *= np.minimum(1.0, self.rates.max_feature_rate * dt / np.maximum(norm, 1e-12))
        if not delta.any():
            self._shaping = False
        self.s_cmd = self.s_cmd + delta
        self.controller.set_feature_target(self.s_cmd, delta / dt)

    def target_settled(self) -> bool:
        """The controller tracks the goal itself (no ramp left)."""
        return not self._shaping

    # --- the control step ----------------------------------------------------------------------------------------
    def step(self, hold: bool = False) -> StepResult:
        """One control step: the controller at `q` (`hold`: come to rest under the same constraints instead of
        the primary task), the simulation to `q_next`, the momentum of the integrated step. The camera measures
        `q_next` when it is first asked (the next step, or whoever reads `features`), so that what it said of
        this step (`camera.message`) can still be read."""
        if self._shaping and not hold:
            self._shape_targets()
        dt = self.settings.dt
        features = self.features if self.servoing else None
        t0 = time.perf_counter()
        res = self.controller.step(self.q, features, hold=hold)
        self.controller_seconds = time.perf_counter() - t0
        q_next, self.v = self.sim.step(self.q, res.v, dt)
        self.h = self.sim.integrated_momentum(self.q, q_next, dt)
        self.q = q_next
        self.steps += 1
        self.last = res
        return res

    # --- what is known of the step -------------------------------------------------------------------------------
    def orientation_error(self) -> float:
        """Angle (rad) between the base and the orientation goal (`app.model.attitude`, on the scenario's core)."""
        return self._orientation_error(self.q, self.R_goal)

    def feature_error(self) -> float:
        """`|s - s_d|` to the feature goal (normalized image units)."""
        return float(np.linalg.norm(self.features.s - self.s_goal))

    def error(self) -> float:
        """The error of the mode in force: orientation angle (rad) or feature error."""
        return self.orientation_error() if is_orientation(self.mode) else self.feature_error()

    def packed_record(self, run_state: str = "running") -> tuple:
        """The last step as a recording keeps it, in the compact form the loop queues (`StepRecord.unpack`
        reads it): copies and the last result, with the error of the mode in force (the other one is inf)."""
        res = self.last
        dynamic = self.sim_name == "dynamic"
        h = self.h
        orientation = is_orientation(self.mode)
        error = self.error()
        scalars = (  # in StepRecord._SCALARS order
            self.steps, self.t, self.mode, run_state, "paused" if res is None else res.status,
            error if orientation else float("inf"), float("inf") if orientation else error,
            float(np.sqrt(h.dot(h))),
            0.0 if res is None else res.momentum_residual, float("inf") if res is None else res.min_distance,
            0.0 if res is None else 1e3 * sum(res.timing.values()), [] if res is None else list(res.relaxed),
            self.controller.active_pairs(), self.sim_name, self.sim.prediction_gap() if dynamic else 0.0,
            self.camera.message)
        servoing = self.servoing
        arrays = (self.q, self.v,  # in StepRecord._ARRAYS order
                  self._rpy("goal", self.R_goal) if orientation else None,
                  self._rpy("cmd", self.R_cmd) if orientation else None,
                  self.features.s if servoing else None, self.s_goal if servoing else None,
                  self.s_cmd if servoing else None, self.sim.q_pred if dynamic else None)
        return pack_step(scalars, arrays)

    def _rpy(self, slot: str, R: np.ndarray) -> np.ndarray:
        """`matrixToRpy(R)`, computed again only when R changed (a goal changes seldom, the target during a ramp)."""
        key = R.tobytes()
        cached = self._rpy_memo.get(slot)
        if cached is None or cached[0] != key:
            cached = self._rpy_memo[slot] = (key, pin.rpy.matrixToRpy(R))
        return cached[1]

    def step_record(self, run_state: str = "running") -> StepRecord:
        return StepRecord.unpack(self.packed_record(run_state))

    # --- switching pieces (at rest) ------------------------------------------------------------------------------
    def set_mode(self, mode: str) -> None:
        if mode == "visual_servoing":
            check_features_in_image(self.features.s, self.robot.camera, 0.0, "Mode", error=Refusal)
        self.controller.set_mode(mode, self.q, self.features if mode == "visual_servoing" else None)
        self.mode = mode
        self.seed_targets()

    def set_controller(self, name: str) -> None:
        self._close_controller()
        self.controller = scenario_controller(name, self.robot, self.capsules, self.scenario, self.mode, self.settings,
                                              plans=self.plans)
        self.controller_name = name
        self.restart_at_rest()

    def set_planner(self, name: str) -> None:
        """The controller again, with the planner `name` (at rest; the scenario's other keys stay)."""
        self.scenario = dataclasses.replace(self.scenario, planner=name)
        self.set_controller(self.controller_name)

    def set_simulation(self, name: str) -> None:
        self.sim = make_simulation(name, self.robot, self.scenario.physics_dt, self.scenario.core)
        self.sim.reset(self.q)
        self.sim_name = name
        self.v = np.zeros_like(self.v)
        self.restart_at_rest()

    def set_feature_source(self, name: str) -> None:
        self.camera.close()
        self.camera = make_feature_source(name, self.robot, self.world, self.scenario)
        self.camera.reset()
        self.feature_source = name
        self._features_step = -1

    def _close_controller(self) -> None:
        close = getattr(self.controller, "close", None)  # a planner's process
        if close is not None:
            close()

    def close(self) -> None:
        self._close_controller()
        self.camera.close()
