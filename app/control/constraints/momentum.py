"""Centroidal momentum conservation (mirrored by momentum.hpp).

With no contact and no gravity, `h = A(q) v` (linear and angular momentum about the CoM, world-aligned) is
constant; the robot starts at rest, so every level imposes all 6 rows `A(q) v = 0`. Rows: `EQUALITY`, through
which the hierarchy eliminates the base. It is never relaxed: it is physics, and `v = 0` always satisfies it.
"""

from __future__ import annotations

import numpy as np

from app.control.constraints.constraint_rows import EQUALITY, ConstraintRows
from app.control.kinematics import KinematicState


class MomentumConstraint:
    def __init__(self):
        self._b = np.zeros(6)

    def rows(self, state: KinematicState) -> ConstraintRows:
        return ConstraintRows(EQUALITY, A=state.Ag, b=self._b)
