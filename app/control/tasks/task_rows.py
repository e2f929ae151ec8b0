"""What every task gives its level of the hierarchy (mirrored by task_rows.hpp)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class TaskRows:
    """`J v = target` in least squares; `optimality` are the rows that a lower level must keep equal."""

    J: np.ndarray
    target: np.ndarray
    error: float  # scalar error of the task, for reporting
    optimality: np.ndarray | None = None
    joint_selector: bool = False  # J = [0 I] (all joints, no base): the hierarchy can skip J N products
    exact_first: bool = False  # full row rank: try meeting it exactly in one QP before the two levels
