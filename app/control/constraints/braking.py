"""The braking bound that the joint limits and the dampers share (mirrored by braking.hpp)."""

from __future__ import annotations

import numpy as np


def braking_speed(margin: np.ndarray, decel: np.ndarray | float, dt: float) -> np.ndarray:
    """Largest speed toward a boundary `margin` away that can still be braked at `decel` without crossing it.

    Solves `u dt + u^2 / (2 decel) = margin` (this step at u, then braking at `decel`): u = decel (sqrt(dt^2 +
    2 margin / decel) - dt). If the previous step respected this bound, braking at `decel` for one step respects
    the next one, so with `|v - v_prev| <= decel dt` the constraint set stays feasible. Floored at 0: a boundary
    already crossed may not be approached further, but leaving it is allowed.
    """
    m = np.maximum(margin, 0.0)
    return decel * (np.sqrt(dt * dt + 2.0 * m / decel) - dt)
