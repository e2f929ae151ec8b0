"""The compiled core (`core = "compiled"`): `HierarchicalController`'s step in C++ (`app.control._core`).

The Python controller stays the reference, unit for unit: `_core` mirrors `controller.py`, `hierarchy.py`, the
tasks and constraints, with the same names, and solves with the same daqp release (from its C sources). As
Crocoddyl separates a model from its data, the core is made from its parameters, which `core_parameters` alone
turns out of the robot, its capsules and the settings; the core then holds them, and every state carried
between steps (`v_prev`, the previous distances, the mode, the targets and gains). `CompiledController` holds the
core and what Python needs to check a command and read a result (the robot's joint names and limits, the pair
names, the targets in force): it implements `ControlCore` (protocol.py) as the reference does, one call per step:
`q` and the features go in; `v` and every `StepResult` field come back in buffers allocated once.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from app.config.controller import MODES, ControllerSettings, check_mode
from app.config.errors import ConfigError, Refusal
from app.control import checks
from app.control.controller import active_constraint_names
from app.control.qp import make_backend
from app.control.types import StepResult
from app.model.camera import FeatureMeasurement
from app.model.capsules import CapsuleSet, capsule_arrays
from app.model.compiled import compiled_module
from app.model.robot_model import RobotModel

SOLVERS = ("daqp",)
OUT_FIELDS = ("status", "task_error", "momentum_residual", "min_distance", "features_visible", "level2_failed",
              "failed", "kinematics", "collision", "tasks", "qp", "n_relaxed", "relaxed_0", "relaxed_1", "min_pair")


def load_core():
    """The compiled module, checked to be of this source (its result fields)."""
    _core = compiled_module("app.control._core", "the compiled core")
    if tuple(_core.OUT_FIELDS) != OUT_FIELDS:  # `step` unpacks the core's result by position
        raise ConfigError("core", f"the compiled core is out of date (result fields {_core.OUT_FIELDS}): run `make`")
    return _core


def check_core_solver(solver: str) -> None:
    if solver not in SOLVERS:
        raise ConfigError("solver", f'the compiled core solves with {", ".join(SOLVERS)} only, not {solver!r}: '
                                    'set core = "python" for another back-end')


def core_parameters(robot: RobotModel, capsules: CapsuleSet, settings: ControllerSettings) -> dict:
    """Everything the core is made with, from one place: the robot (its model as text, the camera frame, the joint
    limits, `q_d`), its capsules (`capsule_arrays`) and the settings the core reads (its `SETTINGS`)."""
    lim = robot.limits
    return {
        "robot": {"model": robot.model.saveToString(), "camera_frame": int(robot.camera_frame_id),
                  "q_lower": lim.q_lower, "q_upper": lim.q_upper, "v_max": lim.v_max, "a_max": lim.a_max,
                  "base_v_max": float(lim.base_v_max), "q_d": robot.q_d},
        "capsules": capsule_arrays(capsules),
        "settings": {k: float(getattr(settings, k)) for k in load_core().SETTINGS},
    }


class _OrientationTarget:
    """The core's orientation target, read and set as `BaseOrientationTask.R_des` is: a set reaches the core."""

    __slots__ = ("_R_des", "_core")

    def __init__(self, core):
        self._core = core
        self.read()

    def read(self) -> None:
        """After the core set it itself (seeding targets)."""
        self._R_des = self._core.R_des

    @property
    def R_des(self) -> np.ndarray:
        return self._R_des

    @R_des.setter
    def R_des(self, R: np.ndarray) -> None:
        self._core.set_orientation_target(R)
        self._R_des = R


class _StrokeReference:
    """The core's stroke reference, read and set as `StrokeTask`'s is: a set reaches the core."""

    __slots__ = ("_core", "q_ref", "v_ref")

    def __init__(self, core, n: int):
        self._core = core
        self.q_ref, self.v_ref = np.zeros(n), np.zeros(n)

    def set_reference(self, q_ref: np.ndarray, v_ref: np.ndarray) -> None:
        self._core.set_stroke_reference(q_ref, v_ref)
        self.q_ref, self.v_ref = q_ref, v_ref


class CompiledController:
    def __init__(self, robot: RobotModel, capsules: CapsuleSet, settings: ControllerSettings,
                 mode: str = "base_orientation"):
        make_backend(settings.solver)  # an unknown back-end is named as the Python core names it
        check_core_solver(settings.solver)
        core = load_core()
        self._STATUS, self._RELAXATIONS = core.STATUS, core.RELAXATIONS
        self.robot, self.capsules, self.settings = robot, capsules, settings
        self._mode = check_mode(mode)
        self._core = core.Controller(**core_parameters(robot, capsules, settings), mode=MODES.index(mode))
        self._v, self._v_prev, self._out = self._core.v, self._core.v_prev, self._core.out
        self.orientation = _OrientationTarget(self._core)
        self.stroke = _StrokeReference(self._core, robot.n)
        self._stroking = False
        self._s_d: np.ndarray | None = None  # the feature target in force (its shape checks the next one)
        self._s_dot_d: np.ndarray | None = None
        self._gains = (settings.lambda_, settings.k_posture, settings.k_orientation, settings.d_s)
        self._stepped = False
        self._pair_names: dict[tuple[int, ...], list[str]] = {}  # by active set: it changes seldom

    # --- state that Python code sets, kept in the core ----------------------------------------------------------
    @property
    def mode(self) -> str:
        return self._mode

    @property
    def stroking(self) -> bool:
        return self._stroking

    @stroking.setter
    def stroking(self, value: bool) -> None:
        self._stroking = bool(value)
        self._core.stroking = self._stroking

    @property
    def v_prev(self) -> np.ndarray:
        return self._v_prev

    @v_prev.setter
    def v_prev(self, v: np.ndarray) -> None:
        self._v_prev[:] = v

    @property
    def _d_prev(self) -> np.ndarray | None:
        return self._core.d_prev.copy() if self._core.has_d_prev else None

    @_d_prev.setter
    def _d_prev(self, d: np.ndarray | None) -> None:
        if d is not None:
            self._core.d_prev[:] = d
        self._core.has_d_prev = d is not None

    # --- commands: checked as the reference checks them ---------------------------------------------------------
    def reset(self, q: np.ndarray, features: FeatureMeasurement | None = None) -> None:
        """At rest, targets seeded from the current state: nothing moves until a target changes."""
        self._core.reset()
        self._stepped = False
        self.seed_targets(q, features)

    def seed_targets(self, q: np.ndarray, features: FeatureMeasurement | None = None) -> None:
        q = checks.checked_q(q, self.robot.nq)
        self._core.seed_targets(q, None if features is None else features.s)
        self.orientation.read()
        if features is not None:
            self._s_d = features.s.copy()

    def set_mode(self, mode: str, q: np.ndarray, features: FeatureMeasurement | None = None) -> None:
        self._mode = check_mode(mode, Refusal)
        self._core.mode = MODES.index(mode)
        self.seed_targets(q, features)

    def set_orientation_target(self, R_des: np.ndarray) -> None:
        self.orientation.R_des = checks.checked_rotation(R_des).copy()

    def set_feature_target(self, s_d: np.ndarray, s_dot_d: np.ndarray | None = None) -> None:
        """Called at every step of a servoing session (the target ramp): the target alone reaches the core."""
        s_d, s_dot_d = checks.checked_feature_target(s_d, s_dot_d, self._s_d)
        self._s_d, self._s_dot_d = s_d.copy(), s_dot_d
        self._core.set_feature_target(self._s_d, self._s_dot_d)

    def set_gains(self, lambda_=None, k_posture=None, k_orientation=None, d_s=None) -> None:
        new = checks.checked_gains(lambda_, k_posture, k_orientation, d_s, self.settings.d_activation)
        self._gains = tuple(old if value is None else value for old, value in zip(self._gains, new, strict=True))
        self._core.set_gains(*self._gains)

    # --- the control step -----------------------------------------------------------------------------------
    def step(self, q: np.ndarray, features: FeatureMeasurement | None = None, hold: bool = False) -> StepResult:
        core = self._core
        if type(q) is not np.ndarray or q.dtype != np.float64 or q.ndim != 1:
            q = checks.checked_q(q, self.robot.nq)
        try:
            if features is None:
                core.step(q, None, None, None, hold)
            else:
                core.step(q, features.s, features.Z, features.visible, hold)
        except ValueError as e:
            if str(e).startswith("q:"):
                checks.checked_q(q, self.robot.nq)  # the reference's error, naming `q`
            raise
        self._stepped = True
        (status, error, residual, d_min, visible, level2_failed, _, t_kin, t_coll, t_tasks, t_qp, n_relaxed, r0, r1,
         _) = self._out.tolist()
        relaxations = self._RELAXATIONS
        relaxed = () if not n_relaxed else ((relaxations[int(r0)],) if n_relaxed == 1 else
                                            (relaxations[int(r0)], relaxations[int(r1)]))
        return StepResult(
            v=self._v.copy(),
            status=self._STATUS[int(status)],
            task_error=error,
            momentum_residual=residual,
            min_distance=d_min,
            relaxed=relaxed,
            features_visible=bool(visible),
            level2_failed=bool(level2_failed),
            timing={"kinematics": t_kin, "collision": t_coll, "tasks": t_tasks, "qp": t_qp},
        )

    # --- what the last step's solution bound ------------------------------------------------------------------
    @property
    def _last(self):
        """The last step's solution, as `active_constraint_names` reads it (built on demand)."""
        if not self._stepped:
            return None
        lb, ub, h, G, active, lb_acc, ub_acc, _ = self._core.last_rows()
        names = [self.capsules.pair_names[k] for k in active]
        res = SimpleNamespace(failed=bool(self._out[6]), lb=lb, ub=ub, h=h)
        return (self._v.copy(), res, SimpleNamespace(G=G, names=names), lb_acc, ub_acc)

    def active_pairs(self) -> list[str]:
        """The capsule pairs that had a damper row at the last step, read off the core alone (the recorder asks
        every step: `_last` would copy every bound and row)."""
        if not self._stepped:
            return []
        active = tuple(self._core.last_active)
        names = self._pair_names.get(active)
        if names is None:
            if len(self._pair_names) > 1000:
                self._pair_names.clear()
            names = self._pair_names[active] = [self.capsules.pair_names[k] for k in active]
        return list(names)

    def active_constraints(self) -> tuple[str, ...]:
        """Names of the constraints binding at the last step's solution (computed on demand, off the step's path)."""
        return active_constraint_names(self.robot, self._last)
