"""What one control step returns. (The controller's settings are configuration: `app.config.controller`.)"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
