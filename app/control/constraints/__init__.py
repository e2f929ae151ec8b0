"""Hard constraints, in every level of the hierarchy: each unit's `rows(state, ...)` gives one `ConstraintRows`
(see constraint_rows.py)."""

from app.control.constraints.braking import braking_speed
from app.control.constraints.constraint_rows import BOUNDS, EQUALITY, INEQUALITY, ConstraintRows

__all__ = ["BOUNDS", "EQUALITY", "INEQUALITY", "ConstraintRows", "braking_speed"]
