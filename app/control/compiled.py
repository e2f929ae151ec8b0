"""The compiled core (`core = "compiled"`): `HierarchicalController`'s interface, its step in C++ (`app.control._core`).

The Python controller stays the reference, unit for unit: `_core` mirrors `controller.py`, `hierarchy.py`, the
tasks and constraints, with the same names, and solves with the same daqp release (from its C sources). One call
per step: `q` and the features go in; `v` and every `StepResult` field come back in buffers allocated once. The
state carried between steps (`v_prev`, the previous distances, the mode, targets and gains) lives in the core; the
attributes Python code sets (`v_prev`, `_d_prev`, `mode`, `stroking`, the targets through the setters, and the
orientation target and stroke reference a reorientation writes directly) reach it before the next step.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from app.config.controller import MODES, ControllerSettings
from app.config.errors import ConfigError
from app.control.controller import HierarchicalController
from app.control.qp import make_backend
from app.control.reorient import ReorientingController
from app.control.types import StepResult
from app.model.camera import FeatureMeasurement
from app.model.capsules import CapsuleSet
from app.model.robot_model import RobotModel

SOLVERS = ("daqp",)
_VISUAL_SERVOING = MODES.index("visual_servoing")
OUT_FIELDS = ("status", "task_error", "momentum_residual", "min_distance", "features_visible", "level2_failed",
              "failed", "kinematics", "collision", "tasks", "qp", "n_relaxed", "relaxed_0", "relaxed_1", "min_pair")


def load_core():
    """The compiled module; a clear error (never the Python path instead) when it was not built."""
    try:
        from app.control import _core
    except ImportError as e:
        raise ConfigError("core", f'the compiled core is not built ({e}): run `make` (it needs a C++17 compiler), '
                                  'or set core = "python"') from None
    if tuple(_core.OUT_FIELDS) != OUT_FIELDS:  # `step` unpacks the core's result by position
        raise ConfigError("core", f"the compiled core is out of date (result fields {_core.OUT_FIELDS}): run `make`")
    return _core


def check_core_solver(solver: str) -> None:
    if solver not in SOLVERS:
        raise ConfigError("solver", f'the compiled core solves with {", ".join(SOLVERS)} only, not {solver!r}: '
                                    'set core = "python" for another back-end')


class CompiledController(HierarchicalController):
    def __init__(self, robot: RobotModel, capsules: CapsuleSet, settings: ControllerSettings,
                 mode: str = "base_orientation"):
        make_backend(settings.solver)  # an unknown back-end is named as the Python core names it
        check_core_solver(settings.solver)
        core = load_core()
        self._STATUS, self._RELAXATIONS = core.STATUS, core.RELAXATIONS
        lim = robot.limits
        gm = capsules.geometry_model
        objects = list(gm.geometryObjects)
        pairs = np.array([(p.first, p.second) for p in gm.collisionPairs], dtype=np.int64).reshape(-1, 2)
        self._core = core.Controller(
            robot.model.saveToString(), int(robot.camera_frame_id),
            lim.q_lower, lim.q_upper, lim.v_max, lim.a_max, float(lim.base_v_max), robot.q_d,
            np.array([o.parentJoint for o in objects], dtype=np.int64),
            np.array([o.parentFrame for o in objects], dtype=np.int64),
            np.array([o.placement.homogeneous for o in objects], dtype=float).reshape(-1, 4, 4),
            np.array([o.geometry.radius for o in objects], dtype=float),
            np.array([2.0 * o.geometry.halfLength for o in objects], dtype=float),
            pairs,
            {k: float(getattr(settings, k)) for k in ("dt", "lambda_", "k_posture", "k_orientation", "eps", "mu",
                                                       "mu_posture", "eps_primary", "d_s", "d_activation", "xi",
                                                       "brake_fraction")},
            MODES.index(mode) if mode in MODES else 0,
        )
        self._v, self._v_prev, self._out = self._core.v, self._core.v_prev, self._core.out
        self._stepped = False
        self._pair_names: dict[tuple[int, ...], list[str]] = {}  # by active set: it changes seldom
        super().__init__(robot, capsules, settings, mode)
        self._push_targets()

    # --- state that Python code sets, kept in the core ----------------------------------------------------------
    @property
    def mode(self) -> str:
        return MODES[self._core.mode]

    @mode.setter
    def mode(self, mode: str) -> None:
        self._core.mode = MODES.index(mode)

    @property
    def stroking(self) -> bool:
        return self._core.stroking

    @stroking.setter
    def stroking(self, value: bool) -> None:
        self._core.stroking = bool(value)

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

    @property
    def _last(self):
        """The last step's solution, as `HierarchicalController.active_constraints` reads it (built on demand)."""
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

    @_last.setter
    def _last(self, value) -> None:
        if value is not None:
            raise ValueError("the compiled core's last step is its own")
        self._stepped = False

    def _push_targets(self) -> None:
        self._push_feature_target()
        self._push_gains()

    def _push_feature_target(self) -> None:
        self._core.set_feature_target(self.visual.s_d, self.visual.s_dot_d)

    def _push_gains(self) -> None:
        self._core.set_gains(self.visual.lambda_, self.posture.k_posture, self.orientation.k_orientation,
                             self.collision.d_s)

    def seed_targets(self, q: np.ndarray, features: FeatureMeasurement | None = None) -> None:
        super().seed_targets(q, features)
        self._push_feature_target()

    def set_feature_target(self, s_d: np.ndarray, s_dot_d: np.ndarray | None = None) -> None:
        """Called at every step of a servoing session (the target ramp): the target alone reaches the core."""
        super().set_feature_target(s_d, s_dot_d)
        self._push_feature_target()

    def set_gains(self, lambda_=None, k_posture=None, k_orientation=None, d_s=None) -> None:
        super().set_gains(lambda_, k_posture, k_orientation, d_s)
        self._push_gains()

    # --- the control step -----------------------------------------------------------------------------------
    def step(self, q: np.ndarray, features: FeatureMeasurement | None = None, hold: bool = False) -> StepResult:
        core = self._core
        if type(q) is not np.ndarray or q.dtype != np.float64 or q.ndim != 1:
            q = self._checked_q(q)
        if self._core.mode != _VISUAL_SERVOING or self.stroking:
            core.set_orientation_target(self.orientation.R_des)  # a reorientation sets it directly
        if self.stroking:
            core.set_stroke_reference(self.stroke.q_ref, self.stroke.v_ref)
        try:
            if features is None:
                core.step(q, None, None, None, hold)
            else:
                core.step(q, features.s, features.Z, features.visible, hold)
        except ValueError as e:
            if str(e).startswith("q:"):
                self._checked_q(q)  # the reference's error, naming `q`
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


class CompiledReorientingController(ReorientingController, CompiledController):
    """The reorientation's strokes (Python, `reorient.py`) over the compiled step: its `super().step` is
    `CompiledController.step`."""
