// ConstraintRows (mirrors constraints/constraint_rows.py): what every hard constraint gives the hierarchy at one
// step, in one of three forms, as TaskRows is for tasks:
//   EQUALITY:   A v = b (the hierarchy eliminates the base through them: 6 rows, invertible base block);
//   INEQUALITY: G v <= h; a unit with a relaxation may be relaxed, by slacks, up to G v <= h_max;
//   BOUNDS:     lb <= v <= ub; a unit with a relaxation may be widened, by slacks.
// The arrays stay the unit's (pointers, valid until its next rows()); `relaxation` is the Relaxation it is counted
// under when relaxed, NONE: never.
#pragma once

#include "app/control/kinematics.hpp"

namespace orbit {

enum ConstraintKind : int { EQUALITY = 0, INEQUALITY = 1, BOUNDS = 2 };
// The names the relaxations are counted under (the binding's RELAXATIONS); each unit names its own.
enum Relaxation : int { NONE = -1, SELF_COLLISION_RATE = 0, ACCELERATION_LIMITS = 1 };

struct ConstraintRows {
  ConstraintKind kind = EQUALITY;
  const Matrix* A = nullptr;  // EQUALITY, K x nv
  const Vector* b = nullptr;
  const Matrix* G = nullptr;  // INEQUALITY, K x nv
  const Vector* h = nullptr;
  const Vector* h_max = nullptr;  // with a relaxation: the bound a relaxed row may reach, never beyond
  const Vector* lb = nullptr;     // BOUNDS, nv
  const Vector* ub = nullptr;
  Relaxation relaxation = NONE;
};

}  // namespace orbit
