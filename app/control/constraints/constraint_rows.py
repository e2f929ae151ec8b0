"""What every hard constraint gives the hierarchy (mirrored by constraint_rows.hpp), as `TaskRows` is for tasks.

Each unit in `constraints/` has `rows(state, ...)` (with what it needs of the controller's explicit state:
`v_prev`, the previous distances) returning one `ConstraintRows`, in one of three forms:

- `EQUALITY`:   `A v = b`. The hierarchy eliminates the base through them: together they are 6 rows whose base
  block is invertible (momentum conservation);
- `INEQUALITY`: `G v <= h`; a unit with a `relaxation` may be relaxed, by slacks, up to `G v <= h_max`;
- `BOUNDS`:     `lb <= v <= ub`; a unit with a `relaxation` may be widened, by slacks.
`relaxation` is the name the hierarchy reports it under when it relaxes it (None: never relaxed). The hierarchy
takes a step's list of them (`HardConstraints.of`): equalities and inequalities stacked, bounds intersected.
Adding a constraint is one unit here (and its C++ mirror), and one line in each controller's list.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

EQUALITY, INEQUALITY, BOUNDS = "equality", "inequality", "bounds"


@dataclass(slots=True)
class ConstraintRows:
    kind: str  # EQUALITY, INEQUALITY or BOUNDS: which of the fields below are set
    A: np.ndarray | None = None  # EQUALITY, K x nv
    b: np.ndarray | None = None
    G: np.ndarray | None = None  # INEQUALITY, K x nv
    h: np.ndarray | None = None
    h_max: np.ndarray | None = None  # with a relaxation: the bound a relaxed row may reach, never beyond
    lb: np.ndarray | None = None  # BOUNDS, nv
    ub: np.ndarray | None = None
    relaxation: str | None = None
    names: list[str] = field(default_factory=list)  # INEQUALITY: what each row is (displays)
