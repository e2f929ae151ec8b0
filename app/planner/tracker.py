"""From the newest plan to the controller's level-1 reference, one control step at a time.

The plan proposes, the QP guarantees: the plan's joint path becomes the stroke task (level 1, the orientation task
off, as during today's strokes), and every hard constraint of the QP (`A v = 0`, the dampers, the limits) stays in
force. A failed, unsafe (a predicted pair under d_s - 5 mm) or missing solve keeps the last good plan for
`max_plan_age` replanning periods; after that the tracker has no reference and the caller falls back to today's
strokes until a solve succeeds. `status` says which.
"""

from __future__ import annotations

import numpy as np

from app.config.controller import PlannerSettings
from app.planner.planner import Plan

TRACKER_STATUSES = ("idle", "waiting", "tracking", "stale", "fallback", "finishing")


class PlanTracker:
    def __init__(self, settings: PlannerSettings, dt: float):
        self.settings = settings
        self.dt = dt
        self.plan: Plan | None = None
        self.missed = 0  # replanning periods since the last good plan
        self.status = "idle"
        self.plans = 0
        self.failures = 0

    def reset(self) -> None:
        self.plan = None
        self.missed = 0
        self.status = "idle"

    def offer(self, plan: Plan | None) -> bool:
        """A new solve's result (None: none came in its period). A good plan replaces the last one."""
        self.plans += plan is not None
        if plan is not None and plan.status not in ("failed", "unsafe"):
            self.plan = plan
            self.missed = 0
            self.status = "tracking"
            return True
        self.failures += 1
        self.missed += 1
        if self.plan is not None and self.missed <= self.settings.max_plan_age:
            self.status = "stale"
        else:
            self.plan = None
            self.status = "fallback"
        return False

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """`q_ref`, `v_ref` (joint part) at time `t`, or None when no plan is usable (fall back to strokes)."""
        if self.plan is None:
            return None
        return self.plan.reference(t)

    def apply(self, controller, t: float) -> bool:
        """Make the plan the controller's level 1 (its stroke task) at `t`; False when there is no usable plan."""
        ref = self.reference(t)
        if ref is None:
            return False
        controller.stroke.set_reference(*ref)
        controller.stroking = True
        return True
