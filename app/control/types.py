"""Values that cross the controller's boundary: its settings in, one step's result out."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MODES = ("base_orientation", "visual_servoing")
CONTROLLERS = ("hierarchy", "placo")


@dataclass(frozen=True)
class ControllerSettings:
    """Gains in SI (1/s), distances in m. `xi` is the damper gain of eq. 5 (dimensionless, per step)."""

    dt: float = 0.01
    lambda_: float = 1.0  # visual servoing gain
    k_posture: float = 1.0
    k_orientation: float = 1.0
    eps: float = 1e-3  # level-2 regularization on ||v||^2
    mu: float = 0.05  # level-1 weight on ||v_j - v_prev,j||^2
    eps_primary: float = 1e-4  # level-1 damping: damped least squares, no chattering near singularities
    d_s: float = 0.03  # safety distance between capsules
    d_activation: float = 0.15  # pairs closer than this get a damper row
    xi: float = 0.5
    brake_fraction: float = 0.25  # share of a pair's joint-acceleration capability its damper may claim
    solver: str = "daqp"


@dataclass
class StepResult:
    """What one control step decided, and why.

    `v` is the commanded generalized velocity (base linear, base angular in LOCAL, joints).
    `status` is "ok", "relaxed", "hold" (features lost: decelerating to rest), or "qp_failed" (decelerating).
    """

    v: np.ndarray
    status: str = "ok"
    task_error: float = 0.0  # orientation error (rad) or feature error norm (normalized image coordinates)
    momentum_residual: float = 0.0  # |Ag(q) v|
    min_distance: float = float("inf")  # over the listed capsule pairs, m
    relaxed: tuple[str, ...] = ()  # constraints relaxed this step, in the order they were relaxed
    features_visible: bool = True
    level2_failed: bool = False  # level 2 could not be solved; the level-1 solution was used
    timing: dict[str, float] = field(default_factory=dict)  # seconds per part of the step
