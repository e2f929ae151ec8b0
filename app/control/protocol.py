"""What a one-shot controller offers, whichever core steps it, and the base of what wraps one.

`ControlCore` is implemented by `HierarchicalController` (controller.py, the Python reference) and by
`CompiledController` (compiled.py, its step in C++): the commands a session or a runner gives, the step, what
the last step's solution bound; and what a planner over the one-shot task drives: the orientation target
(`orientation.R_des`, set as it is: a planner computes rotations itself), the stroke reference that replaces
level 1 (`stroke.set_reference(q_ref, v_ref)`, `stroke.q_ref`) and whether it does (`stroking`).

`DelegatingController` hands every part of it to the core it wraps: the stroke planner (reorient.py) is one,
over either core, overriding what it plans.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from app.config.controller import ControllerSettings
    from app.control.types import StepResult
    from app.model.camera import FeatureMeasurement
    from app.model.robot_model import RobotModel


class OrientationTarget(Protocol):
    R_des: np.ndarray  # the base orientation target (world), in force from the next step


class StrokeReference(Protocol):
    q_ref: np.ndarray  # joints
    v_ref: np.ndarray

    def set_reference(self, q_ref: np.ndarray, v_ref: np.ndarray) -> None: ...


class ControlCore(Protocol):
    robot: RobotModel
    settings: ControllerSettings
    stroking: bool  # level 1 is the stroke reference, whatever the mode
    v_prev: np.ndarray  # the last command (the acceleration limits' reference); settable

    @property
    def mode(self) -> str: ...  # set through `set_mode`

    @property
    def orientation(self) -> OrientationTarget: ...

    @property
    def stroke(self) -> StrokeReference: ...

    def reset(self, q: np.ndarray, features: FeatureMeasurement | None = None) -> None: ...
    def seed_targets(self, q: np.ndarray, features: FeatureMeasurement | None = None) -> None: ...
    def set_mode(self, mode: str, q: np.ndarray, features: FeatureMeasurement | None = None) -> None: ...
    def set_orientation_target(self, R_des: np.ndarray) -> None: ...
    def set_feature_target(self, s_d: np.ndarray, s_dot_d: np.ndarray | None = None) -> None: ...
    def set_gains(self, lambda_: float | None = None, k_posture: float | None = None,
                  k_orientation: float | None = None, d_s: float | None = None) -> None: ...
    def step(self, q: np.ndarray, features: FeatureMeasurement | None = None, hold: bool = False) -> StepResult: ...
    def active_pairs(self) -> list[str]: ...
    def active_constraints(self) -> tuple[str, ...]: ...


class DelegatingController:
    """A `ControlCore` that hands everything to the core it wraps (`core`)."""

    def __init__(self, core: ControlCore):
        self.core = core
        self.robot = core.robot
        self.settings = core.settings

    @property
    def mode(self) -> str:
        return self.core.mode

    @property
    def stroking(self) -> bool:
        return self.core.stroking

    @stroking.setter
    def stroking(self, value: bool) -> None:
        self.core.stroking = value

    @property
    def v_prev(self) -> np.ndarray:
        return self.core.v_prev

    @v_prev.setter
    def v_prev(self, v: np.ndarray) -> None:
        self.core.v_prev = v

    @property
    def orientation(self) -> OrientationTarget:
        return self.core.orientation

    @property
    def stroke(self) -> StrokeReference:
        return self.core.stroke

    @property
    def _last(self):
        """The core's last solution, as `HierarchicalController.active_pairs` reads it (a test compares the
        recorded pairs with it)."""
        return self.core._last

    def reset(self, q, features=None) -> None:
        self.core.reset(q, features)
        self._seeded()
        self._restart()

    def seed_targets(self, q, features=None) -> None:
        self.core.seed_targets(q, features)
        self._seeded()

    def set_mode(self, mode, q, features=None) -> None:
        self.core.set_mode(mode, q, features)
        self._seeded()
        self._restart()

    def _seeded(self) -> None:
        """The core's targets were seeded where the robot is: a wrapper's own goal follows them."""

    def _restart(self) -> None:
        """The run starts afresh (a reset, a new mode): a wrapper drops what it planned."""

    def set_orientation_target(self, R_des) -> None:
        self.core.set_orientation_target(R_des)

    def set_feature_target(self, s_d, s_dot_d=None) -> None:
        self.core.set_feature_target(s_d, s_dot_d)

    def set_gains(self, lambda_=None, k_posture=None, k_orientation=None, d_s=None) -> None:
        self.core.set_gains(lambda_, k_posture, k_orientation, d_s)

    def step(self, q, features=None, hold=False):
        return self.core.step(q, features, hold)

    def active_pairs(self) -> list[str]:
        return self.core.active_pairs()

    def active_constraints(self) -> tuple[str, ...]:
        return self.core.active_constraints()
